# @package _global_
# Temporal modes (the paper's Table 2): PTNet and GoalNet with 1, 2 and 3 temporal modes.
defaults:
  - base/multirun

sweep_name: temporal_modes
sweep_quick_seeds: 0   # the seeds of `sweep.py temporal_modes --quick`
hydra:
  sweeper:
    params:
      model: ptnet,goalnet
      data.train_fraction: 1.0
      seed: 0,1
      model.temporal_modes: 1,2,3

# @package _global_
# Temporal modes (the paper's Table 2): PTNet and GoalNet with 1, 2 and 3 temporal modes.
defaults:
  - sample_efficiency

sweep_name: temporal_modes
hydra:
  sweeper:
    params:
      model: ptnet,goalnet
      model.temporal_modes: 1,2,3
      data.train_fraction: 1.0
      seed: 0,1

# @package _global_
# Baselines (the paper's Table 1): PTNet-1T, GoalNet-1T, MTP, MultiPath, CoverNet and
# constant velocity.
defaults:
  - base/multirun

sweep_name: baselines
sweep_quick_seeds: 0   # the seeds of `sweep.py baselines --quick`
hydra:
  sweeper:
    params:
      model: ptnet,goalnet,mtp,multipath,covernet,cv
      data.train_fraction: 1.0
      seed: 0,1

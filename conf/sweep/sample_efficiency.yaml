# @package _global_
# Sample efficiency (the paper's Figure 5): best-matching ADE against the share of training
# logs, PTNet-1T vs GoalNet-1T, 4 seeds (each seed draws its own nested log subsets).
defaults:
  - base/multirun

sweep_name: sample_efficiency
sweep_quick_seeds: 0,1   # the seeds of `sweep.py sample_efficiency --quick`
hydra:
  sweeper:
    params:
      model: ptnet,goalnet
      data.train_fraction: 0.1,0.25,0.5,1.0
      seed: 0,1,2,3

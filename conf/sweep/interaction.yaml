# @package _global_
# Interaction features (beyond the paper): PTNet-1T and GoalNet-1T with and without the actor
# ahead and the junction conflict on each goal path (data.samples.interaction), 3 seeds, full
# training data.
defaults:
  - base/multirun

sweep_name: interaction
sweep_quick_seeds: 0   # the seeds of `sweep.py interaction --quick`
hydra:
  sweeper:
    params:
      model: ptnet,goalnet
      data.train_fraction: 1.0
      seed: 0,1,2
      data.samples.interaction: false,true

# @package _global_
# Interaction features (beyond the paper): PTNet-1T and GoalNet-1T with and without the actor
# ahead and the junction conflict on each goal path (data.samples.interaction), 3 seeds, full
# training data.
defaults:
  - sample_efficiency

sweep_name: interaction
hydra:
  sweeper:
    params:
      model: ptnet,goalnet
      data.train_fraction: 1.0
      data.samples.interaction: false,true
      seed: 0,1,2

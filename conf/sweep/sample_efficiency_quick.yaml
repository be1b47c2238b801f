# @package _global_
# Quick variant of the sample_efficiency sweep: the quick town (16 logs), 8 epochs, fewer seeds.
defaults:
  - sample_efficiency
  - override /experiment: quick

sweep_name: sample_efficiency_quick
trainer:
  max_epochs: 8
hydra:
  sweeper:
    params:
      seed: 0,1

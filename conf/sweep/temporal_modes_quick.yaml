# @package _global_
# Quick variant of the temporal_modes sweep: the quick town (16 logs), 8 epochs, fewer seeds.
defaults:
  - temporal_modes
  - override /experiment: quick

sweep_name: temporal_modes_quick
trainer:
  max_epochs: 8
hydra:
  sweeper:
    params:
      seed: 0

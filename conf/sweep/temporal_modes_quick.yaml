# @package _global_
# Quick variant of the temporal_modes sweep: a smaller town, fewer seeds and epochs.
defaults:
  - temporal_modes
  - override /experiment: quick

sweep_name: temporal_modes_quick
hydra:
  sweeper:
    params:
      seed: 0

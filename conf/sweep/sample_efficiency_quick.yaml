# @package _global_
# Quick variant of the sample_efficiency sweep: a smaller town, fewer seeds and epochs.
defaults:
  - sample_efficiency
  - override /experiment: quick

sweep_name: sample_efficiency_quick
hydra:
  sweeper:
    params:
      seed: 0

# @package _global_
# Quick variant of the baselines sweep: a smaller town, fewer seeds and epochs.
defaults:
  - baselines
  - override /experiment: quick

sweep_name: baselines_quick
hydra:
  sweeper:
    params:
      seed: 0

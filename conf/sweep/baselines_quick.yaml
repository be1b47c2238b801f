# @package _global_
# Quick variant of the baselines sweep: the quick town (16 logs), 8 epochs, fewer seeds.
defaults:
  - baselines
  - override /experiment: quick

sweep_name: baselines_quick
trainer:
  max_epochs: 8
hydra:
  sweeper:
    params:
      seed: 0

# @package _global_
# The whole pipeline in about two minutes on 2 cores: fewer epochs and, on the default data,
# a smaller town (a `data=` on the command line wins over it).
defaults:
  - override /data: synthetic_quick

trainer:
  max_epochs: 3

# The synthetic town at a third of its size (16 logs), for quick runs.
defaults:
  - synthetic
  - _self_

source:
  config:
    num_logs: 16

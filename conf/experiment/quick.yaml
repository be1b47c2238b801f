# @package _global_
# The whole pipeline in about two minutes on 2 cores: a smaller town, fewer epochs.
data:
  source:
    config:
      num_logs: 16
trainer:
  max_epochs: 3

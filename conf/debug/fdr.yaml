# @package _global_
# One training, validation and test batch: checks that the pipeline runs end to end.
trainer:
  fast_dev_run: true
  max_epochs: 1

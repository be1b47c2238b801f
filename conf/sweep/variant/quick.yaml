# @package _global_
# The quick variant of a sweep: the quick town (16 logs), 8 epochs, the sweep's
# sweep_quick_seeds. `python sweep.py <name> --quick` selects it and names the runs
# sweep_name=<name>_quick, so they get a multirun dir of their own.
defaults:
  - override /experiment: quick

trainer:
  max_epochs: 8
hydra:
  sweeper:
    params:
      seed: ${sweep_quick_seeds}

# Learning curves per manoeuvre class of a sweep:
# `python -m ptnet.tasks.class_curves sweep_dir=multirun/sample_efficiency`
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: class_curves
sweep_dir: ???                  # a sweep's multirun folder; writes into its report/
ratio: [ptnet-1T, goalnet-1T]   # two variants whose best-matching ADE ratio is tabled (where both ran)
threads: 1                      # torch's and numba's intra-op threads

# Decoder floor: `python -m ptnet.tasks.diagnose [split=test] [data=...] [model.decoder.<key>=...]`
# (src/ptnet/tasks/diagnose.py). Composes the same data and model groups as train.yaml.
defaults:
  - _self_
  - data: synthetic
  - model: ptnet
  - paths: default
  - hydra: default

task_name: diagnose
split: null   # train, val or test; null: every sample
audit_samples: 12   # random samples drawn in label_audit.png (seeded by `seed`)
seed: 0       # the data config's seeds interpolate it
threads: 1    # torch's and numba's intra-op threads (see train.yaml)

# Main entry point: `python train.py [group=option] [key=value]`.
defaults:
  - _self_
  - data: synthetic
  - model: ptnet
  - trainer: default
  - logger: default
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - sweep: null
  - debug: null

task_name: train
seed: 0
# Resume training from a checkpoint path (or null to start fresh).
ckpt_path: null
# Return at once when the run dir already holds test_metrics.json (sweeps set it, so a
# restarted sweep skips the runs it finished).
skip_finished: false

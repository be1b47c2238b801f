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
  - debug: null

task_name: train
seed: 0
# Resume training from a checkpoint path (or null to start fresh).
ckpt_path: null

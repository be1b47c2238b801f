# wandb (offline, under the run dir) and the CSV log of logger=csv, in that order: Lightning's
# trainer.logger is the first.
defaults:
  - _self_
  - csv

wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  offline: true
  project: ptnet
  name: ${task_name}
  group: null
  tags: []
  log_model: false
  id: null         # null: the run dir's (kept in <run dir>/wandb_id.txt), so a rerun continues it
  resume: allow

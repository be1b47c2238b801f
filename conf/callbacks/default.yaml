model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  monitor: val/${metrics.monitor}   # the suite's choice, e.g. brier_min_fde_k6 (av2), min_ade_k1 (nuscenes)
  mode: min
  save_last: true
  filename: "epoch{epoch:03d}"
  auto_insert_metric_name: false
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
scene_plots:
  _target_: ptnet.viz.callbacks.ScenePlotCallback
  output_dir: ${paths.output_dir}
  num_scenes: 4

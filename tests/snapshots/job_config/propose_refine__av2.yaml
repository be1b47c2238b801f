task_name: train
seed: 0
threads: 1
ckpt_path: null
fit: true
skip_finished: false
data:
  samples:
    _target_: ptnet.data.samples.config.SampleConfig
    actor_types:
    - vehicle
    min_motion: 2.0
    max_step_speed: 70.0
    population: focal
    stationary_speed: 0.5
    match_allowance: 0.75
    match_heading: 0.6
    lane_change_end_distance: 1.5
    match_margin: 0.5
    off_map_margin: 2.25
    default_lane_width: 3.5
    goal_feature_stride: 5
    scene_lane_radius: 60.0
    drop_infeasible_ground_truth: false
    interaction: false
    leader_reach: 60.0
    leader_lateral: 1.5
    conflict_horizon: 3.0
    conflict_radius: 2.0
    scene:
      _target_: ptnet.data.samples.scene.SceneConfig
      enabled: true
      agent_radius: 50.0
      max_agents: 16
      max_lanes: 32
      lane_piece_length: 20.0
      lane_points: 10
    paths:
      _target_: ptnet.data.path_config.PathConfig
      search_radius: 0.25
      max_heading_difference: 0.8
      behind: 5.0
      length: 160.0
      spacing: 1.0
      max_paths: 10
      reach_accel: 2.0
      reach_margin: 10.0
      decoder_max_accel: 8.0
      min_reach: 30.0
      lane_changes: true
      lane_change_duration: 4.0
      lane_change_length:
      - 20.0
      - 60.0
      exit_lane_changes: false
      map_free_max_curvature: 0.1
      map_free_max_turn: 1.5708
      entry_reach: 30.0
      entry_max_heading: 1.9
  _target_: ptnet.data.datamodule.TrajectoryDataModule
  root: /datasets/fake_root
  history_steps: 49
  future_steps: 60
  dt: 0.1
  cache_dir: ${paths.cache_dir}
  batch_size: 64
  eval_batch_size: 256
  train_fraction: 1.0
  fraction_seed: ${seed}
  shuffle_seed: ${seed}
  num_workers: 0
  prefetch_batches: 2
  preprocess_workers: 2
  cache_in_memory: false
  cache_verify: cheap
  allow_split_overlap: []
  records_per_shard: 256
  source:
    _target_: ptnet.data.sources.av2.Av2MotionSource
    root: ${data.root}
    splits:
      train: train
      val: val
      test: test
    lane_types:
    - VEHICLE
    - BUS
metrics:
  _target_: ptnet.metrics.leaderboards.Av2Suite
  top_k:
  - 1
  - 6
  miss_threshold: 2.0
  modes: 6
  mode_separation: 1.0
  monitor: brier_min_fde_k6
model:
  encoder:
    graph:
      _target_: ptnet.models.encoders.goal_graph.GoalGraphEncoder
      dims:
        _target_: ptnet.data.features.feature_dims
        samples: ${data.samples}
        history_steps: ${data.history_steps}
        future_steps: ${data.future_steps}
      hidden_dim: ${model.hidden_dim}
      num_layers: 2
    _target_: ptnet.models.encoders.scene.SceneEncoder
    hidden_dim: ${model.hidden_dim}
    history_steps: ${data.history_steps}
    lane_points: ${data.samples.scene.lane_points}
    heads: 4
    lane_neighbours: 8
    goal_pose_station: 20.0
    implementation: auto
  name: propose_refine
  num_modes: ${metrics.modes}
  hidden_dim: 128
  lr: 0.001
  module:
    net:
      _target_: ptnet.models.nets.propose_refine.ProposeRefine
      encoder: ${model.encoder}
      hidden_dim: ${model.hidden_dim}
      future_steps: ${data.future_steps}
      dt: ${data.dt}
      num_modes: ${model.num_modes}
      heads: 4
      controls: 13
    loss:
      _target_: ptnet.losses.propose_refine.ProposeRefineLoss
      proposal_weight: 1.0
      refinement_weight: 1.0
      classification_weight: 1.0
    optimizer:
      _target_: torch.optim.AdamW
      _partial_: true
      lr: ${model.lr}
      weight_decay: 0.0001
      fused: true
    scheduler:
      _target_: torch.optim.lr_scheduler.CosineAnnealingLR
      _partial_: true
      T_max: ${trainer.max_epochs}
    _target_: ptnet.lit_module.TrajectoryModule
    dt: ${data.dt}
    future_steps: ${data.future_steps}
    metrics: ${metrics}
    population: ${data.samples.population}
    speed_bands:
    - 0.5
    - 3.0
    - 6.0
    - 20.0
    fallback:
      other_type: constant_velocity
      short_history: constant_velocity
      teleport: constant_velocity
      stationary: stationary
      no_lane: model
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: ${paths.output_dir}
  accelerator: auto
  devices: 1
  max_epochs: 15
  gradient_clip_val: 1.0
  log_every_n_steps: 10
  num_sanity_val_steps: 0
  deterministic: false
logger:
  wandb:
    _target_: lightning.pytorch.loggers.WandbLogger
    save_dir: ${paths.output_dir}
    offline: true
    project: ptnet
    name: ${task_name}
    group: null
    tags: []
    log_model: false
    id: null
    resume: allow
  csv:
    _target_: lightning.pytorch.loggers.CSVLogger
    save_dir: ${paths.output_dir}
    name: csv
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: ${paths.output_dir}/checkpoints
    monitor: val/${metrics.monitor}
    mode: min
    save_last: true
    filename: epoch{epoch:03d}
    auto_insert_metric_name: false
  progress_bar:
    _target_: lightning.pytorch.callbacks.TQDMProgressBar
    refresh_rate: 10
  scene_plots:
    _target_: ptnet.viz.callbacks.ScenePlotCallback
    output_dir: ${paths.output_dir}
    num_scenes: 4
paths:
  root_dir: ${oc.env:PTNET_ROOT,.}
  cache_dir: ${paths.root_dir}/.cache/ptnet
  output_dir: ${hydra:runtime.output_dir}

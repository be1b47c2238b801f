# GoalNet-NT: PTNet's encoder and goal paths, N trajectories per goal regressed in the path frame.
name: goalnet
temporal_modes: 1      # N: 1, 2, 3 give the paper's GoalNet-1T/2T/3T
hidden_dim: 128
lr: 1.0e-3
separate_mode_network: true   # as PTNet's head; false: logits from the trajectory MLP
module:
  _target_: ptnet.lit_module.TrajectoryModule
  net:
    _target_: ptnet.models.nets.goalnet.GoalNet
    encoder:
      _target_: ptnet.models.encoders.goal_graph.GoalGraphEncoder
      dims:
        _target_: ptnet.data.features.feature_dims
        samples: ${data.samples}
        history_steps: ${data.history_steps}
        future_steps: ${data.future_steps}
      hidden_dim: ${model.hidden_dim}
      num_layers: 2
    head:
      _target_: ptnet.models.heads.path_frame_regression.PathFrameHead
      hidden_dim: ${model.hidden_dim}
      future_steps: ${data.future_steps}
      temporal_modes: ${model.temporal_modes}
      separate_mode_network: ${model.separate_mode_network}
    dt: ${data.dt}
  loss:
    _target_: ptnet.losses.goal_modes.GoalModeLoss
    regression_weight: 1.0
    heading_weight: 1.0   # GoalNet's headings are free outputs and need a target
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: ${model.lr}
    weight_decay: 1.0e-4
  scheduler:
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_epochs}
  dt: ${data.dt}
  future_steps: ${data.future_steps}
  metrics: ${metrics}

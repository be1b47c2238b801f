# GoalNet-NT: PTNet's encoder and goal paths, N trajectories per goal regressed in the path frame.
defaults:
  - encoder: goal_graph   # model.encoder; model/encoder=scene swaps it
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: goalnet
temporal_modes: 1      # N: 1, 2, 3 give the paper's GoalNet-1T/2T/3T
fill_modes: ${metrics.modes}   # K: reserve trajectories per goal up to max(N, K), so one goal path fills the benchmark's K (src/ptnet/models/heads/mlps.py); null: the paper's N only
hidden_dim: 128
lr: 1.0e-3
separate_mode_network: true   # as PTNet's head; false: logits from the trajectory MLP
module:
  net:
    _target_: ptnet.models.nets.goalnet.GoalNet
    encoder: ${model.encoder}   # first: built, and its weights drawn, before the head
    head:
      _target_: ptnet.models.heads.path_frame_regression.PathFrameHead
      hidden_dim: ${model.hidden_dim}
      future_steps: ${data.future_steps}
      temporal_modes: ${model.temporal_modes}
      separate_mode_network: ${model.separate_mode_network}
      fill_modes: ${model.fill_modes}
      dt: ${data.dt}
    dt: ${data.dt}
  loss:
    _target_: ptnet.losses.goal_modes.GoalModeLoss
    temporal_modes: ${model.temporal_modes}
    temporal_share: 0.5   # of a matched goal's probability target on its temporal mode, the rest on its closest mode
    regression_weight: 1.0
    heading_weight: 1.0   # GoalNet's headings are free outputs and need a target

# PTNet: goal-graph encoder, N acceleration profiles per goal, differentiable Pure Pursuit.
defaults:
  - encoder: goal_graph   # model.encoder; model/encoder=scene swaps it
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: ptnet
temporal_modes: 1      # N: 1, 2, 3 give the paper's PTNet-1T/2T/3T
fill_modes: ${metrics.modes}   # K: reserve profiles per goal up to max(N, K), so one goal path fills the benchmark's K (src/ptnet/models/heads/mlps.py); null: the paper's N only
hidden_dim: 128
max_accel: 8.0         # m/s^2, bound of the scaled tanh on the profiles
profile_knots: 13      # profile values per mode over the horizon (every 0.5 s at 6 s)
lr: 1.0e-3
separate_mode_network: true   # the paper's mode network; false: logits from the profile MLP
decoder:
  _target_: ptnet.models.decoders.pure_pursuit.PurePursuitDecoder
  output_dt: ${data.dt}
  sim_dt: 0.1          # s, simulation step
  lookahead: 10.0      # m, the paper's L (the longest one with lookahead_time)
  lookahead_time: 1.0  # s: L = clip(lookahead_time x initial speed, min_lookahead, lookahead) (beyond the paper); null: the paper's fixed L
  min_lookahead: 5.0   # m, with lookahead_time; null with it
  max_curvature: 0.3   # 1/m, the paper's M_c
  max_centripetal_accel: null
  accel_bounds: [-8.0, 8.0]
  implementation: auto # fused (numba, CPU), reference (torch ops, any device), auto: fused on CPU; the lateral offsets and the map-free bend follow it
  position_step: trapezoid  # each 0.1 s step at the mean of its start and end speed (beyond the paper); euler: at its start speed (the paper's)
leader_cap:            # src/ptnet/models/decoders/leader_cap.py (beyond the paper)
  enabled: false       # true: every mode can stop behind the actor ahead on its path; needs data.samples.interaction=true
  standoff: 6.0        # m, centre to centre; the town's followers stand >= 6.2 m behind a standing leader (p1)
  braking: 4.0         # m/s^2, above the town drivers' comfortable 1.5-3
lateral_offset:        # src/ptnet/models/decoders/lateral_offset.py (beyond the paper)
  enabled: true        # every mode drives at its own offset in the lane; false: on the goal path itself (the paper's PTNet)
  stations: [0.0, 10.0, 20.0, 35.0, 55.0, 80.0]   # m ahead of the actor: knots of the offset profile (the first: the measured offset)
  allowance: ${data.samples.match_allowance}   # m past the lane's half width: the offsets' bound is the label corridor (2.5 m in 3.5 m lanes)
map_free_path:         # src/ptnet/models/decoders/map_free_path.py (beyond the paper)
  enabled: true        # every mode of the map-free goal bends the map-free path by its own curvature profile; false: the fixed arc from the yaw rate (the paper's PTNet; older checkpoints)
  stations: [0.0, 5.0, 10.0, 20.0, 35.0, 55.0, 80.0]   # m ahead of the actor: knots of the curvature profile (the first: the path's own curvature)
  max_curvature: 0.2   # 1/m, B: the profile's bound (a 5 m radius, a car's tightest turn); 0 < B <= decoder.max_curvature
module:
  net:
    _target_: ptnet.models.nets.ptnet.PTNet
    encoder: ${model.encoder}   # first: built, and its weights drawn, before the head
    head:
      _target_: ptnet.models.heads.temporal_profile.TemporalProfileHead
      hidden_dim: ${model.hidden_dim}
      future_steps: ${data.future_steps}
      temporal_modes: ${model.temporal_modes}
      max_accel: ${model.max_accel}
      knots: ${model.profile_knots}
      separate_mode_network: ${model.separate_mode_network}
      fill_modes: ${model.fill_modes}
    decoder: ${model.decoder}
    leader_cap:
      _target_: ptnet.models.decoders.leader_cap.leader_cap
      enabled: ${model.leader_cap.enabled}
      interaction: ${data.samples.interaction}
      standoff: ${model.leader_cap.standoff}
      braking: ${model.leader_cap.braking}
      dt: ${model.decoder.output_dt}
      accel_bounds: ${model.decoder.accel_bounds}
      position_step: ${model.decoder.position_step}
    lateral_offset:
      _target_: ptnet.models.decoders.lateral_offset.lateral_offset
      enabled: ${model.lateral_offset.enabled}
      hidden_dim: ${model.hidden_dim}
      temporal_modes: ${model.temporal_modes}
      stations: ${model.lateral_offset.stations}
      allowance: ${model.lateral_offset.allowance}
      fill_modes: ${model.fill_modes}
      implementation: ${model.decoder.implementation}
    map_free_path:
      _target_: ptnet.models.decoders.map_free_path.map_free_path
      enabled: ${model.map_free_path.enabled}
      hidden_dim: ${model.hidden_dim}
      temporal_modes: ${model.temporal_modes}
      stations: ${model.map_free_path.stations}
      max_curvature: ${model.map_free_path.max_curvature}
      decoder_max_curvature: ${model.decoder.max_curvature}
      fill_modes: ${model.fill_modes}
      implementation: ${model.decoder.implementation}
  loss:
    _target_: ptnet.losses.goal_modes.GoalModeLoss
    temporal_modes: ${model.temporal_modes}
    temporal_share: 0.5   # of a matched goal's probability target on its temporal mode, the rest on its closest mode
    regression_weight: 1.0
    speed_weight: 1.0     # m/s error per step: keeps the late profile knots where the ground truth drives

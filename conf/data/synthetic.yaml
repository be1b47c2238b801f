# The embedded default: a seeded synthetic town, generated on first use and cached.
defaults:
  - base@_here_: datamodule
  - _self_

root: null            # generated data: no dataset folder
val_fraction: 0.15
test_fraction: 0.15
split_seed: 0
records_per_shard: 4    # logs per cache shard (an interrupted build resumes shard by shard)
source:
  _target_: ptnet.data.sources.synthetic.source.SyntheticSource
  seed: 0
  config:
    _target_: ptnet.data.sources.synthetic.config.SyntheticTownConfig
    # Sizes; every other knob of SyntheticTownConfig (driver ranges, noise, turn radii, ...)
    # can be set with `+data.source.config.<name>=<value>`.
    num_logs: 48
    log_duration: 30.0       # s recorded per log
    warmup: 5.0              # s simulated before recording
    vehicles_per_log: 24
    parked_per_log: 3
    window_stride: 2.0       # s between windows of a log
    towns: 8                 # distinct road networks
    sim_dt: 0.02             # s, simulation step
    two_lane_probability: 0.4
    stop_sign_probability: 0.35
    off_map_probability: 0.15
    halt_probability: 0.0    # vehicles halting in their lane; 0.35 matches real stopped-leader
                             # persistence (python -m ptnet.tasks.calibrate, docs/town.md, "Town calibration")
    history_steps: ${data.history_steps}
    future_steps: ${data.future_steps}
    dt: ${data.dt}

# Town calibration: `python -m ptnet.tasks.calibrate [av2=<AV2 samples>] [json=<file>]
# [data.source.config.num_logs=48] [+data.source.config.<field>=<value>]` compares the town of the
# data config (fields of SyntheticTownConfig, set as for training) with the real AV2 recordings.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - hydra: default

task_name: calibrate
av2: ${oc.env:PTNET_AV2_SAMPLES,../shared/data/av2}   # the AV2 samples (sensor/ and motion_forecasting/)
json: null    # also write the numbers to this file
seed: 0       # the data config's seeds interpolate it
threads: 1

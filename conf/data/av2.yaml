# Argoverse 2 motion forecasting: <root>/<split>/<scenario_id>/scenario_<id>.parquet and
# log_map_archive_<id>.json, read with the official `av2` package (pip install -e ".[av2]").
# 10 Hz, 110 steps, the first 50 observed: the current step is the 50th; only focal and
# scored tracks are predicted. Splits are the dataset's own folders.
defaults:
  - samples: default
  - _self_

_target_: ptnet.data.datamodule.TrajectoryDataModule
root: ???           # the motion-forecasting folder holding train/ val/ test/
history_steps: 20   # 2 s of the 5 s observed (at most 49)
future_steps: 60    # 6 s of future: the whole AV2 horizon
dt: 0.1
cache_dir: ${paths.cache_dir}
batch_size: 64
eval_batch_size: 256
train_fraction: 1.0
fraction_seed: ${seed}
shuffle_seed: ${seed}   # order of the training batches, reseeded every epoch
num_workers: 0
preprocess_workers: 2
records_per_shard: 256   # scenarios per cache shard
source:
  _target_: ptnet.data.sources.av2.Av2MotionSource
  root: ${data.root}
  # Folder of each split under root; two may name the same folder (train and test then
  # overlap, and the run warns). The AV2 test split withholds futures: evaluate on val.
  splits:
    train: train
    val: val
    test: val
  lane_types: [VEHICLE, BUS]   # BIKE lanes would give cars goal paths along the kerb
samples:
  actor_types: [vehicle]       # add bus, ... to predict other vehicle types

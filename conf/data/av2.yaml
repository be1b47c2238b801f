# Argoverse 2 motion forecasting: root is the folder holding train/ val/ test/, with
# <root>/<split>/<scenario_id>/scenario_<id>.parquet and log_map_archive_<id>.json, read with
# the official `av2` package (pip install -e ".[av2]"). 10 Hz, 110 steps, the first 50
# observed: the current step is the 50th (history_steps at most 49), and the 60 future steps are
# the whole horizon; only focal and scored tracks are predicted. Splits are the dataset's own
# folders.
defaults:
  - base@_here_: datamodule
  - _self_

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

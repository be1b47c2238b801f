# Argoverse 2 sensor logs: root is the sensor folder holding train/ val/ test/, with
# <root>/<split>/<log_id>/annotations.feather (cuboids, ego frame), city_SE3_egovehicle.feather
# and map/log_map_archive_*.json, through the `av2` package (pip install -e ".[av2]"). Cuboid
# tracks become city-frame tracks on the 10 Hz sweep grid, cut into sliding windows; velocities
# are least-squares line fits, at a window's history and current steps over no later sweep.
defaults:
  - base@_here_: datamodule
  - _self_

records_per_shard: 8   # logs per cache shard
allow_split_overlap: [val/test]   # the sensor test split has no annotations
source:
  _target_: ptnet.data.sources.av2.Av2SensorSource
  root: ${data.root}
  history_steps: ${data.history_steps}
  future_steps: ${data.future_steps}
  dt: ${data.dt}
  window_stride: 1.0     # s between window starts
  smoothing_window: 5    # steps of the velocity fit (odd, >= 3; one-sided at the current step)
  # Folder of each split under root (two may name the same folder where
  # data.allow_split_overlap names the pair). The sensor test split withholds its
  # annotations: test on val (allowed below).
  splits:
    train: train
    val: val
    test: val
  lane_types: [VEHICLE, BUS]

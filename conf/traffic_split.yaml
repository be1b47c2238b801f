# Accuracy by traffic: `python -m ptnet.tasks.traffic_split ckpt_paths=[<a>,<b>] [data=...]`
# (src/ptnet/tasks/traffic_split.py). The checkpoints' shared sample settings, with the scene
# context on, build the samples of `data=`; ratios are against the first checkpoint.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - hydra: default

task_name: traffic_split
ckpt_paths: ???      # a list of checkpoint files
split: test          # train, val, test or null (every sample)
radius: 30.0         # m; other actors observed now within this of the actor count as near
ahead_reach: 40.0    # m; an actor ahead within this ...
ahead_lateral: 2.5   # m; ... and this far to either side of the actor's heading leads it
seed: 0              # the data config's seeds interpolate it
threads: 1

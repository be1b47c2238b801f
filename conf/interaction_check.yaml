# Does a checkpoint trained with data.samples.interaction=true use the features?
# `python -m ptnet.tasks.interaction_check ckpt_path=<file> [data=...]` (src/ptnet/tasks/interaction_check.py).
# The model and the sample settings come from the checkpoint; `data=` picks the samples of the
# leader-hidden check.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - hydra: default

task_name: interaction_check
ckpt_path: ???
check:
  speeds: [4.0, 8.0]   # m/s of the hand-built actor driving up to the T-junction
  past_accel: 0.0      # m/s^2 it held over its history
  gap: 15.0            # m along the branch from the actor to the standing car
  split: test          # samples of the leader-hidden check: train, val, test or null (all)
  slow_leader: 0.5     # m/s; leaders slower than this count as standing
  near_leader: 20.0    # m; within this gap along the labelled path
seed: 0                # the data config's seeds interpolate it
threads: 1

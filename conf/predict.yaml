# Predictions of a trained checkpoint: `python predict.py ckpt_path=<file> [data=...]`
# (src/ptnet/tasks/predict.py). The model and the sample settings (data.samples and the time
# grid) come from the checkpoint; `data=` picks the scenes to predict.
defaults:
  - _self_
  - data: synthetic
  - trainer: default
  - paths: default
  - hydra: default
  - model: null   # the checkpoint's; giving model= stops with an error

task_name: predict   # the run dir: outputs/predict/<date_time>
ckpt_path: ???
predict:
  split: null        # train, val or test; null predicts every sample
  max_figures: 20    # scene figures written, one per scene (null: every scene)
  # also write the benchmark's submission file beside predictions.parquet, K modes per track
  # (K: the checkpoint's metrics suite, its largest top_k): av2 (the focal track's 6 most
  # probable modes, ChallengeSubmission parquet), av2_multi_agent (6 worlds of every focal and
  # scored track, one probability per world) or nuscenes (the devkit's Prediction JSON, 10
  # modes per challenge instance); null writes none. Refused, with no file, unless every
  # scenario and scored track of the split is there with exactly K finite modes
  submission: null
seed: 0              # the data config's seeds interpolate it
threads: 1           # torch's (and the fused rollout's numba) intra-op threads (see train.yaml)

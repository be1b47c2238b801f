# Training: `python train.py [group=option] [key=value]` (predictions: predict.py, predict.yaml).
defaults:
  - _self_
  - data: synthetic
  # the benchmark suite of the top-k metrics: conf/metrics/<data option>.yaml unless set
  - metrics: ${data}
  - model: ptnet
  - trainer: default
  - logger: default
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - sweep: null
  - debug: null

task_name: train   # the run dir: outputs/<task_name>/<date_time> (sweeps set their name)
seed: 0
# torch's (and the fused rollout's numba) intra-op threads; null: torch's default (all cores).
# On 2 cores 1 trains within about 20 % of 2 and does not slow down next to a busy core, where
# 2 threads slow down 3-5x (docs/performance.md); give each of n parallel sweep jobs cores / n.
threads: 1
# Resume training from a checkpoint: a path, or `last` for the run dir's last.ckpt (rerun a
# killed run with `hydra.run.dir=<its dir> ckpt_path=last`: it continues the run dir's wandb
# run too); null starts fresh.
ckpt_path: null
# false: no training, test the checkpoint at ckpt_path (e.g. on other data or with trainer=ddp).
fit: true
# Return at once when the run dir already holds test_metrics.json (sweeps set it, so a
# restarted sweep skips the runs it finished).
skip_finished: false

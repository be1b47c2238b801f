# Several sweep jobs at once on this machine through hydra-joblib-launcher (worker processes):
# `python sweep.py <name> hydra/launcher=parallel hydra.launcher.n_jobs=2 threads=1`. Give each
# job its share of the cores: n_jobs x threads <= cores (here 2 x 1 on 2 cores). A job that has
# to build the sample cache builds it in its own process (a joblib worker cannot start the
# build's worker pool).
defaults:
  - joblib

n_jobs: 2

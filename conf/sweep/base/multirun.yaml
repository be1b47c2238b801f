# @package _global_
# What every sweep shares, without parameters (conf/sweep/<name>.yaml sets its sweep_name,
# sweep_quick_seeds and every parameter): a multirun of train.py into
# multirun/<sweep_name>/<the run's parameters>/ that skips the runs it finished. Sweeps list
# data.train_fraction even at 1.0: it names the run dirs, so full-data runs share their names
# across sweeps (data.train_fraction=1.0,model=ptnet,seed=0).
skip_finished: true
task_name: ${sweep_name}
logger:
  wandb:
    group: ${sweep_name}
hydra:
  mode: MULTIRUN
  sweep:
    dir: ${paths.root_dir}/multirun/${sweep_name}
    subdir: ${hydra:job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [sweep, sweep/variant, sweep_name]   # how sweep.py selects a sweep

run:
  dir: ${paths.root_dir}/outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  name: ${.config_name}   # the log file: <entry config>.log (train.log), as the entry points all start in ptnet.runtime
  chdir: false

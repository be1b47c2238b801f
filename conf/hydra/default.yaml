run:
  dir: ${paths.root_dir}/outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  name: ${task_name}   # names the log file (<task_name>.log)
  chdir: false

# @package _global_
# Sample efficiency (the paper's Figure 5): best-matching ADE against the share of training
# logs, PTNet-1T vs GoalNet-1T, 4 seeds (each seed draws its own nested log subsets).
sweep_name: sample_efficiency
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
        exclude_keys: [sweep]
  sweeper:
    params:
      model: ptnet,goalnet
      data.train_fraction: 0.1,0.25,0.5,1.0
      seed: 0,1,2,3

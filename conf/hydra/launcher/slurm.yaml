# Slurm through hydra-submitit-launcher (pip install -e ".[cluster]"): every run of a
# multirun sweep becomes one Slurm job. `python sweep.py <name> hydra/launcher=slurm
# hydra.launcher.partition=<yours>`; with GPUs add `hydra.launcher.gpus_per_node=1
# trainer.accelerator=gpu`. Logs go to the sweep folder's .submitit/.
defaults:
  - submitit_slurm

timeout_min: 240
cpus_per_task: 8
tasks_per_node: 1
nodes: 1
mem_gb: 32
gpus_per_node: null
partition: null
array_parallelism: 64
submitit_folder: ${hydra.sweep.dir}/.submitit/%j

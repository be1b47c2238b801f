# Slurm through hydra-submitit-launcher (pip install -e ".[cluster]"): every run of a
# multirun sweep becomes one Slurm job. `python sweep.py <name> hydra/launcher=slurm
# hydra.launcher.partition=<yours>`; with GPUs add `hydra.launcher.gpus_per_node=1
# trainer.accelerator=gpu`. Logs go to the sweep folder's .submitit/.
defaults:
  - submitit_slurm

timeout_min: 240
cpus_per_task: 8
# Lightning's DDP runs one process per device and takes its rank from Slurm: one task per
# device (trainer=ddp sets trainer.devices), on each of `nodes` (add +trainer.num_nodes=<nodes>:
# the trainer config has no such key).
tasks_per_node: ${trainer.devices}
nodes: 1
# Per node: the peak resident memory of a training process times the tasks, with room; the
# samples are memory-mapped and shared, so it does not grow with the dataset (docs/datasets.md, Full
# scale: measured peaks).
mem_gb: 8
gpus_per_node: null
partition: null
array_parallelism: 64
submitit_folder: ${hydra.sweep.dir}/.submitit/%j

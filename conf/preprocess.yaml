# Build the sample cache and exit: `python -m ptnet.tasks.preprocess data=<option> [data.key=value]`
# (src/ptnet/tasks/preprocess.py). The same data group as train.yaml, so training then finds
# the cache. Builders started together split the shards; a stopped one is taken over.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - hydra: default

task_name: preprocess
seed: 0       # the data config's seeds interpolate it
threads: 1    # torch's intra-op threads in this process (each worker builds with one)
# The shard builds as an array job through submitit: tasks=N submits N tasks (each claims
# shards with data.preprocess_workers processes until none is left); 0 builds here.
array:
  tasks: 0
  cluster: slurm        # slurm, or local: subprocesses of this machine (trials, tests)
  folder: ${paths.output_dir}/submitit   # the tasks' logs
  timeout_min: 240
  cpus_per_task: ${data.preprocess_workers}
  mem_gb: 8             # per task: a shard's scenarios and samples (docs/datasets.md, Full scale)
  partition: null
  parallelism: 64       # tasks running at once (Slurm)

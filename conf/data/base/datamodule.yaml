# The DataModule keys every dataset shares (mounted by each data/<option>.yaml with
# `base@_here_: datamodule`, so it is no data option itself); the option adds its source and
# what differs.
defaults:
  - /data/samples@samples: default
  - _self_

_target_: ptnet.data.datamodule.TrajectoryDataModule
root: ???           # the dataset folder (its layout: the header of data/<option>.yaml)
history_steps: 20   # 2 s of history at 10 Hz
future_steps: 60    # 6 s of future
dt: 0.1             # seconds between steps
cache_dir: ${paths.cache_dir}
batch_size: 64
eval_batch_size: 256
train_fraction: 1.0
fraction_seed: ${seed}
shuffle_seed: ${seed}   # order of the training batches, reseeded every epoch
num_workers: 0
prefetch_batches: 2   # batches drawn ahead on a background thread while a step runs (num_workers 0); 0: none
preprocess_workers: 2   # processes building samples (0: in-process)
# false: the cached samples stay memory-mapped (on disk and in the page cache, shared by every
# process: DDP ranks, sweep jobs); true reads them into this process's RAM.
cache_in_memory: false
# What every load of the cache checks: cheap (sizes and .npy headers; every checksum once after
# this machine restarted) or full (every checksum: reads the whole cache). The merge always
# checks what it wrote.
cache_verify: cheap
# Pairs of the dataset's own splits allowed to share logs (train/val, train/test, val/test);
# any other overlap stops the run: its metrics would not be held-out figures.
allow_split_overlap: []

# Lightning DDP: one process per device. On CPUs the gloo backend (2 processes here; set
# trainer.devices); on GPUs `trainer.accelerator=gpu trainer.strategy.process_group_backend=nccl`.
# The DataModule shards its batches over the ranks itself (EpochSeededBatchSampler), so Lightning's
# distributed sampler stays off; the metrics' sum states are reduced over the ranks.
defaults:
  - default

accelerator: cpu
devices: 2
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: gloo
use_distributed_sampler: false

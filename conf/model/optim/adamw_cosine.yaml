# AdamW at ${model.lr} with a cosine schedule over the training epochs (mounted at model.module).
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: ${model.lr}
  weight_decay: 1.0e-4
  # One fused kernel per step for every parameter (CPU and CUDA) instead of about 20 small
  # operations per parameter tensor: the same update, a sixth of the for-loop's time on CPU.
  # With trainer.precision=16-mixed and gradient clipping set it false: a fused optimizer
  # unscales the gradients inside its step, and the run refuses the pair, naming it.
  fused: true
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingLR
  _partial_: true
  T_max: ${trainer.max_epochs}

# AdamW at ${model.lr} with a cosine schedule over the training epochs (mounted at model.module).
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: ${model.lr}
  weight_decay: 1.0e-4
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingLR
  _partial_: true
  T_max: ${trainer.max_epochs}

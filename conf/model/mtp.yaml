# MTP (Cui et al. 2019): M free-form trajectories with independent headings and mode logits
# from the pooled, goal-free scene context; trained on the mode matched by endpoint angle.
name: mtp
num_modes: 3           # M
hidden_dim: 128
lr: 1.0e-3
module:
  _target_: ptnet.lit_module.TrajectoryModule
  net:
    _target_: ptnet.models.nets.mtp.MTP
    context:
      _target_: ptnet.models.encoders.pooled_context.PooledContext
      encoder:
        _target_: ptnet.models.encoders.goal_graph.GoalGraphEncoder
        dims:
          _target_: ptnet.data.features.feature_dims
          samples: ${data.samples}
          history_steps: ${data.history_steps}
          future_steps: ${data.future_steps}
        hidden_dim: ${model.hidden_dim}
        num_layers: 2
    hidden_dim: ${model.hidden_dim}
    future_steps: ${data.future_steps}
    num_modes: ${model.num_modes}
  loss:
    _target_: ptnet.losses.mtp.MTPLoss
    regression_weight: 1.0
    heading_weight: 1.0
    angle_threshold: 5.0   # degrees
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: ${model.lr}
    weight_decay: 1.0e-4
  scheduler:
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_epochs}
  dt: ${data.dt}
  future_steps: ${data.future_steps}
  metrics: ${metrics}

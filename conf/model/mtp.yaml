# MTP (Cui et al. 2019): M free-form trajectories with independent headings and mode logits
# from the pooled, goal-free scene context; trained on the mode matched by endpoint angle.
defaults:
  - encoder: goal_graph   # model.encoder; model/encoder=scene swaps it
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: mtp
num_modes: ${metrics.modes}   # M: the benchmark's K (3 in the paper's comparison: model.num_modes=3)
hidden_dim: 128
lr: 1.0e-3
module:
  net:
    _target_: ptnet.models.nets.mtp.MTP
    context:
      _target_: ptnet.models.encoders.pooled_context.PooledContext
      encoder: ${model.encoder}   # first: its weights drawn before the rest
    hidden_dim: ${model.hidden_dim}
    future_steps: ${data.future_steps}
    num_modes: ${model.num_modes}
  loss:
    _target_: ptnet.losses.mtp.MTPLoss
    regression_weight: 1.0
    heading_weight: 1.0
    angle_threshold: 5.0   # degrees

# MultiPath (Chai et al. 2019): K k-means anchors of the training futures; per anchor a logit
# and a per-step Gaussian offset, from the pooled, goal-free scene context.
name: multipath
num_anchors: 64        # K
kmeans_iterations: 50
hidden_dim: 128
lr: 1.0e-3
module:
  _target_: ptnet.lit_module.TrajectoryModule
  net:
    _target_: ptnet.models.nets.multipath.MultiPath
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
    num_anchors: ${model.num_anchors}
    kmeans_iterations: ${model.kmeans_iterations}
    anchor_seed: ${seed}
  loss:
    _target_: ptnet.losses.multipath.MultiPathLoss
    regression_weight: 1.0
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

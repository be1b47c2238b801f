# CoverNet, static set (Phan-Minh et al. 2020): classification over a fixed epsilon-coverage
# set of the training futures, from the pooled, goal-free scene context.
name: covernet
epsilon: 2.0           # m, coverage radius (largest step distance)
max_set_size: 1024     # M, the largest set and the number of modes
max_candidates: 4096   # candidates the greedy coverage considers at a time
hidden_dim: 128
lr: 1.0e-3
module:
  _target_: ptnet.lit_module.TrajectoryModule
  net:
    _target_: ptnet.models.nets.covernet.CoverNet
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
    epsilon: ${model.epsilon}
    max_set_size: ${model.max_set_size}
    max_candidates: ${model.max_candidates}
    set_seed: ${seed}
  loss:
    _target_: ptnet.losses.covernet.CoverNetLoss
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

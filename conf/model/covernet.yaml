# CoverNet, static set (Phan-Minh et al. 2020): classification over a fixed epsilon-coverage
# set of the training futures, from the pooled, goal-free scene context.
defaults:
  - encoder: goal_graph   # model.encoder; model/encoder=scene swaps it
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: covernet
epsilon: 2.0           # m, coverage radius (largest step distance)
max_set_size: 1024     # M, the largest set and the number of modes
max_candidates: 4096   # candidates the greedy coverage considers at a time
hidden_dim: 128
lr: 1.0e-3
module:
  net:
    _target_: ptnet.models.nets.covernet.CoverNet
    context:
      _target_: ptnet.models.encoders.pooled_context.PooledContext
      encoder: ${model.encoder}   # first: its weights drawn before the rest
    hidden_dim: ${model.hidden_dim}
    future_steps: ${data.future_steps}
    epsilon: ${model.epsilon}
    max_set_size: ${model.max_set_size}
    max_candidates: ${model.max_candidates}
    set_seed: ${seed}
  loss:
    _target_: ptnet.losses.covernet.CoverNetLoss

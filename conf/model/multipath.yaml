# MultiPath (Chai et al. 2019): K k-means anchors of the training futures; per anchor a logit
# and a per-step Gaussian offset, from the pooled, goal-free scene context.
defaults:
  - encoder: goal_graph   # model.encoder; model/encoder=scene swaps it
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: multipath
num_anchors: 64        # K
kmeans_iterations: 50
hidden_dim: 128
lr: 1.0e-3
module:
  net:
    _target_: ptnet.models.nets.multipath.MultiPath
    context:
      _target_: ptnet.models.encoders.pooled_context.PooledContext
      encoder: ${model.encoder}   # first: its weights drawn before the rest
    hidden_dim: ${model.hidden_dim}
    future_steps: ${data.future_steps}
    num_anchors: ${model.num_anchors}
    kmeans_iterations: ${model.kmeans_iterations}
    anchor_seed: ${seed}
  loss:
    _target_: ptnet.losses.multipath.MultiPathLoss
    regression_weight: 1.0

# @package _global_
# The scene encoder (ptnet.models.encoders.scene): the goal graph, then relative-pose attention
# over the actor's neighbours and the lane pieces near it. It reads the samples' scene fields,
# so choosing it (model/encoder=scene) also builds them (data.samples.scene.enabled).
defaults:
  - goal_graph@model.encoder.graph
  - _self_

model:
  encoder:
    _target_: ptnet.models.encoders.scene.SceneEncoder
    hidden_dim: ${model.hidden_dim}
    history_steps: ${data.history_steps}
    lane_points: ${data.samples.scene.lane_points}
    heads: 4
    lane_neighbours: 8       # lane pieces each piece and each agent attends to, and agents each
                             # agent attends to, nearest first (a goal path: twice as many tokens)
    goal_pose_station: 20.0  # m: a goal path's pose is its point this far ahead of the actor
    implementation: auto     # the attention core: fused (numba, CPU), reference (torch ops, any
                             # device), auto: fused on CPU
data:
  samples:
    scene:
      enabled: true

# The goal-graph encoder of every learned net (ptnet.models.encoders.goal_graph); its input
# sizes follow from the data config.
_target_: ptnet.models.encoders.goal_graph.GoalGraphEncoder
dims:
  _target_: ptnet.data.features.feature_dims
  samples: ${data.samples}
  history_steps: ${data.history_steps}
  future_steps: ${data.future_steps}
hidden_dim: ${model.hidden_dim}
num_layers: 2

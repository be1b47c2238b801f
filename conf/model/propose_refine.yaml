# Propose-and-refine (after QCNet and MTR): K mode queries on the scene encoder, a proposal and a
# refinement stage, winner-takes-all regression and mode classification; free-form trajectories.
defaults:
  - encoder: scene   # the scene memory its mode queries attend to (builds the scene fields)
  - _self_
  - optim@module: adamw_cosine
  - module: default

name: propose_refine
num_modes: ${metrics.modes}   # K: the benchmark's
hidden_dim: 128
lr: 1.0e-3
module:
  net:
    _target_: ptnet.models.nets.propose_refine.ProposeRefine
    encoder: ${model.encoder}   # first: built, and its weights drawn, before the decoder
    hidden_dim: ${model.hidden_dim}
    future_steps: ${data.future_steps}
    dt: ${data.dt}
    num_modes: ${model.num_modes}
    heads: 4
    controls: 13   # control points per mode of the smooth displacement from constant velocity
  loss:
    _target_: ptnet.losses.propose_refine.ProposeRefineLoss
    proposal_weight: 1.0
    refinement_weight: 1.0
    classification_weight: 1.0

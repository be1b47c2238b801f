# Constant-velocity baseline: no parameters, nothing to train.
defaults:
  - _self_
  - module: default

name: cv
module:
  net:
    _target_: ptnet.models.nets.constant_velocity.ConstantVelocity
    future_steps: ${data.future_steps}
    dt: ${data.dt}
    modes: ${metrics.modes}   # the held speed first, then constant accelerations around it
  loss: null
  optimizer: null
  scheduler: null

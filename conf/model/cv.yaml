# Constant-velocity baseline: no parameters, nothing to train.
name: cv
module:
  _target_: ptnet.lit_module.TrajectoryModule
  net:
    _target_: ptnet.models.nets.constant_velocity.ConstantVelocity
    future_steps: ${data.future_steps}
    dt: ${data.dt}
  loss: null
  optimizer: null
  scheduler: null
  dt: ${data.dt}
  future_steps: ${data.future_steps}
  metrics: ${metrics}

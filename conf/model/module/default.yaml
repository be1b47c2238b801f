# The LightningModule that trains and evaluates every net (ptnet.lit_module); a model config
# adds its net, loss, optimizer and scheduler.
_target_: ptnet.lit_module.TrajectoryModule
dt: ${data.dt}
future_steps: ${data.future_steps}
metrics: ${metrics}

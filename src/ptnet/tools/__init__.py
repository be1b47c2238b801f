"""Analysis tools over data, checkpoints and sweeps: timing, calibration against real
recordings, the decoder floor, the interaction check, accuracy by traffic, sweep reports and
class curves. Their entry points are the task modules of :mod:`ptnet.tasks`."""

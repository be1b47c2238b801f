"""Argoverse 2 converters: the motion-forecasting and the sensor dataset as scenario sources."""

from ptnet.data.sources.av2.motion import Av2MotionSource
from ptnet.data.sources.av2.sensor import Av2SensorSource

__all__ = ["Av2MotionSource", "Av2SensorSource"]

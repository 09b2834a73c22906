"""Sensor models: numpy only; no GTSAM, no file access."""

from blockgraph.sensors.base import ImageExtent, SensorModel

__all__ = ["ImageExtent", "SensorModel"]

"""blockgraph: factor-graph block adjustment for photogrammetry."""

from blockgraph.errors import (
    BlockgraphError,
    ConvergenceError,
    FileFormatError,
    InvalidInputError,
    SensorModelError,
    UnderconstrainedError,
    UnsupportedFormatError,
)
from blockgraph.frames.geodesy import WGS84, Ellipsoid, LocalFrame
from blockgraph.sensors.base import ImageExtent, SensorModel
from blockgraph.sensors.rpc.model import RpcModel

__version__ = "0.1.0"

__all__ = [
    "BlockgraphError",
    "ConvergenceError",
    "FileFormatError",
    "InvalidInputError",
    "SensorModelError",
    "UnderconstrainedError",
    "UnsupportedFormatError",
    "WGS84",
    "Ellipsoid",
    "LocalFrame",
    "ImageExtent",
    "SensorModel",
    "RpcModel",
    "__version__",
]

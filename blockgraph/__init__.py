"""blockgraph: factor-graph block adjustment for photogrammetry.

The curated public API. Names are loaded on first use (PEP 562), so ``import blockgraph`` is
cheap and has no side effects; ``from blockgraph import adjust_satellite`` imports what it needs.

* errors: :class:`BlockgraphError` and its subclasses;
* frames: :class:`Ellipsoid`, :data:`WGS84`, :class:`LocalFrame`;
* sensors: :class:`SensorModel`, :class:`ImageExtent`, :class:`RpcModel`,
  :class:`PushbroomModel`, :class:`PushbroomCorrection`, :class:`FrameCamera`, :func:`fit_rpc`;
* files: :func:`read_rpc`, :func:`write_rpc_txt`, :func:`write_rpb`, :func:`read_physical_model`,
  :func:`read_dem`, :func:`read_points_csv`, :func:`read_observations_csv`;
* satellite adjustment: :class:`SatelliteBlock`, :class:`BiasModel`, :class:`BiasScope`,
  :class:`RobustLoss`, :class:`SatelliteOptions`, :func:`adjust_satellite`,
  :func:`write_satellite_outputs`;
* simulation: :func:`simulate_zy3_block`, :func:`simulate_kompsat3a_block`,
  :func:`simulate_uav_block`.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from blockgraph.errors import (
    BlockgraphError,
    ConvergenceError,
    FileFormatError,
    InvalidInputError,
    SensorModelError,
    UnderconstrainedError,
    UnsupportedFormatError,
)

__version__ = "0.1.0"

_LAZY = {
    "WGS84": "blockgraph.frames.geodesy",
    "Ellipsoid": "blockgraph.frames.geodesy",
    "LocalFrame": "blockgraph.frames.geodesy",
    "SensorModel": "blockgraph.sensors.base",
    "ImageExtent": "blockgraph.sensors.base",
    "RpcModel": "blockgraph.sensors.rpc.model",
    "fit_rpc": "blockgraph.sensors.rpc.fit",
    "PushbroomModel": "blockgraph.sensors.pushbroom",
    "PushbroomCorrection": "blockgraph.sensors.pushbroom",
    "FrameCamera": "blockgraph.sensors.frame",
    "read_rpc": "blockgraph.io",
    "write_rpc_txt": "blockgraph.io",
    "write_rpb": "blockgraph.io",
    "read_physical_model": "blockgraph.io",
    "read_dem": "blockgraph.io",
    "read_points_csv": "blockgraph.io.tables",
    "read_observations_csv": "blockgraph.io.tables",
    "SatelliteBlock": "blockgraph.graphs.satellite_block",
    "BiasScope": "blockgraph.graphs.satellite_block",
    "BiasModel": "blockgraph.factors.bias",
    "RobustLoss": "blockgraph.factors.robust",
    "SatelliteOptions": "blockgraph.analysis.satellite",
    "adjust_satellite": "blockgraph.analysis.satellite",
    "write_satellite_outputs": "blockgraph.analysis.satellite",
    "simulate_zy3_block": "blockgraph.simulation.satellite",
    "simulate_kompsat3a_block": "blockgraph.simulation.satellite",
    "simulate_uav_block": "blockgraph.simulation.uav",
}

__all__ = [
    "BlockgraphError",
    "ConvergenceError",
    "FileFormatError",
    "InvalidInputError",
    "SensorModelError",
    "UnderconstrainedError",
    "UnsupportedFormatError",
    "__version__",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'blockgraph' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

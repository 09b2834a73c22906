"""File formats at the edge of blockgraph: files in, typed objects out (and back).

* RPC models: :func:`read_rpc` (GDAL/IKONOS text, ``.RPB``, DigitalGlobe XML, DIMAP v1/v2/v3,
  OSSIM ``.geom``, Sat-NeRF JSON, GeoTIFF tags), :func:`detect_rpc_format`,
  :func:`write_rpc_txt`, :func:`write_rpb`.
* Rigorous pushbroom models: :func:`read_physical_model` (Pleiades DIMAP v1 physical model,
  DigitalGlobe XML EPH/ATT/GEO/IMD, USGS CSM line-scan ISD) → ``PushbroomModel``.
* Observation tables: :mod:`blockgraph.io.tables` (points.csv, obs.csv, strips.csv, ASP .gcp).
* DEMs: :func:`read_dem` (SRTM ``.hgt``, geographic GeoTIFF) → ellipsoidal
  :class:`~blockgraph.frames.dem.GridDem`, with an explicit vertical-datum choice
  (:class:`DemVertical`).

Vendor pixel conventions are converted here and nowhere else.
"""

from blockgraph.io.dem import DemVertical, read_dem
from blockgraph.io.physical import read_physical_model
from blockgraph.io.rpc import RpcFormat, detect_rpc_format, read_rpc, write_rpb, write_rpc_txt

__all__ = [
    "DemVertical",
    "RpcFormat",
    "detect_rpc_format",
    "read_dem",
    "read_physical_model",
    "read_rpc",
    "write_rpb",
    "write_rpc_txt",
]

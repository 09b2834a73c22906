"""RPC readers and writers, one module per format family.

* :mod:`~blockgraph.io.rpc.detect` — :func:`read_rpc` (any format, detected from content) and
  :class:`RpcFormat`
* :mod:`~blockgraph.io.rpc.keyvalue` — GDAL/GeoEye/IKONOS/Planet ``KEY: value`` text, OSSIM ``.geom``
* :mod:`~blockgraph.io.rpc.rpb` — DigitalGlobe ``.RPB``
* :mod:`~blockgraph.io.rpc.xml_dg` — DigitalGlobe XML (``isd/RPB``)
* :mod:`~blockgraph.io.rpc.xml_dimap` — Pleiades/SPOT/Pleiades Neo DIMAP v1, v2, v3
* :mod:`~blockgraph.io.rpc.json_rpc` — Sat-NeRF/DFC JSON
* :mod:`~blockgraph.io.rpc.geotiff` — GDAL RPC tags in a TIFF (rasterio, ``[raster]`` extra)
* :mod:`~blockgraph.io.rpc.write` — :func:`write_rpc_txt`, :func:`write_rpb` (exact, atomic)

Every reader returns models in the internal pixel convention (0-based, pixel centre,
``(col, row)``); the per-format conventions are documented in each module.
"""

from blockgraph.io.rpc.detect import RpcFormat, detect_rpc_format, read_rpc
from blockgraph.io.rpc.write import write_rpb, write_rpc_txt

__all__ = ["RpcFormat", "detect_rpc_format", "read_rpc", "write_rpb", "write_rpc_txt"]

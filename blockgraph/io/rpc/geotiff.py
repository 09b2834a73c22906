"""RPCs in GeoTIFF tags (GDAL's ``RPC`` metadata domain), read with rasterio (``[raster]`` extra).

GDAL fills the ``RPC`` domain from the TIFF's RPC tag (RPCCoefficientTag) and, when that is
absent, from ``.RPB`` / ``_RPC.TXT`` sidecar files next to the image. Values are strings;
coefficient fields hold 20 space-separated numbers. ``ERR_BIAS``/``ERR_RAND`` of ``-1`` mean
"unknown". Pixel convention: GDAL's, 0-based pixel centre — no shift. For crops (s2p) the RPC
maps crop pixel coordinates and normalised image coordinates may be far outside ±1.
rasterio is imported lazily, so the rest of :mod:`blockgraph.io` works without it.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from types import ModuleType

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io.rpc.common import COEFF_KEYS, INVERSE_KEYS, SCALAR_KEYS, RpcFields
from blockgraph.sensors.rpc.model import RpcModel

logger = logging.getLogger(__name__)

__all__ = ["read_geotiff_rpc", "import_rasterio"]


def import_rasterio(path: Path, what: str) -> ModuleType:
    """Import rasterio or raise :class:`UnsupportedFormatError` naming the ``[raster]`` extra."""
    try:
        import rasterio
    except ImportError:
        raise UnsupportedFormatError(
            f"reading {what} needs rasterio, which is not installed: pip install 'blockgraph[raster]'",
            path=path,
        ) from None
    return rasterio


def read_geotiff_rpc(path: Path) -> RpcModel:
    """Read the RPC metadata of a GeoTIFF (0-based pixel centres)."""
    rasterio = import_rasterio(path, "RPCs from GeoTIFF tags")
    try:
        with warnings.catch_warnings():
            # sensor-geometry images have no geotransform; that is expected here
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                tags = src.tags(ns="RPC")
    except rasterio.errors.RasterioError as exc:
        raise FileFormatError(f"cannot open as a GeoTIFF: {exc}", path=path) from None
    if not tags:
        raise UnsupportedFormatError(
            "no RPC metadata: expected GDAL RPC tags (LINE_OFF, …, SAMP_DEN_COEFF) in the TIFF",
            path=path,
            field="RPC",
        )
    fields = RpcFields(path, "GeoTIFF")
    for key in SCALAR_KEYS + ("ERR_BIAS", "ERR_RAND"):
        if key in tags:
            fields.scalar(key, tags[key], field=f"RPC/{key}")
    for key in COEFF_KEYS + INVERSE_KEYS:
        if key in tags:
            fields.coeffs(key, tags[key].split(), field=f"RPC/{key}")
    return fields.build(vendor_names={k: f"RPC/{k}" for k in SCALAR_KEYS + COEFF_KEYS})

"""DEM readers: SRTM ``.hgt`` tiles (numpy only) and geographic GeoTIFFs (rasterio, ``[raster]``).

Every reader returns a :class:`~blockgraph.frames.dem.GridDem` of **ellipsoidal** (WGS84)
heights, because that is what RPC and physical sensor models take. Most DEMs hold geoid
(orthometric) heights instead — SRTM is EGM96 by definition — and blockgraph has no hidden geoid
model, so the caller states what to do, explicitly:

* ``geoid_offset_m=N``: ``h = H + N`` with one geoid undulation ``N`` (m) for the whole tile
  (e.g. EGM96 N ≈ 49.5 m around Mont Ventoux). Within one small tile N varies by well under a
  metre or two, which is usually below the DEM's own error.
* ``vertical=DemVertical.ORTHOMETRIC_AS_ELLIPSOIDAL``: use the geoid heights as if they were
  ellipsoidal, knowingly accepting an error of |N| (up to ~100 m; tens of metres in most places).
* ``vertical=DemVertical.ELLIPSOIDAL``: the file's heights are already ellipsoidal (allowed for
  GeoTIFFs whose vertical datum is not declared as a geoid; never for SRTM). A GeoTIFF whose CRS
  is 3-D geographic (EPSG:4979) is ellipsoidal and needs no argument.

Calling without a choice for geoid or undeclared heights raises
:class:`~blockgraph.errors.InvalidInputError` that explains the options.

Grid geometry: SRTM samples are *points* on whole-degree-inclusive lines — a 1201×1201 (3")
or 3601×3601 (1") big-endian int16 grid whose first row is the tile's north edge and first
column its west edge, named after the south-west corner (``N44E005.hgt`` covers lon 5–6°,
lat 44–45°). Voids (-32768) become NaN; any other height outside [:data:`SRTM_H_MIN_M`,
:data:`SRTM_H_MAX_M`] is refused (a little-endian tile read as SRTM's big-endian int16 gave
heights of ±32 km). GeoTIFF samples are taken at pixel centres (GDAL
reports the geotransform of the pixel corner); nodata becomes NaN. Only axis-aligned
geographic (lon/lat degree) GeoTIFFs are accepted; projected DEMs raise
:class:`~blockgraph.errors.UnsupportedFormatError` naming the CRS.
"""

from __future__ import annotations

import logging
import re
import warnings
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.errors import (
    FileFormatError,
    InvalidInputError,
    UnsupportedFormatError,
    closest_key_hint,
)
from blockgraph.frames.dem import GridDem
from blockgraph.io.rpc.geotiff import import_rasterio
from blockgraph.io.tables import H_MIN_M

logger = logging.getLogger(__name__)

__all__ = ["DemVertical", "read_dem", "read_srtm_hgt", "read_geotiff_dem"]


class DemVertical(Enum):
    """What the caller asserts about a DEM's heights (see the module docstring)."""

    ELLIPSOIDAL = "ellipsoidal"  #: heights are already WGS84 ellipsoidal
    ORTHOMETRIC_AS_ELLIPSOIDAL = (
        "orthometric-as-ellipsoidal"  #: geoid heights used unchanged (error = N)
    )


class _Declared(Enum):
    GEOID = "geoid"
    ELLIPSOIDAL = "ellipsoidal"
    UNKNOWN = "unknown"


_HGT_NAME = re.compile(r"^([NS])(\d{2})([EW])(\d{3})", re.I)
_HGT_SIZES = {1201 * 1201 * 2: 1201, 3601 * 3601 * 2: 3601}
_SRTM_VOID = -32768
#: plausible SRTM (EGM96) heights, m: the lower bound of the surface points' heights
#: (:data:`blockgraph.io.tables.H_MIN_M`, below the deepest trench), the upper above Everest
#: (8,849 m); outside is a byte-order mistake or not an SRTM tile
SRTM_H_MIN_M, SRTM_H_MAX_M = H_MIN_M, 9_000.0


def _parse_vertical(vertical: DemVertical | str | None) -> DemVertical | None:
    if vertical is None or isinstance(vertical, DemVertical):
        return vertical
    for v in DemVertical:
        if str(vertical).lower() == v.value:
            return v
    valid = [v.value for v in DemVertical]
    raise InvalidInputError(
        f"unknown vertical choice {vertical!r}: expected one of {valid}{closest_key_hint(str(vertical), valid)}"
    )


def _to_ellipsoidal(
    heights: np.ndarray,
    declared: _Declared,
    path: Path,
    geoid_offset_m: float | None,
    vertical: DemVertical | None,
    what: str,
) -> np.ndarray:
    if geoid_offset_m is not None and vertical is not None:
        raise InvalidInputError(f"{path}: pass either geoid_offset_m or vertical, not both")
    if geoid_offset_m is not None:
        n = float(geoid_offset_m)
        if not np.isfinite(n) or abs(n) > 150:
            raise InvalidInputError(
                f"{path}: geoid_offset_m must be a finite undulation within ±150 m, got {geoid_offset_m!r}"
            )
        if declared is _Declared.ELLIPSOIDAL:
            raise InvalidInputError(
                f"{path}: {what} heights are already ellipsoidal; do not pass geoid_offset_m"
            )
        return heights + n
    if vertical is DemVertical.ORTHOMETRIC_AS_ELLIPSOIDAL:
        logger.info(
            "%s: using geoid heights as ellipsoidal heights (error = geoid undulation)", path
        )
        return heights
    if vertical is DemVertical.ELLIPSOIDAL:
        if declared is _Declared.GEOID:
            raise InvalidInputError(
                f"{path}: {what} heights are geoid (orthometric) heights, not ellipsoidal; pass geoid_offset_m=N or vertical='orthometric-as-ellipsoidal'"
            )
        return heights
    if declared is _Declared.ELLIPSOIDAL:
        return heights
    kind = "geoid (orthometric)" if declared is _Declared.GEOID else "of undeclared vertical datum"
    raise InvalidInputError(
        f"{path}: {what} heights are {kind}, but a GridDem holds ellipsoidal heights: pass geoid_offset_m=N "
        f"(the geoid undulation in m, h = H + N), or vertical='orthometric-as-ellipsoidal' to accept an error of |N|"
        + (
            ", or vertical='ellipsoidal' if you know they are ellipsoidal"
            if declared is _Declared.UNKNOWN
            else ""
        )
    )


def _check_srtm_heights(raw: np.ndarray, path: Path) -> None:
    """Refuse an SRTM grid (big-endian int16 as read) holding a height other than the void value
    outside [:data:`SRTM_H_MIN_M`, :data:`SRTM_H_MAX_M`], naming the first and saying when the
    byte-swapped grid would be plausible (a little-endian tile)."""

    def implausible(a: np.ndarray) -> np.ndarray:
        return (a != _SRTM_VOID) & ((a < SRTM_H_MIN_M) | (a > SRTM_H_MAX_M))

    bad = implausible(raw)
    if not bad.any():
        return
    i, j = (int(v) for v in np.argwhere(bad)[0])
    n_bad = int(bad.sum())
    valid = raw != _SRTM_VOID
    first = (f"{n_bad:,} of its {int(valid.sum()):,} heights (voids, {_SRTM_VOID}, aside) are outside "
             f"[{SRTM_H_MIN_M:g}, +{SRTM_H_MAX_M:g}] m, the first {int(raw[i, j])} m at row {i}, column {j}")  # fmt: skip
    if not implausible(raw.byteswap()).any():
        why = ("its byte order is probably wrong: SRTM .hgt is big-endian int16, and read "
               "little-endian every height is plausible; swap its bytes (e.g. numpy .byteswap())")  # fmt: skip
    else:
        why = "its byte order is probably wrong (SRTM .hgt is big-endian int16), or it is not an SRTM tile"
    raise FileFormatError(f"{first}: {why}", path=path, field="heights")


def read_srtm_hgt(
    path: str | Path,
    *,
    geoid_offset_m: float | None = None,
    vertical: DemVertical | str | None = None,
) -> GridDem:
    """Read an SRTM ``.hgt`` tile (EGM96 heights) into an ellipsoidal :class:`GridDem`."""
    p = Path(path)
    m = _HGT_NAME.match(p.name)
    if m is None:
        raise FileFormatError(
            "cannot locate the SRTM tile: expected a file name like N44E005.hgt (south-west corner)",
            path=p,
            field="file name",
        )
    lat_sw = int(m.group(2)) * (1 if m.group(1).upper() == "N" else -1)
    lon_sw = int(m.group(4)) * (1 if m.group(3).upper() == "E" else -1)
    if abs(lat_sw) > 89 or abs(lon_sw) > 180:
        raise FileFormatError(
            f"tile corner lat {lat_sw}, lon {lon_sw} out of range", path=p, field="file name"
        )
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise FileFormatError(f"cannot read file: {exc.strerror or exc}", path=p) from None
    n = _HGT_SIZES.get(len(data))
    if n is None:
        raise FileFormatError(
            f"expected {1201 * 1201 * 2} bytes (1201x1201, 3\") or {3601 * 3601 * 2} (3601x3601, 1\") of int16, got {len(data)} bytes",
            path=p, field="size",
        )  # fmt: skip
    raw = np.frombuffer(data, dtype=">i2").reshape(n, n)
    _check_srtm_heights(raw, p)
    heights = np.where(raw == _SRTM_VOID, np.nan, raw.astype(float))
    heights = _to_ellipsoidal(
        heights, _Declared.GEOID, p, geoid_offset_m, _parse_vertical(vertical), "SRTM (EGM96)"
    )
    step = 1.0 / (n - 1)
    return GridDem(
        heights,
        lon0_deg=float(lon_sw),
        lat0_deg=float(lat_sw + 1),
        dlon_deg=step,
        dlat_deg=-step,
        name=p.stem,
    )


def _declared_vertical(crs: Any) -> _Declared:
    """What a rasterio CRS says about heights: a geoid vertical CRS, 3-D ellipsoidal, or nothing."""
    wkt = str(crs.to_wkt()).upper()
    if "VERT_CS" in wkt or "VERTCRS" in wkt:
        return (
            _Declared.GEOID
            if any(k in wkt for k in ("EGM", "GEOID", "NAVD", "MSL"))
            else _Declared.UNKNOWN
        )
    return _Declared.ELLIPSOIDAL if crs.to_epsg() == 4979 else _Declared.UNKNOWN


def read_geotiff_dem(
    path: str | Path,
    *,
    geoid_offset_m: float | None = None,
    vertical: DemVertical | str | None = None,
) -> GridDem:
    """Read a geographic (lon/lat) GeoTIFF DEM into an ellipsoidal :class:`GridDem` (band 1)."""
    p = Path(path)
    rasterio = import_rasterio(p, "GeoTIFF DEMs")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(p) as src:
                crs, tr, nodata = src.crs, src.transform, src.nodata
                band = src.read(1).astype(float)
    except rasterio.errors.RasterioError as exc:
        raise FileFormatError(f"cannot open as a GeoTIFF: {exc}", path=p) from None
    if crs is None or not crs.is_geographic:
        name = "none" if crs is None else (crs.to_string() or crs.to_wkt()[:80])
        raise UnsupportedFormatError(
            f"DEM CRS must be geographic lon/lat degrees, got {name}: reproject it first",
            path=p,
            field="CRS",
        )
    if tr.b != 0 or tr.d != 0:
        raise UnsupportedFormatError(
            f"rotated geotransform ({tr.b}, {tr.d}): expected a north-up lon/lat grid",
            path=p,
            field="geotransform",
        )
    if nodata is not None:
        band[band == nodata] = np.nan
    band[~np.isfinite(band)] = np.nan
    heights = _to_ellipsoidal(
        band, _declared_vertical(crs), p, geoid_offset_m, _parse_vertical(vertical), "GeoTIFF DEM"
    )
    return GridDem(
        heights,
        lon0_deg=tr.c + 0.5 * tr.a,
        lat0_deg=tr.f + 0.5 * tr.e,
        dlon_deg=tr.a,
        dlat_deg=tr.e,
        name=p.stem,
    )


def read_dem(
    path: str | Path,
    *,
    geoid_offset_m: float | None = None,
    vertical: DemVertical | str | None = None,
) -> GridDem:
    """Read an SRTM ``.hgt`` or GeoTIFF DEM as ellipsoidal heights (see the module docstring).

    Exactly one of ``geoid_offset_m`` (scalar undulation N, ``h = H + N``) or ``vertical``
    (:class:`DemVertical` or its string value) is required unless the file declares ellipsoidal
    heights. The format is detected from the content (TIFF magic bytes) and the ``.hgt`` name.
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise FileFormatError(f"cannot read file: {exc.strerror or exc}", path=p) from None
    if head in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return read_geotiff_dem(p, geoid_offset_m=geoid_offset_m, vertical=vertical)
    if p.suffix.lower() == ".hgt" or _HGT_NAME.match(p.name):
        return read_srtm_hgt(p, geoid_offset_m=geoid_offset_m, vertical=vertical)
    raise UnsupportedFormatError(
        "unknown DEM format: expected an SRTM .hgt tile or a GeoTIFF", path=p
    )

"""Read a pre-event DTM and a post-event DSM onto one grid for a DEM of difference (``[raster]``).

The post raster is reprojected onto the pre raster's grid (CRS, transform, shape) with
``rasterio.warp.reproject`` (bilinear); nodata becomes NaN. The pre raster must be in a metric
(projected) CRS so that cell areas are in m²; both rasters' heights must share a vertical datum
(the caller's responsibility: blockgraph has no hidden geoid model).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, UnsupportedFormatError

__all__ = ["DemPair", "read_dem_pair", "read_dem_grid"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class DemPair:
    """``pre_z, post_z (rows, cols)`` heights (m) on the pre grid; ``transform`` the GDAL
    geotransform ``(x0, dx, 0, y0, 0, dy)`` of the pre grid (outer corner of the top-left cell),
    ``crs_wkt`` its CRS and ``cell_area_m2``."""

    pre_z: F64
    post_z: F64
    transform: tuple[float, float, float, float, float, float]
    crs_wkt: str
    cell_area_m2: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(left, right, bottom, top)`` for matplotlib's ``imshow``."""
        x0, dx, _, y0, _, dy = self.transform
        rows, cols = self.pre_z.shape
        return (x0, x0 + cols * dx, y0 + rows * dy, y0)


def _read(path: Path):
    import rasterio

    try:
        return rasterio.open(path)
    except rasterio.errors.RasterioIOError as exc:
        raise FileFormatError(f"cannot open raster: {exc}", path=path) from None


def read_dem_pair(pre_path: str | Path, post_path: str | Path) -> DemPair:
    """Read ``pre_path`` and resample ``post_path`` onto its grid."""
    from rasterio.warp import Resampling, reproject

    pre_p, post_p = Path(pre_path), Path(post_path)
    with _read(pre_p) as pre:
        if pre.crs is None or not pre.crs.is_projected:
            raise UnsupportedFormatError(
                f"the pre-event DTM needs a projected (metric) CRS, got {pre.crs}", path=pre_p
            )
        if abs(pre.transform.b) > 0 or abs(pre.transform.d) > 0:
            raise UnsupportedFormatError("rotated geotransforms are not supported", path=pre_p)
        pre_z = pre.read(1, masked=True).astype(float).filled(np.nan)
        transform, crs, shape = pre.transform, pre.crs, pre.shape
    with _read(post_p) as post:
        if post.crs is None:
            raise UnsupportedFormatError("the post-event raster has no CRS", path=post_p)
        src = post.read(1, masked=True).astype(float).filled(np.nan)
        dst = np.full(shape, np.nan)
        with warnings.catch_warnings():
            # rasterio's own use of affine's deprecated ``*`` operator (not ours).
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            reproject(
                src, dst, src_transform=post.transform, src_crs=post.crs, dst_transform=transform, dst_crs=crs,
                src_nodata=np.nan, dst_nodata=np.nan, resampling=Resampling.bilinear,
            )  # fmt: skip
    unit = crs.linear_units_factor[1] if hasattr(crs, "linear_units_factor") else 1.0
    area = abs(transform.a * transform.e) * unit * unit
    gt = (transform.c, transform.a, transform.b, transform.f, transform.d, transform.e)
    return DemPair(pre_z, dst, gt, crs.to_wkt(), float(area))


def read_dem_grid(pre_path: str | Path) -> DemPair:
    """Read only the pre-event DTM (``post_z`` all NaN, to be filled e.g. by gridded points)."""
    p = Path(pre_path)
    with _read(p) as pre:
        if pre.crs is None or not pre.crs.is_projected:
            raise UnsupportedFormatError(
                f"the pre-event DTM needs a projected (metric) CRS, got {pre.crs}", path=p
            )
        if abs(pre.transform.b) > 0 or abs(pre.transform.d) > 0:
            raise UnsupportedFormatError("rotated geotransforms are not supported", path=p)
        z = pre.read(1, masked=True).astype(float).filled(np.nan)
        t, crs = pre.transform, pre.crs
    unit = crs.linear_units_factor[1] if hasattr(crs, "linear_units_factor") else 1.0
    return DemPair(
        z,
        np.full(z.shape, np.nan),
        (t.c, t.a, t.b, t.f, t.d, t.e),
        crs.to_wkt(),
        float(abs(t.a * t.e) * unit * unit),
    )

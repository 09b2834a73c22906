"""The only place blockgraph talks to pyproj.

Every transformer is created here with ``always_xy=True`` (x/lon/easting first) and cached.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from blockgraph.errors import InvalidInputError

__all__ = ["parse_crs", "transformer", "transform_points", "GEODETIC_3D", "ECEF"]

GEODETIC_3D = "EPSG:4979"  #: WGS84 lon/lat/ellipsoidal height
ECEF = "EPSG:4978"  #: WGS84 geocentric


@lru_cache(maxsize=64)
def parse_crs(text: str) -> CRS:
    """Parse a CRS string (``EPSG:32633``, ``EPSG:32633+5773``, a PROJ string, WKT)."""
    try:
        return CRS.from_user_input(text)
    except CRSError as exc:
        raise InvalidInputError(f"cannot parse CRS {text!r}: {exc}") from None


@lru_cache(maxsize=64)
def transformer(src: str, dst: str) -> Transformer:
    """A cached ``Transformer`` from ``src`` to ``dst`` with ``always_xy=True``."""
    return Transformer.from_crs(parse_crs(src), parse_crs(dst), always_xy=True)


def transform_points(src: str, dst: str, points: ArrayLike) -> NDArray[np.float64]:
    """Transform ``points (N, 3)`` (x, y, z in ``src``) to ``dst``; raises on non-finite output."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"points must have shape (N, 3), got {p.shape}")
    x, y, z = transformer(src, dst).transform(p[:, 0], p[:, 1], p[:, 2])
    out = np.column_stack([x, y, z])
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            f"{int(bad.sum())} of {len(p)} points could not be transformed from {src} to {dst} "
            f"(first bad index {int(np.flatnonzero(bad)[0])})"
        )
    return out

"""Digital elevation models as explicit, in-memory height surfaces (no hidden I/O).

A :class:`GridDem` holds a regular lon/lat grid of **ellipsoidal** heights. Files are read in
``blockgraph.io.dem``; geoid heights (SRTM, EGM96/EGM2008 DEMs) must be converted by the caller
with an explicit geoid undulation (``h_ellipsoid = H_orthometric + N``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

__all__ = ["HeightSurface", "GridDem", "ConstantHeight"]

#: positions this close (in grid cells) beyond the outermost nodes still count as on the grid
#: (floating-point rounding of ``lon0 + ix * dlon``)
_EDGE_TOL_CELLS = 1e-9


class HeightSurface(Protocol):
    """Anything that gives an ellipsoidal height for geodetic positions.

    Contract of :meth:`height_at`: an array of the broadcast shape of its inputs holding the
    height, or NaN where the surface has no value (outside its extent, a void, a non-finite
    position); it never raises for such positions, so callers test ``np.isfinite``.
    """

    def height_at(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class ConstantHeight:
    """A flat surface at ellipsoidal height ``h_m``."""

    h_m: float

    def height_at(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> NDArray[np.float64]:
        return np.full(
            np.broadcast(np.asarray(lon_deg), np.asarray(lat_deg)).shape, float(self.h_m)
        )


@dataclass(frozen=True)
class GridDem:
    """Ellipsoidal heights ``heights_m[iy, ix]`` on a regular grid of pixel *centres*.

    Node ``(iy, ix)`` lies at ``lon = lon0_deg + ix * dlon_deg``, ``lat = lat0_deg + iy * dlat_deg``
    (``dlat_deg`` is usually negative: north-up rasters). Bilinear interpolation; outside the
    grid or next to a void (NaN) the height is NaN, and :meth:`valid` says where.
    """

    heights_m: NDArray[np.float64]
    lon0_deg: float
    lat0_deg: float
    dlon_deg: float
    dlat_deg: float
    name: str = field(default="dem", compare=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights_m, dtype=float)
        if h.ndim != 2 or min(h.shape) < 2:
            raise InvalidInputError(
                f"DEM {self.name}: heights must be a 2-D grid of at least 2x2, got shape {h.shape}"
            )
        if (
            self.dlon_deg == 0
            or self.dlat_deg == 0
            or not np.isfinite([self.dlon_deg, self.dlat_deg]).all()
        ):
            raise InvalidInputError(f"DEM {self.name}: grid steps must be finite and non-zero")
        if not np.isfinite(h).any():
            raise InvalidInputError(f"DEM {self.name}: every height is void (NaN)")
        object.__setattr__(self, "heights_m", h)

    def height_at(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> NDArray[np.float64]:
        """Bilinear height at each position (inputs broadcast); NaN where the DEM has no value.

        No value means: outside the grid, one of the four surrounding nodes void (NaN), or a
        non-finite ``lon_deg``/``lat_deg``. Such positions never raise or index out of the grid.
        """
        lon = np.asarray(lon_deg, dtype=float)
        lat = np.asarray(lat_deg, dtype=float)
        fx = (lon - self.lon0_deg) / self.dlon_deg
        fy = (lat - self.lat0_deg) / self.dlat_deg
        ny, nx = self.heights_m.shape
        # NaN positions compare False, so they are outside; the grid indices of outside
        # positions are computed from a dummy 0 (casting NaN to int would give garbage indices).
        # A rounding tolerance keeps the grid's own edge nodes (e.g. its bounds()) inside.
        tol = _EDGE_TOL_CELLS
        inside = (fx >= -tol) & (fx <= nx - 1 + tol) & (fy >= -tol) & (fy <= ny - 1 + tol)
        fx = np.where(inside, fx, 0.0)
        fy = np.where(inside, fy, 0.0)
        ix = np.clip(np.floor(fx), 0, nx - 2).astype(int)
        iy = np.clip(np.floor(fy), 0, ny - 2).astype(int)
        tx = np.clip(fx - ix, 0.0, 1.0)
        ty = np.clip(fy - iy, 0.0, 1.0)
        h = self.heights_m
        out = (
            h[iy, ix] * (1 - tx) * (1 - ty)
            + h[iy, ix + 1] * tx * (1 - ty)
            + h[iy + 1, ix] * (1 - tx) * ty
            + h[iy + 1, ix + 1] * tx * ty
        )
        return np.where(inside, out, np.nan)

    def valid(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> NDArray[np.bool_]:
        return np.isfinite(self.height_at(lon_deg, lat_deg))

    def bounds(self) -> tuple[float, float, float, float]:
        """``(lon_min, lon_max, lat_min, lat_max)`` of the grid's node centres (degrees)."""
        ny, nx = self.heights_m.shape
        lon = (self.lon0_deg, self.lon0_deg + (nx - 1) * self.dlon_deg)
        lat = (self.lat0_deg, self.lat0_deg + (ny - 1) * self.dlat_deg)
        return min(lon), max(lon), min(lat), max(lat)

    def with_offset(self, offset_m: float | NDArray[np.float64]) -> GridDem:
        """Heights plus ``offset_m`` (scalar or grid): e.g. a geoid undulation to get ellipsoidal heights."""
        return GridDem(
            self.heights_m + offset_m,
            self.lon0_deg,
            self.lat0_deg,
            self.dlon_deg,
            self.dlat_deg,
            self.name,
        )

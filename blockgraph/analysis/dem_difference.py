"""DEM of difference (DoD): elevation change between a pre-event DTM and a post-event surface.

The post-event surface is a DSM raster resampled onto the pre-event grid
(:func:`blockgraph.io.dod_rasters.read_dem_pair`) or the adjusted points gridded onto it
(:func:`grid_points`). ``dz = post − pre`` (metres, positive = accumulation/gain, negative =
loss/erosion); cells with ``|dz| < min_change_m`` (the level of detection) count as no change.
Volumes are ``Σ dz · cell_area`` over the gain / loss cells (m³), areas the cell counts times the
cell area (m²). Grids are ``(rows, cols)`` arrays in a metric CRS; ``cell_area_m2`` is the area
of one cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

__all__ = ["DodResult", "dem_of_difference", "grid_points", "plot_dod"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class DodResult:
    """``dz (rows, cols)`` post − pre (NaN where either is missing) and the change budget."""

    dz: F64
    cell_area_m2: float
    min_change_m: float
    loss_volume_m3: float  # positive number: material removed
    gain_volume_m3: float
    net_volume_m3: float  # gain − loss
    loss_area_m2: float
    gain_area_m2: float
    valid_area_m2: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items() if k != "dz"}


def dem_of_difference(
    pre_z: ArrayLike, post_z: ArrayLike, cell_area_m2: float, min_change_m: float = 0.0
) -> DodResult:
    """Change budget of two co-registered grids (same shape, metres)."""
    pre = np.asarray(pre_z, dtype=float)
    post = np.asarray(post_z, dtype=float)
    if pre.shape != post.shape or pre.ndim != 2:
        raise InvalidInputError(
            f"pre and post grids must be 2-D with the same shape, got {pre.shape} and {post.shape}"
        )
    if not (np.isfinite(cell_area_m2) and cell_area_m2 > 0):
        raise InvalidInputError(f"cell_area_m2 must be positive, got {cell_area_m2}")
    if not min_change_m >= 0:
        raise InvalidInputError(f"min_change_m must be >= 0, got {min_change_m}")
    dz = post - pre
    ok = np.isfinite(dz)
    d = np.where(ok, dz, 0.0)
    gain = ok & (d > 0) & (np.abs(d) >= min_change_m)
    loss = ok & (d < 0) & (np.abs(d) >= min_change_m)
    gv = float(d[gain].sum() * cell_area_m2)
    lv = float(-d[loss].sum() * cell_area_m2)
    return DodResult(
        dz, float(cell_area_m2), float(min_change_m), lv, gv, gv - lv,
        float(loss.sum() * cell_area_m2), float(gain.sum() * cell_area_m2), float(ok.sum() * cell_area_m2),
    )  # fmt: skip


def grid_points(
    points_xyz: ArrayLike, x0: float, y0: float, dx: float, dy: float, shape: tuple[int, int]
) -> F64:
    """Mean height per cell of points ``(N, 3)`` on a north-up grid: cell ``(r, c)`` covers
    ``x ∈ [x0 + c·dx, x0 + (c+1)·dx)``, ``y ∈ (y0 − (r+1)·|dy|, y0 − r·|dy|]`` (``x0, y0`` the
    outer corner of the top-left cell, as in a GDAL geotransform). NaN for empty cells."""
    p = np.asarray(points_xyz, dtype=float).reshape(-1, 3)
    rows, cols = shape
    c = np.floor((p[:, 0] - x0) / dx).astype(np.int64)
    r = np.floor((y0 - p[:, 1]) / abs(dy)).astype(np.int64)
    ok = (c >= 0) & (c < cols) & (r >= 0) & (r < rows) & np.isfinite(p[:, 2])
    idx = r[ok] * cols + c[ok]
    s = np.bincount(idx, weights=p[ok, 2], minlength=rows * cols)
    n = np.bincount(idx, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (s / n).reshape(rows, cols)


def plot_dod(
    result: DodResult,
    path: str | Path,
    extent: tuple[float, float, float, float] | None = None,
    title: str = "",
) -> None:
    """PNG map of ``dz`` (loss red, gain blue, symmetric colour scale) with the budget in the title."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    dz = result.dz
    lim = float(np.nanpercentile(np.abs(dz), 99)) if np.isfinite(dz).any() else 1.0
    fig, ax = plt.subplots(figsize=(8, 6))
    im = ax.imshow(dz, cmap="RdBu", vmin=-lim, vmax=lim, extent=extent, interpolation="nearest")
    fig.colorbar(im, ax=ax, label="elevation change post − pre [m]")
    ax.set_title(
        (title + "\n" if title else "")
        + f"loss {result.loss_volume_m3:.1f} m³ / {result.loss_area_m2:.0f} m², gain {result.gain_volume_m3:.1f} m³ / "
        f"{result.gain_area_m2:.0f} m², net {result.net_volume_m3:+.1f} m³",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

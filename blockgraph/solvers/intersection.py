"""Multi-ray forward intersection of ground points with fixed image models (vectorised).

Initialises tie points (and check-point intersections) for the adjustment: each point starts at
the localisation of its first observation at the image's mid height, then Gauss–Newton on its
3×3 normal equations with all bias parameters held fixed, all points at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.factors.rpc_reprojection import RpcReprojection

F64 = NDArray[np.float64]

__all__ = ["forward_intersection"]


def forward_intersection(
    obs: RpcReprojection,
    thetas: Sequence[ArrayLike],
    n_points: int,
    *,
    points_enu0: ArrayLike | None = None,
    iterations: int = 10,
    tol_m: float = 1e-6,
) -> tuple[F64, NDArray[np.bool_]]:
    """Intersect every point's rays; returns ``points_enu (J, 3)`` and ``determined (J,)``.

    ``determined`` is False for points with fewer than two valid rays or a singular geometry
    (they keep their start: the single-ray localisation at mid height).
    """
    k = obs.size
    if points_enu0 is None:
        pts = np.zeros((n_points, 3))
        first = np.full(n_points, -1, dtype=np.int64)
        order = np.arange(k)[::-1]
        first[obs.point_index[order]] = order  # last write wins → the first observation
        for i, im in enumerate(obs.images):
            sel = np.flatnonzero((first >= 0) & (obs.image_index[np.maximum(first, 0)] == i))
            if sel.size == 0:
                continue
            kk = first[sel]
            h = np.full(sel.size, im.model.h_off)
            lon, lat, ok = im.model.localise(obs.uv_px[kk, 0], obs.uv_px[kk, 1], h)
            enu = obs.frame.enu_from_geodetic(
                np.where(ok, lon, im.model.lon_off), np.where(ok, lat, im.model.lat_off), h
            )
            pts[sel] = enu
    else:
        pts = np.asarray(points_enu0, dtype=float).copy()
    n_rays = np.bincount(obs.point_index, minlength=n_points)
    determined = n_rays >= 2
    for _ in range(iterations):
        fams = obs.linearize(pts, thetas)
        h = np.zeros((n_points, 3, 3))
        g = np.zeros((n_points, 3))
        for f in fams:
            assert f.jac_point is not None and f.point_index is not None
            hk = np.einsum("kma,kmc->kac", f.jac_point, f.jac_point).reshape(-1, 9)
            gk = np.einsum("kma,km->ka", f.jac_point, f.residual)
            for c in range(9):
                h[:, c // 3, c % 3] += np.bincount(
                    f.point_index, weights=hk[:, c], minlength=n_points
                )
            for c in range(3):
                g[:, c] += np.bincount(f.point_index, weights=gk[:, c], minlength=n_points)
        ev = np.linalg.eigvalsh(h)
        good = determined & (ev[:, 0] > 1e-10 * np.maximum(ev[:, 2], 1e-300))
        step = np.zeros_like(pts)
        if good.any():
            step[good] = -np.linalg.solve(h[good], g[good][..., None])[..., 0]
        pts = pts + step
        determined = good
        if np.max(np.abs(step), initial=0.0) < tol_m:
            break
    return pts, determined

"""Multi-ray forward intersection of image observations through any sensor models (numpy only).

Used to initialise tie points and to turn check-point observations into ground coordinates.
Gauss–Newton on all points at once: per iteration, every image projects the points it sees in
one vectorised call; the 3×3 normal equations of each point are accumulated with ``np.add.at``
and solved as a batch. Points live in a local ENU frame (metres) during the iterations.

Models with an analytic ``jacobian_ecef(lon, lat, h) -> (projection, J (N,2,3))`` (the RPC
model) use it; others get central finite differences in ENU.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, closest_key_hint
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.base import SensorModel

F64 = NDArray[np.float64]

__all__ = ["IntersectionResult", "intersect", "projection_jacobian_enu"]


@dataclass(frozen=True)
class IntersectionResult:
    """Intersected points (one row per requested point).

    ``points_enu (J, 3)`` in ``frame``; geodetic ``lon_deg, lat_deg, h_m``; ``n_rays`` observations
    used; ``rms_px`` the RMS of the image residuals at the solution; ``sigma_enu_m (J, 3)`` the
    formal standard deviations for the given image sigmas; ``ok`` False for points with fewer than
    two rays, a degenerate geometry, or no convergence (their coordinates are NaN).
    """

    point_ids: tuple[str, ...]
    frame: LocalFrame
    points_enu: F64
    lon_deg: F64
    lat_deg: F64
    h_m: F64
    n_rays: NDArray[np.int64]
    rms_px: F64
    sigma_enu_m: F64
    ok: NDArray[np.bool_]
    iterations: int


def projection_jacobian_enu(
    model: SensorModel, frame: LocalFrame, points_enu: F64
) -> tuple[F64, F64, F64]:
    """``(col, row, J)`` with ``J = d(col,row)/d(points_enu)`` of shape ``(N, 2, 3)``."""
    lon, lat, h = frame.geodetic_from_enu(points_enu)
    jac_ecef = getattr(model, "jacobian_ecef", None)
    if jac_ecef is not None:
        proj, j = jac_ecef(lon, lat, h)
        return proj.col, proj.row, j @ frame.enu_from_ecef_rotation.T
    col, row = model.image_from_ground(lon, lat, h)
    jac = np.empty((points_enu.shape[0], 2, 3))
    eps = 0.05  # metres: well above rounding, far below any curvature scale of a sensor model
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        cp, rp = model.image_from_ground(*frame.geodetic_from_enu(points_enu + d))
        cm, rm = model.image_from_ground(*frame.geodetic_from_enu(points_enu - d))
        jac[:, 0, a] = (cp - cm) / (2 * eps)
        jac[:, 1, a] = (rp - rm) / (2 * eps)
    return col, row, jac


def intersect(
    models: Mapping[str, SensorModel],
    image: tuple[str, ...] | list[str],
    point: tuple[str, ...] | list[str],
    col: F64,
    row: F64,
    *,
    sigma_px: F64 | None = None,
    frame: LocalFrame | None = None,
    max_iterations: int = 20,
    tol_m: float = 1e-4,
) -> IntersectionResult:
    """Intersect the rays of K observations ``(image[k], point[k], col[k], row[k])``.

    Returns one result row per distinct point id, in order of first appearance.
    """
    col = np.asarray(col, dtype=float)
    row = np.asarray(row, dtype=float)
    n_obs = col.shape[0]
    if len(image) != n_obs or len(point) != n_obs or row.shape != (n_obs,):
        raise InvalidInputError("intersect: image, point, col and row must have the same length")
    sig = np.ones(n_obs) if sigma_px is None else np.asarray(sigma_px, dtype=float)
    for name in dict.fromkeys(image):
        if name not in models:
            raise InvalidInputError(
                f"intersect: no sensor model for image {name!r}{closest_key_hint(name, models)}"
            )
    ids = tuple(dict.fromkeys(point))
    index = {pid: j for j, pid in enumerate(ids)}
    pj = np.fromiter((index[p] for p in point), dtype=np.int64, count=n_obs)
    img_names = tuple(dict.fromkeys(image))
    img_idx = {n: i for i, n in enumerate(img_names)}
    ik = np.fromiter((img_idx[n] for n in image), dtype=np.int64, count=n_obs)
    n_pts = len(ids)
    n_rays = np.bincount(pj, minlength=n_pts)

    # Initial guess: localise each point's first observation at its model's mid height.
    first = np.full(n_pts, -1)
    first[pj[::-1]] = np.arange(n_obs)[::-1]
    lon0 = np.full(n_pts, np.nan)
    lat0 = np.full(n_pts, np.nan)
    h0 = np.full(n_pts, np.nan)
    for i, name in enumerate(img_names):
        sel = first[ik[first] == i]
        if sel.size == 0:
            continue
        e = models[name].extent()
        hm = 0.5 * (e.h_min_m + e.h_max_m)
        lo, la = models[name].ground_from_image(col[sel], row[sel], np.full(sel.size, hm))
        jj = pj[sel]
        lon0[jj], lat0[jj], h0[jj] = lo, la, hm
    if frame is None:
        good0 = np.isfinite(lon0)
        if not good0.any():
            raise InvalidInputError("intersect: no observation could be localised")
        frame = LocalFrame(float(np.nanmean(lon0)), float(np.nanmean(lat0)), float(np.nanmean(h0)))
    x = frame.enu_from_geodetic(np.nan_to_num(lon0), np.nan_to_num(lat0), np.nan_to_num(h0))
    active = (n_rays >= 2) & np.isfinite(lon0)
    x[~active] = np.nan
    by_image = [np.flatnonzero(ik == i) for i in range(len(img_names))]
    iterations = 0
    hess = np.zeros((n_pts, 3, 3))
    for _ in range(max_iterations):
        iterations += 1
        hess = np.zeros((n_pts, 3, 3))
        grad = np.zeros((n_pts, 3))
        for i, ks in enumerate(by_image):
            ks = ks[active[pj[ks]]]
            if ks.size == 0:
                continue
            c, r, jac = projection_jacobian_enu(models[img_names[i]], frame, x[pj[ks]])
            res = np.stack([col[ks] - c, row[ks] - r], axis=1) / sig[ks, None]
            jw = jac / sig[ks, None, None]
            bad = ~np.isfinite(res).all(axis=1) | ~np.isfinite(jw).all(axis=(1, 2))
            res[bad] = 0.0
            jw[bad] = 0.0
            np.add.at(hess, pj[ks], np.einsum("kai,kaj->kij", jw, jw))
            np.add.at(grad, pj[ks], np.einsum("kai,ka->ki", jw, res))
        det = np.linalg.det(hess[active]) if active.any() else np.zeros(0)
        singular = np.zeros(n_pts, dtype=bool)
        singular[np.flatnonzero(active)[~(np.abs(det) > 1e-18)]] = True
        active &= ~singular
        x[singular] = np.nan
        if not active.any():
            break
        step = np.zeros((n_pts, 3))
        step[active] = np.linalg.solve(hess[active], grad[active][..., None])[..., 0]
        x[active] += step[active]
        if np.max(np.abs(step[active])) < tol_m:
            break
    # Residual RMS and formal sigmas at the solution.
    rms = np.full(n_pts, np.nan)
    sq = np.zeros(n_pts)
    for i, ks in enumerate(by_image):
        ks = ks[active[pj[ks]]]
        if ks.size == 0:
            continue
        lon, lat, h = frame.geodetic_from_enu(x[pj[ks]])
        c, r = models[img_names[i]].image_from_ground(lon, lat, h)
        np.add.at(sq, pj[ks], (col[ks] - c) ** 2 + (row[ks] - r) ** 2)
    rms[active] = np.sqrt(sq[active] / n_rays[active])
    sigma = np.full((n_pts, 3), np.nan)
    if active.any():
        cov = np.linalg.inv(hess[active])
        sigma[active] = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0, None))
    ok = active & np.isfinite(rms)
    x[~ok] = np.nan
    lon, lat, h = frame.geodetic_from_enu(np.nan_to_num(x))
    nan = ~ok
    return IntersectionResult(
        point_ids=ids, frame=frame, points_enu=x,
        lon_deg=np.where(nan, np.nan, lon), lat_deg=np.where(nan, np.nan, lat), h_m=np.where(nan, np.nan, h),
        n_rays=n_rays, rms_px=rms, sigma_enu_m=sigma, ok=ok, iterations=iterations,
    )  # fmt: skip

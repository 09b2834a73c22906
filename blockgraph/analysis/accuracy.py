"""Accuracy of an adjusted block at surveyed points (check points and GCPs), in pixels and metres.

Definitions (the report contract of the satellite, pushbroom and UAV adjustments):

* **image residuals** are measured minus the projection of the *surveyed* coordinates through the
  adjusted model: ``dcol = col_measured − col(adjusted model, surveyed point)``;
* **ground errors** compare the forward intersection of the point's observations through the
  adjusted models with the surveyed coordinates, in the local ENU frame at the surveyed point:
  ``X`` east, ``Y`` north, ``H`` up along its ellipsoid normal, metres (intersected − surveyed). A point seen in a single image cannot be intersected;
  its planimetric error is taken by localising the observation at the surveyed height
  (mono-plotting) and it has no height error;
* RMSEs: ``rmse_px = sqrt(mean(dcol² + drow²))`` over observations; ``rmse_plane_m =
  sqrt(mean(X² + Y²))``, ``rmse_3d_m = sqrt(mean(X² + Y² + H²))`` over points with a height error.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.base import SensorModel
from blockgraph.sensors.intersection import intersect

F64 = NDArray[np.float64]

__all__ = ["PointErrors", "AccuracySummary", "point_errors", "summarise", "relabel"]


@dataclass(frozen=True)
class PointErrors:
    """Per-observation image residuals and per-point ground errors of surveyed points."""

    obs_image: tuple[str, ...]
    obs_point: tuple[str, ...]
    dcol_px: F64
    drow_px: F64
    point_ids: tuple[str, ...]
    roles: tuple[PointRole, ...]
    dx_m: F64
    dy_m: F64
    dh_m: F64  # NaN for single-ray points
    n_rays: NDArray[np.int64]


@dataclass(frozen=True)
class AccuracySummary:
    count: int
    n_observations: int
    rmse_col_px: float
    rmse_row_px: float
    rmse_px: float
    max_px: float
    rmse_x_m: float
    rmse_y_m: float
    rmse_plane_m: float
    rmse_h_m: float
    rmse_3d_m: float
    max_plane_m: float

    def as_dict(self) -> dict[str, float | int | None]:
        def clean(v: float | int) -> float | int | None:
            return None if isinstance(v, float) and not np.isfinite(v) else v

        return {k: clean(v) for k, v in self.__dict__.items()}


def point_errors(
    models: Mapping[str, SensorModel],
    points: GroundPoints,
    observations: ImageObservations,
    frame: LocalFrame,
    roles: tuple[PointRole, ...] = (PointRole.CHECK, PointRole.GCP),
) -> PointErrors:
    """Image residuals and ground errors of the points with the given roles (surveyed points only)."""
    want = np.array([r in roles for r in points.roles]) & points.has_coordinates
    wanted_ids = {points.ids[j] for j in np.flatnonzero(want)}
    sel = np.array(
        [
            p in wanted_ids and i in models
            for i, p in zip(observations.image, observations.point, strict=True)
        ],
        dtype=bool,
    )
    obs = observations.select(sel) if len(observations) else observations
    jk = points.index_of(list(obs.point)) if len(obs) else np.zeros(0, dtype=np.int64)
    dcol = np.full(len(obs), np.nan)
    drow = np.full(len(obs), np.nan)
    for name in obs.image_names:
        ks = np.flatnonzero(np.array(obs.image) == name)
        j = jk[ks]
        c, r = models[name].image_from_ground(points.lon_deg[j], points.lat_deg[j], points.h_m[j])
        dcol[ks] = obs.col[ks] - c
        drow[ks] = obs.row[ks] - r
    ids = tuple(dict.fromkeys(obs.point))
    n = len(ids)
    dx = np.full(n, np.nan)
    dy = np.full(n, np.nan)
    dh = np.full(n, np.nan)
    n_rays = np.zeros(n, dtype=np.int64)
    if n:
        jp = points.index_of(list(ids))
        truth = frame.enu_from_geodetic(points.lon_deg[jp], points.lat_deg[jp], points.h_m[jp])
        res = intersect(
            models, obs.image, obs.point, obs.col, obs.row, sigma_px=obs.sigma_px, frame=frame
        )
        order = {pid: k for k, pid in enumerate(res.point_ids)}
        ri = np.array([order[p] for p in ids])
        n_rays = res.n_rays[ri]
        ok = res.ok[ri]
        err = frame.local_offsets_enu(res.points_enu[ri], truth)
        dx[ok], dy[ok], dh[ok] = err[ok, 0], err[ok, 1], err[ok, 2]
        # Single-ray points: mono-plot at the surveyed height, one localisation call per image.
        single = np.flatnonzero(~ok)
        if single.size:
            first_obs: dict[str, int] = {}
            for kk, p in enumerate(obs.point):
                first_obs.setdefault(p, kk)
            kks = np.array([first_obs[ids[k]] for k in single])
            imgs = np.array(obs.image, dtype=object)[kks]
            for name in dict.fromkeys(imgs.tolist()):
                sel = imgs == name
                k_sel, kk_sel = single[sel], kks[sel]
                h_s = points.h_m[jp[k_sel]]
                lon, lat = models[name].ground_from_image(obs.col[kk_sel], obs.row[kk_sel], h_s)
                e = frame.local_offsets_enu(frame.enu_from_geodetic(lon, lat, h_s), truth[k_sel])
                good = np.isfinite(e).all(axis=1)
                dx[k_sel[good]], dy[k_sel[good]] = e[good, 0], e[good, 1]
    roles_out = tuple(points.roles[j] for j in jp) if n else ()
    return PointErrors(obs.image, obs.point, dcol, drow, ids, roles_out, dx, dy, dh, n_rays)


def relabel(errors: PointErrors, roles: dict[str, PointRole]) -> PointErrors:
    """The same errors with the points' roles replaced (e.g. another GCP subset of one block)."""
    return replace(
        errors,
        roles=tuple(roles.get(p, r) for p, r in zip(errors.point_ids, errors.roles, strict=True)),
    )


def _rms(a: F64) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def summarise(errors: PointErrors, role: PointRole) -> AccuracySummary:
    """RMSEs over the points of one role (see the module docstring)."""
    pmask = np.array([r is role for r in errors.roles], dtype=bool)
    ids = {p for p, m in zip(errors.point_ids, pmask, strict=True) if m}
    omask = np.array([p in ids for p in errors.obs_point], dtype=bool)
    dc, dr = errors.dcol_px[omask], errors.drow_px[omask]
    dx, dy, dh = errors.dx_m[pmask], errors.dy_m[pmask], errors.dh_m[pmask]
    radial = np.hypot(dc, dr)
    plane = np.hypot(dx, dy)
    has_h = np.isfinite(dh)
    return AccuracySummary(
        count=int(pmask.sum()),
        n_observations=int(omask.sum()),
        rmse_col_px=_rms(dc),
        rmse_row_px=_rms(dr),
        rmse_px=_rms(radial),
        max_px=float(np.nanmax(radial))
        if radial.size and np.isfinite(radial).any()
        else float("nan"),
        rmse_x_m=_rms(dx),
        rmse_y_m=_rms(dy),
        rmse_plane_m=_rms(plane),
        rmse_h_m=_rms(dh),
        rmse_3d_m=_rms(np.sqrt(dx[has_h] ** 2 + dy[has_h] ** 2 + dh[has_h] ** 2)),
        max_plane_m=float(np.nanmax(plane))
        if plane.size and np.isfinite(plane).any()
        else float("nan"),
    )

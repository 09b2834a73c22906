"""Ground → image for :class:`~blockgraph.sensors.pushbroom.model.PushbroomModel`: line-time solve and Jacobian.

For a ground point ``P`` the camera-frame direction at time ``t`` is
``d = ecef_from_camera(t)^T · apparent(P - S(t))``; its tangents ``(d_x/d_z, d_y/d_z)`` must equal
the detector's ``(tan_along(col), tan_across(col))``. :func:`image_from_ecef` takes ``col`` from the
across-track tangent (Newton on the detector model) and solves the along-track residual
``r(t) = d_x/d_z - tan_along(col)`` for ``t``: a coarse scan over the image time span (±25 %)
brackets the root per point, then Illinois regula falsi (a safeguarded secant) converges to 1e-9
line, all points at once. :func:`jacobian_image_from_ecef` differentiates the two imaging
conditions implicitly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import geodetic_from_ecef
from blockgraph.sensors.base import as_float_arrays
from blockgraph.sensors.pushbroom.detector import col_from_tan_across

if TYPE_CHECKING:
    from blockgraph.sensors.pushbroom.model import PushbroomModel

F64 = NDArray[np.float64]

__all__ = [
    "camera_tangents",
    "along_track_residual",
    "image_from_ecef",
    "jacobian_image_from_ecef",
    "jacobian_image_from_correction",
]

_ROW_TOL = 1e-9  # convergence of image_from_ecef, in rows


def camera_tangents(
    model: PushbroomModel, points_ecef: F64, points_h_m: F64, time_s: F64
) -> tuple[F64, F64]:
    """Camera-frame tangents ``(d_x/d_z, d_y/d_z)`` of points ``(N,3)`` seen at times ``(N,)``
    (or one time ``(1,)`` for all points); NaN behind the camera."""
    pose = model.pose_at_time(time_s)
    arrival = model._arrival_from_geometric(
        points_ecef - pose.position_ecef, pose.position_ecef, points_h_m
    )
    look = model._apparent_from_true(arrival, pose.velocity_ecef)
    d = (look[:, None, :] @ pose.ecef_from_camera)[:, 0, :]  # R^T look, broadcasting R (1 or N)
    with np.errstate(divide="ignore", invalid="ignore"):
        dz = np.where(d[:, 2] > 0, d[:, 2], np.nan)
        return d[:, 0] / dz, d[:, 1] / dz


def along_track_residual(
    model: PushbroomModel, points_ecef: F64, points_h_m: F64, time_s: F64, col_guess: F64 | None
) -> tuple[F64, F64]:
    """Along-track residual ``r(t)`` and column for points ``(N,3)`` (heights ``(N,)``) at times ``(N,)``."""
    tx, ty = camera_tangents(model, points_ecef, points_h_m, time_s)
    scale = 1.0 + model.correction.look_angle_scale
    col = col_from_tan_across(model.detector, ty, scale, col_guess)
    ta, _, _, _ = model.detector.tangents(col)
    return tx - scale * ta, col


def image_from_ecef(model: PushbroomModel, points_ecef: ArrayLike) -> tuple[F64, F64]:
    """Project body-fixed points ``(N,3)`` (m); returns ``(col, row)``, NaN where no solution."""
    p = np.atleast_2d(np.asarray(points_ecef, dtype=float))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"points_ecef must have shape (N, 3), got {p.shape}")
    n = p.shape[0]
    p_h = geodetic_from_ecef(p, model.ellipsoid)[2] if model.atmospheric_refraction else np.zeros(n)
    e0, e1 = model.ephemeris.time_span_s
    a0, a1 = model.attitude.time_span_s
    e0, e1 = max(e0, a0), min(e1, a1)
    i0, i1 = model.image_time_span_s
    # Coarse scan over the image time span (plus a margin within the data) to bracket the root.
    lo, hi = max(e0, i0 - 0.25 * (i1 - i0)), min(e1, i1 + 0.25 * (i1 - i0))
    k = int(np.clip((hi - lo) / 0.5, 8, 64)) + 1
    grid = np.linspace(lo, hi, k)
    res = np.empty((k, n))
    for j, tj in enumerate(grid):
        res[j], _ = along_track_residual(model, p, p_h, np.array([tj]), None)  # one pose for all
    # First sign change per point (r decreases or increases monotonically with t).
    sgn = np.sign(res)
    change = (sgn[:-1] * sgn[1:]) <= 0
    change &= np.isfinite(res[:-1]) & np.isfinite(res[1:])
    has = change.any(axis=0)
    j0 = np.argmax(change, axis=0)
    ta = np.where(has, grid[j0], np.nan)
    tb = np.where(has, grid[np.minimum(j0 + 1, k - 1)], np.nan)
    ra = np.where(has, res[j0, np.arange(n)], np.nan)
    rb = np.where(has, res[np.minimum(j0 + 1, k - 1), np.arange(n)], np.nan)
    # Safeguarded secant (Illinois regula falsi keeps the bracket).
    t_tol = _ROW_TOL * float(
        np.min(model.line_time.line_period_at(np.array([0.0, model.n_rows - 1.0])))
    )
    col = np.full(n, np.nan)
    t = np.where(np.abs(ra) < np.abs(rb), ta, tb)
    active = has.copy()
    side = np.zeros(n)
    for _ in range(60):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = (ta[idx] * rb[idx] - tb[idx] * ra[idx]) / (rb[idx] - ra[idx])
        tn = np.where(np.isfinite(tn), tn, 0.5 * (ta[idx] + tb[idx]))
        rn, cn = along_track_residual(
            model, p[idx], p_h[idx], tn, col[idx] if np.isfinite(col[idx]).all() else None
        )
        conv = (np.abs(tn - t[idx]) < t_tol) | (rn == 0)
        t[idx], col[idx] = tn, cn
        same = np.sign(rn) == np.sign(rb[idx])
        # replace b when same sign as b, else a; Illinois: halve the kept end's residual
        ta_i, tb_i, ra_i, rb_i, side_i = ta[idx], tb[idx], ra[idx], rb[idx], side[idx]
        tb_i = np.where(same, tn, tb_i)
        rb_i = np.where(same, rn, rb_i)
        ra_i = np.where(same & (side_i == 1), 0.5 * ra_i, ra_i)
        ta_i = np.where(~same, tn, ta_i)
        ra_i = np.where(~same, rn, ra_i)
        rb_i = np.where(~same & (side_i == -1), 0.5 * rb_i, rb_i)
        side_i = np.where(same, 1.0, -1.0)
        ta[idx], tb[idx], ra[idx], rb[idx], side[idx] = ta_i, tb_i, ra_i, rb_i, side_i
        bad = ~np.isfinite(rn)
        active[idx] = ~(conv | bad)
        t[idx[bad]] = np.nan
    t[active] = np.nan  # not converged
    row = np.atleast_1d(model.line_time.row_from_time(t))
    col = np.where(np.isfinite(row), col, np.nan)
    return col, row


def jacobian_image_from_ecef(
    model: PushbroomModel, points_ecef: ArrayLike, col: ArrayLike, row: ArrayLike
) -> F64:
    """d(col, row)/d(points_ecef) ``(N,2,3)`` (px/m) at projected points ``(col, row)``.

    Implicit differentiation of the two imaging conditions ``tan_x(P,t) = tan_along(col)``,
    ``tan_y(P,t) = tan_across(col)``: exact in ``P`` (pinhole at fixed ``t``), central
    differences in ``t``; the tiny dependence of aberration/refraction on ``P`` is neglected.
    """
    p = np.atleast_2d(np.asarray(points_ecef, dtype=float))
    c, r = as_float_arrays(col, row)
    t = model.time_from_row(r)
    pose = model.pose_at_time(t)
    p_h = (
        geodetic_from_ecef(p, model.ellipsoid)[2]
        if model.atmospheric_refraction
        else np.zeros(len(p))
    )
    rot = pose.ecef_from_camera
    d = np.einsum("nji,nj->ni", rot, p - pose.position_ecef)
    tx, ty = d[:, 0] / d[:, 2], d[:, 1] / d[:, 2]
    dtx_dp = (rot[:, :, 0] - tx[:, None] * rot[:, :, 2]) / d[:, 2:3]
    dty_dp = (rot[:, :, 1] - ty[:, None] * rot[:, :, 2]) / d[:, 2:3]
    period = np.atleast_1d(model.line_time.line_period_at(r))
    dt = 4.0 * period
    txp, typ = camera_tangents(model, p, p_h, t + dt)
    txm, tym = camera_tangents(model, p, p_h, t - dt)
    a, cc = (txp - txm) / (2 * dt), (typ - tym) / (2 * dt)
    scale = 1.0 + model.correction.look_angle_scale
    _, _, dta, dtc = model.detector.tangents(c)
    b, e = -scale * dta, -scale * dtc
    det = a * e - b * cc
    dt_dp = (-dtx_dp * e[:, None] + b[:, None] * dty_dp) / det[:, None]
    dcol_dp = (-a[:, None] * dty_dp + cc[:, None] * dtx_dp) / det[:, None]
    return np.stack([dcol_dp, dt_dp / period[:, None]], axis=1)


def _correction_steps(names: list[str]) -> F64:
    """Finite-difference steps per correction parameter: rad, m, unitless."""
    steps = []
    for name in names:
        if name == "look_scale":
            steps.append(1e-7)
        elif name.split("_")[0] in ("along", "across", "radial"):
            steps.append(1e-2)
        else:
            steps.append(1e-7)
    return np.array(steps)


def jacobian_image_from_correction(
    model: PushbroomModel, points_ecef: ArrayLike, col: ArrayLike, row: ArrayLike
) -> F64:
    """d(col, row)/d(correction parameters) ``(N, 2, P)`` at projected points ``(col, row)``.

    Parameters in :meth:`PushbroomCorrection.parameter_names` order (rad, m, unitless). The two
    imaging conditions ``tan_x = s tan_along(col)``, ``tan_y = s tan_across(col)`` are differentiated
    implicitly: their change with each parameter at fixed ``(P, t, col)`` comes from central
    differences of the corrected pose (cheap: one pose per parameter and sign), then the same
    2x2 solve as :func:`jacobian_image_from_ecef`.
    """
    p = np.atleast_2d(np.asarray(points_ecef, dtype=float))
    c, r = as_float_arrays(col, row)
    t = model.time_from_row(r)
    p_h = (
        geodetic_from_ecef(p, model.ellipsoid)[2]
        if model.atmospheric_refraction
        else np.zeros(len(p))
    )
    corr = model.correction
    base = corr.to_vector()
    names = corr.parameter_names()
    steps = _correction_steps(names)
    scale = 1.0 + corr.look_angle_scale
    ta, tc, dta, dtc = model.detector.tangents(c)
    # Time derivative of the tangents (as in jacobian_image_from_ecef).
    period = np.atleast_1d(model.line_time.line_period_at(r))
    dt = 4.0 * period
    txp, typ = camera_tangents(model, p, p_h, t + dt)
    txm, tym = camera_tangents(model, p, p_h, t - dt)
    a, cc = (txp - txm) / (2 * dt), (typ - tym) / (2 * dt)
    b, e = -scale * dta, -scale * dtc
    det = a * e - b * cc
    out = np.empty((len(p), 2, base.size))
    for k, step in enumerate(steps):
        dv = np.zeros_like(base)
        dv[k] = step
        plus = model.with_correction(corr.with_vector(base + dv))
        minus = model.with_correction(corr.with_vector(base - dv))
        txp, typ = camera_tangents(plus, p, p_h, t)
        txm, tym = camera_tangents(minus, p, p_h, t)
        ds = (plus.correction.look_angle_scale - minus.correction.look_angle_scale) / (2 * step)
        f1 = (txp - txm) / (2 * step) - ds * ta
        f2 = (typ - tym) / (2 * step) - ds * tc
        dt_k = (-f1 * e + b * f2) / det
        dcol_k = (-a * f2 + cc * f1) / det
        out[:, 0, k] = dcol_k
        out[:, 1, k] = dt_k / period
    return out

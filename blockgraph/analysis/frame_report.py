"""Accuracy, report and output files of a frame-camera (UAV / aerial) adjustment.

Same report contract as the satellite adjustment (:mod:`blockgraph.analysis.accuracy`):

* image residuals of surveyed points are measured − projection of the *surveyed* coordinates
  through the adjusted cameras;
* ground errors are the forward intersection of the point's (non-outlier) observations through
  the adjusted cameras minus the surveyed coordinates, in the ENU frame at the surveyed point
  (X east, Y north, H up, metres). A single-ray point is intersected with the horizontal plane at its surveyed
  height: planimetric error only.

Outputs (:func:`write_frame_outputs`, atomically): ``report.json`` (``options``,
``checkpoints``, ``gcps`` with count / rmse_col_px / rmse_row_px / rmse_px / rmse_x_m / rmse_y_m /
rmse_plane_m / rmse_h_m / rmse_3d_m — the pixel figures over the marks used — and
n_excluded_observations / excluded_max_px / n_excluded_far_outside_image (surveyed point projecting
> 10 image diagonals away or behind the camera) / excluded for the marks left out, the check table, per-image GPS residuals, ``termination``,
``iterations``, ``initial_cost``, ``final_cost``, ``outliers``, ``timing``, ``warnings``: what the run
warned about, among them :func:`rejected_gcps`), ``residuals.csv``
(``image,point,role,dcol_px,drow_px,weight,outlier``; ``outlier`` is true for the outliers of
the solve and the rays the robust intersection rejected, as ``outliers`` in the report),
``cameras.csv``
(``image,x,y,z,omega_deg,phi_deg,kappa_deg`` in the output CRS), the adjusted model as COLMAP
text in ``colmap/`` (same frame) and ``residuals.png``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.accuracy import AccuracySummary
from blockgraph.factors.frame import project_with_intrinsics
from blockgraph.frames.helmert import CheckTable, check_table
from blockgraph.frames.map_crs import is_geographic, map_axes_from_enu_rotation, map_from_enu
from blockgraph.frames.opk import opk_from_world_from_cam
from blockgraph.graphs.frame_block import PointRole, triangulate_points
from blockgraph.sensors.frame import FisheyeDistortion
from blockgraph.solvers.frame_adjust import FrameAdjustmentResult, evaluate_block

__all__ = [
    "FrameAccuracy",
    "frame_accuracy",
    "consensus_rays",
    "frame_report_dict",
    "write_frame_outputs",
    "cameras_in_crs",
    "arrow_scale",
    "rejected_gcps",
    "rejected_gcps_named",
    "implausible_checks",
    "rejected_gcp_names",
    "REJECTED_GCP_FRACTION",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FrameAccuracy:
    """Errors at surveyed points (GCPs and check points), indices into the block.

    ``points (P,)`` point indices j; ``d_enu (P, 3)`` intersected − surveyed (dH NaN for
    single-ray points); ``n_rays (P,)`` rays used after dropping outlying rays of ≥ 3-ray points
    (``rejected_obs``, :func:`consensus_rays`). ``obs (M,)`` observation indices k of these points
    and ``obs_residual_px (M, 2)`` measured − projection of the surveyed point; the summaries'
    pixel statistics cover the marks used, not ``excluded_obs (M,)`` (image outliers of the solve
    and rays the intersection rejected), which the report counts separately.
    """

    points: NDArray[np.int64]
    d_enu: F64
    n_rays: NDArray[np.int64]
    obs: NDArray[np.int64]
    obs_residual_px: F64
    checkpoints: AccuracySummary
    gcps: AccuracySummary
    check_table: CheckTable
    rejected_obs: NDArray[np.bool_]  # (K,) control observations dropped by the robust intersection
    excluded_obs: NDArray[np.bool_]  # (M,) of ``obs``: outliers of the solve or the intersection


def _rms(a: F64) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def _summary(d: F64, res_px: F64, n_obs: int) -> AccuracySummary:
    has_h = np.isfinite(d[:, 2])
    radial = np.hypot(res_px[:, 0], res_px[:, 1])
    plane = np.hypot(d[:, 0], d[:, 1])
    return AccuracySummary(
        count=int(len(d)),
        n_observations=n_obs,
        rmse_col_px=_rms(res_px[:, 0]),
        rmse_row_px=_rms(res_px[:, 1]),
        rmse_px=_rms(radial),
        max_px=float(np.nanmax(radial)) if np.isfinite(radial).any() else float("nan"),
        rmse_x_m=_rms(d[:, 0]),
        rmse_y_m=_rms(d[:, 1]),
        rmse_plane_m=_rms(plane),
        rmse_h_m=_rms(d[has_h, 2]),
        rmse_3d_m=_rms(np.linalg.norm(d[has_h], axis=1)),
        max_plane_m=float(np.nanmax(plane)) if np.isfinite(plane).any() else float("nan"),
    )


def consensus_rays(
    result: FrameAdjustmentResult, ks: NDArray[np.int64], threshold: float
) -> NDArray[np.bool_]:
    """Which of one point's rays ``ks (n,)`` (n ≥ 3 observation indices) agree: ``keep (n,)``.

    Every pair of rays is intersected and scored by the median normalised reprojection residual
    of all n rays at its point (least median of squares); a ray is kept when its residual at the
    best pair's point is within ``max(threshold, 3 × that median)``. A pair holding the blunder
    is itself inconsistent (unless the blunder lies along the epipolar line) and predicts the good
    rays badly, so one blunder among ≥ 3 rays is the ray dropped — dropping the worst ray of the
    all-ray intersection can drop a good one instead (the blunder pulls the point towards itself).
    """
    b = result.block
    i = b.obs_image[ks]
    rot, cen = result.world_from_cam_rotation[i], result.centre_enu[i]
    d = np.empty((ks.size, 3))
    for q, (k, ii) in enumerate(zip(ks.tolist(), i.tolist(), strict=True)):
        cam = result.cameras[b.camera_index[ii]]
        x, y = cam.distortion.undistort(
            np.array([(b.obs_uv_px[k, 0] - cam.cx_px) / cam.fx_px]),
            np.array([(b.obs_uv_px[k, 1] - cam.cy_px) / cam.fy_px]),
        )
        d[q] = rot[q] @ np.array([x[0], y[0], 1.0])
    d /= np.linalg.norm(d, axis=1, keepdims=True)

    def residuals(point: F64) -> F64:
        uv = np.empty((ks.size, 2))
        for q, ii in enumerate(i.tolist()):
            cam = result.cameras[b.camera_index[ii]]
            uv[q], _ = project_with_intrinsics(rot[q : q + 1], cen[q : q + 1], point[None], cam)
        r = np.linalg.norm(b.obs_uv_px[ks] - uv, axis=1) / b.obs_sigma_px[ks]
        return np.where(np.isfinite(r), r, np.inf)

    best: tuple[float, F64] | None = None
    for a, c in combinations(range(ks.size), 2):
        proj = np.eye(3)[None] - d[[a, c], :, None] * d[[a, c], None, :]
        m = proj.sum(axis=0)
        if np.linalg.cond(m) > 1e8:  # parallel rays
            continue
        point = np.linalg.solve(m, np.einsum("kab,kb->a", proj, cen[[a, c]]))
        r = residuals(point)
        score = float(np.median(r))
        if best is None or score < best[0]:
            best = (score, r)
    if best is None or not np.isfinite(best[0]):
        return np.ones(ks.size, np.bool_)
    keep = best[1] <= max(threshold, 3.0 * best[0])
    return keep if keep.sum() >= 2 else np.ones(ks.size, np.bool_)


def frame_accuracy(result: FrameAdjustmentResult) -> FrameAccuracy:
    """Check-point and GCP accuracy of an adjustment (see the module docstring)."""
    b = result.block
    n_obs = np.bincount(b.obs_point, minlength=b.n_points)
    ctrl = np.flatnonzero(b.control_mask & (n_obs > 0))
    k_ctrl = np.flatnonzero(np.isin(b.obs_point, ctrl))
    rot, cen, cams = result.world_from_cam_rotation, result.centre_enu, result.cameras
    # Image residuals at the surveyed coordinates.
    surveyed = np.where(np.isfinite(b.control_enu), b.control_enu, np.nan)
    res_px, _, _ = evaluate_block(b, rot, cen, surveyed, cams)
    use = np.zeros(b.obs_image.size, bool)
    use[k_ctrl] = True
    use &= ~result.obs_outlier
    # Robust intersection of >= 3-ray points: pairwise consensus (one blunder among >= 3 rays).
    rejected = np.zeros(b.obs_image.size, bool)
    thr = result.options.flag_threshold(2)
    for j in ctrl.tolist():
        ks = np.flatnonzero(use & (b.obs_point == j))
        if ks.size >= 3:
            bad = ks[~consensus_rays(result, ks, thr)]
            use[bad] = False
            rejected[bad] = True
    pts, n_rays = triangulate_points(b, rot, cen, cams, use)
    est = pts[ctrl].copy()
    # Single-ray points: intersect with the plane at the surveyed height.
    single = np.flatnonzero(n_rays[ctrl] == 1)
    if single.size:
        j = ctrl[single]
        k1 = np.array([np.flatnonzero(use & (b.obs_point == jj))[0] for jj in j])
        i = b.obs_image[k1]
        cams = result.cameras
        d_cam = []
        for k, ii in zip(k1, i, strict=True):
            cam = cams[b.camera_index[ii]]
            x, y = cam.distortion.undistort(
                np.array([(b.obs_uv_px[k, 0] - cam.cx_px) / cam.fx_px]),
                np.array([(b.obs_uv_px[k, 1] - cam.cy_px) / cam.fy_px]),
            )
            d_cam.append([x[0], y[0], 1.0])
        d = np.einsum("nab,nb->na", result.world_from_cam_rotation[i], np.array(d_cam))
        c = result.centre_enu[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (b.control_enu[j, 2] - c[:, 2]) / d[:, 2]
        p = c + t[:, None] * d
        p[:, 2] = np.nan
        est[single] = p
    d_enu = b.frame.local_offsets_enu(est, b.control_enu[ctrl])
    roles = np.array([b.point_roles[j] for j in ctrl], dtype=object)
    summaries = {}
    for role in (PointRole.CHECK, PointRole.GCP):
        sel = roles == role
        ks = k_ctrl[np.isin(b.obs_point[k_ctrl], ctrl[sel])]
        ks = ks[use[ks]]  # pixel statistics over the marks used (rejected ones: excluded_obs)
        summaries[role] = _summary(
            d_enu[sel].reshape(-1, 3), res_px[ks].reshape(-1, 2), int(ks.size)
        )
    chk = roles == PointRole.CHECK
    table = check_table(
        [b.point_names[j] for j in ctrl[chk]],
        est[chk].reshape(-1, 3),
        b.control_enu[ctrl[chk]].reshape(-1, 3),
        frame=b.frame,
    )
    return FrameAccuracy(
        ctrl,
        d_enu,
        n_rays[ctrl],
        k_ctrl,
        res_px[k_ctrl],
        summaries[PointRole.CHECK],
        summaries[PointRole.GCP],
        table,
        rejected,
        ~use[k_ctrl],
    )


def cameras_in_crs(
    result: FrameAdjustmentResult, crs: str, geoid_undulation_m: float | None = None
) -> tuple[F64, F64, F64]:
    """Adjusted camera centres ``(I, 3)`` in ``crs``, ``world_from_cam (I, 3, 3)`` in the CRS's
    axes and omega/phi/kappa ``(I, 3)`` degrees (:mod:`blockgraph.frames.opk`)."""
    b = result.block
    xyz = map_from_enu(result.centre_enu, crs, b.frame, geoid_undulation_m)
    rot = np.empty_like(result.world_from_cam_rotation)
    for i in range(b.n_images):
        rot[i] = (
            map_axes_from_enu_rotation(result.centre_enu[i], crs, b.frame, geoid_undulation_m)
            @ result.world_from_cam_rotation[i]
        )
    return xyz, rot, opk_from_world_from_cam(rot)


FAR_OUTSIDE_DIAGONALS = 10.0  # an excluded mark's surveyed point projecting further than this many
# image diagonals from it (or behind the camera) is counted in n_excluded_far_outside_image


#: The plots :func:`write_frame_outputs` draws (a reused folder's ones it does not draw go).
FRAME_PLOT_FILES = ("residuals.png", "dod.png")


def _excluded(accuracy: FrameAccuracy, b: Any, role: PointRole) -> dict[str, Any]:
    """Marks of ``role`` points left out of the pixel statistics (solve outliers and rays the
    robust intersection rejected): their count and their residuals at the surveyed point."""
    sel = np.array([b.point_roles[j] is role for j in b.obs_point[accuracy.obs]], bool)
    ex = sel & accuracy.excluded_obs
    r = np.hypot(accuracy.obs_residual_px[ex, 0], accuracy.obs_residual_px[ex, 1])
    # a surveyed point that projects far outside the image (behind the camera: NaN, or just in
    # front of its plane: 1e14 px) has no meaningful pixel distance to its mark: counted apart
    cams = [b.cameras[b.camera_index[i]] for i in b.obs_image[accuracy.obs[ex]].tolist()]
    diag = np.array([np.hypot(c.width_px, c.height_px) for c in cams], dtype=float)
    far = ~(r <= FAR_OUTSIDE_DIAGONALS * diag)
    near = r[~far]
    return {
        "n_excluded_observations": int(ex.sum()),
        "excluded_max_px": float(near.max()) if near.size else None,
        "n_excluded_far_outside_image": int(far.sum()),
        "excluded": [
            {"image": b.image_names[b.obs_image[k]], "point": b.point_names[b.obs_point[k]]}
            for k in accuracy.obs[ex].tolist()
        ],
    }


def frame_report_dict(
    result: FrameAdjustmentResult,
    accuracy: FrameAccuracy,
    options: dict[str, Any],
    timing: dict[str, float],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report.json content (satellite schema plus the frame-camera extras)."""
    b = result.block
    images: dict[str, Any] = {}
    used = result.obs_used & ~result.obs_outlier
    for i, name in enumerate(b.image_names):
        ks = used & (b.obs_image == i)
        entry: dict[str, Any] = {
            "n_observations": int((b.obs_image == i).sum()),
            "rms_px": _rms(np.linalg.norm(result.obs_residual_px[ks], axis=1)),
        }
        if b.has_gps[i]:
            g = result.gps_residual_enu[i]
            entry["gps_residual_m"] = {
                "dE": float(g[0]),
                "dN": float(g[1]),
                "dU": float(g[2]),
                "horizontal": float(np.hypot(g[0], g[1])),
            }
            entry["gps_sigma_m"] = {"h": float(b.gps_sigma_h_m[i]), "v": float(b.gps_sigma_v_m[i])}
            entry["gps_outlier"] = bool(result.gps_outlier[i])
        images[name] = entry
    gps_ok = b.has_gps & ~result.gps_outlier
    g = result.gps_residual_enu[gps_ok]
    outliers: list[dict[str, Any]] = [
        {
            "image": b.image_names[b.obs_image[k]],
            "point": b.point_names[b.obs_point[k]],
            "kind": "image",
        }
        for k in np.flatnonzero(result.obs_outlier)
    ]
    outliers += [
        {"image": b.image_names[i], "point": None, "kind": "gps"}
        for i in np.flatnonzero(result.gps_outlier)
    ]
    outliers += [
        {"image": None, "point": b.point_names[j], "kind": "gcp"}
        for j in np.flatnonzero(result.gcp_outlier)
    ]
    outliers += [
        {
            "image": b.image_names[b.obs_image[k]],
            "point": b.point_names[b.obs_point[k]],
            "kind": "intersection",
        }
        for k in np.flatnonzero(accuracy.rejected_obs & ~result.obs_outlier)
    ]
    k_tie = used & b.tie_mask[b.obs_point]
    n_used = int(result.obs_used.sum())
    return {
        "blockgraph_report": "frame",
        "options": options,
        "checkpoints": {
            **accuracy.checkpoints.as_dict(),
            **_excluded(accuracy, b, PointRole.CHECK),
        },
        "gcps": {**accuracy.gcps.as_dict(), **_excluded(accuracy, b, PointRole.GCP)},
        "check_table": accuracy.check_table.rows(),
        "control_points": [
            {
                "point": b.point_names[j],
                "role": b.point_roles[j].value,
                "n_rays": int(n),
                "dE_m": float(d[0]),
                "dN_m": float(d[1]),
                "dH_m": float(d[2]),
            }
            for j, n, d in zip(
                accuracy.points.tolist(), accuracy.n_rays, accuracy.d_enu, strict=True
            )
        ],
        "gps": {
            "count": int(b.has_gps.sum()),
            "inliers": int(gps_ok.sum()),
            "rmse_e_m": _rms(g[:, 0]),
            "rmse_n_m": _rms(g[:, 1]),
            "rmse_u_m": _rms(g[:, 2]),
            "rmse_plane_m": _rms(np.hypot(g[:, 0], g[:, 1])),
        },
        "tie_points": {
            "rmse_px": _rms(np.linalg.norm(result.obs_residual_px[k_tie], axis=1)),
            "n_observations": int(k_tie.sum()),
        },
        "images": images,
        "cameras": [
            {
                "fx_px": c.fx_px,
                "fy_px": c.fy_px,
                "cx_px": c.cx_px,
                "cy_px": c.cy_px,
                # every coefficient of the lens model (Brown k1, k2, k3, p1, p2 or fisheye k1..k4)
                "distortion_model": "fisheye"
                if isinstance(c.distortion, FisheyeDistortion)
                else "brown",
                **dataclasses.asdict(c.distortion),
            }
            for c in result.cameras
        ],
        "termination": result.termination.value,
        "iterations": result.iterations,
        "initial_cost": result.initial_cost,
        "final_cost": result.final_cost,
        "stages": [s.__dict__ for s in result.stages],
        "n_images": b.n_images,
        "n_points": int(np.isfinite(result.points_enu).all(axis=1).sum()),
        "n_observations": n_used,
        "outliers": outliers,
        "timing": {
            "total_s": timing.get("total_s"),
            "solve_s": result.solve_s,
            **{k: v for k, v in timing.items() if k not in ("total_s", "solve_s")},
        },
        **(extra or {}),
    }


#: more than this fraction of the GCPs rejected (their prior an outlier, or every mark of theirs
#: left out) is warned about: the solution rests on a minority of the control (as the satellite
#: adjustment's ``REJECTED_CONTROL_FRACTION``)
REJECTED_GCP_FRACTION = 0.5


def _gcp_rejections(report: dict[str, Any]) -> tuple[list[dict[str, Any]], set[Any], list[str]]:
    """The report's GCP rows (``control_points`` role gcp), the GCPs whose survey is an outlier
    (``outliers`` kind ``gcp``) and those no mark of which was kept (``n_rays`` 0)."""
    cps = [c for c in report.get("control_points") or [] if c.get("role") == "gcp"]
    flagged = {o.get("point") for o in report.get("outliers") or [] if o.get("kind") == "gcp"}
    no_marks = [c["point"] for c in cps if c.get("n_rays") == 0]
    return cps, flagged, no_marks


def _plane_m(c: dict[str, Any]) -> float:
    de, dn = c.get("dE_m"), c.get("dN_m")
    return float(np.hypot(float(de), float(dn))) if de is not None and dn is not None else float("nan")  # fmt: skip


def rejected_gcp_names(report: dict[str, Any]) -> list[str]:
    """The GCPs of the report the robust solve rejected, in ``control_points`` order: the survey
    an outlier (``outliers`` kind ``gcp``) or no mark kept (``n_rays`` 0)."""
    cps, flagged, no_marks = _gcp_rejections(report)
    return [c["point"] for c in cps if c["point"] in flagged or c["point"] in no_marks]


#: check points this far (m, median in plane) from where the adjusted block puts them are not an
#: accuracy figure but a check file in another CRS (or its axes swapped)
IMPLAUSIBLE_CHECK_M = 100.0


def implausible_checks(report: dict[str, Any]) -> str | None:
    """A warning when the check points (two or more) lie, at the median, more than
    :data:`IMPLAUSIBLE_CHECK_M` in plane from their intersection: the ``--checks`` file's CRS line
    or axis order is wrong and the check figures mean nothing (the GCP/GPS consistency test
    before the solve does not see check points)."""
    rows = [r for r in report.get("check_table") or [] if isinstance(r, dict)]
    d = np.array([float(r["horizontal_m"]) for r in rows if isinstance(r.get("horizontal_m"), (int, float))])  # fmt: skip
    d = d[np.isfinite(d)]
    if d.size < 2 or not float(np.median(d)) > IMPLAUSIBLE_CHECK_M:
        return None
    return (f"the {d.size} check points lie {float(np.median(d)):.4g} m (median, in plane) from where the adjusted "
            "block intersects them: their file's CRS line or axis order (x = east / lon first) is probably "
            "wrong, and the check-point figures mean nothing")  # fmt: skip


#: at most this many rejected GCPs are named in :func:`rejected_gcps_named` (the rest: report.json)
NAMED_REJECTED_GCPS = 20


def rejected_gcps_named(report: dict[str, Any]) -> str | None:
    """A warning naming every GCP the robust solve rejected (:func:`rejected_gcp_names`; up to
    :data:`NAMED_REJECTED_GCPS`, then how many more), with what of it was rejected — its survey
    (and how far the solution put it, in plane) or every mark — or None when none was. Before
    review 8d only a majority of rejected GCPs was warned about (:func:`rejected_gcps`, which
    still gives that); one GCP of four silently left out of the control went unsaid, while
    the satellite and pushbroom paths name every one
    (:meth:`blockgraph.analysis.satellite.RejectedGcps.warnings`)."""
    cps, flagged, no_marks = _gcp_rejections(report)
    rejected = [c for c in cps if c["point"] in flagged or c["point"] in no_marks]
    if not rejected:
        return None

    def what(c: dict[str, Any]) -> str:
        kinds = []
        if c["point"] in flagged:
            d = _plane_m(c)
            kinds.append(
                f"survey, {d:.3g} m in plane from the solution" if np.isfinite(d) else "survey"
            )
        if c["point"] in no_marks:
            kinds.append("every mark")
        return f"{c['point']} ({'; '.join(kinds)})"

    listed = ", ".join(what(c) for c in rejected[:NAMED_REJECTED_GCPS])
    more = (
        f", and {len(rejected) - NAMED_REJECTED_GCPS} more (report.json control_points, outliers)"
        if len(rejected) > NAMED_REJECTED_GCPS
        else ""
    )
    return (f"the robust loss rejected {len(rejected)} of {len(cps)} GCP(s): {listed}{more}; they do not "
            "control the adjustment. Check their surveyed coordinates (a blunder, another datum or height "
            "reference, a mislabelled point) and their marks (a wrong photo, point name or pixel position)")  # fmt: skip


def rejected_gcps(report: dict[str, Any]) -> str | None:
    """A warning when the robust solve rejected most GCPs (:data:`REJECTED_GCP_FRACTION`) of the
    report's ``control_points``, or None. A GCP is rejected when its survey is an outlier
    (``outliers`` kind ``gcp``) or when no mark of it was kept (``n_rays`` 0: every mark an
    outlier of the solve or rejected by the intersection). Measured: the real Berlin block
    imported from OpenSfM, both 2 cm GCPs' surveys rejected, one 92 m from its survey; the
    demo's GCPs given the next UTM zone's CRS line, every mark rejected (88 marks 4e14 px from
    the surveyed points) while the prior stood — exit 0 and no word before."""
    cps, flagged, no_marks = _gcp_rejections(report)
    rejected = [c["point"] for c in cps if c["point"] in flagged or c["point"] in no_marks]
    if not cps or len(rejected) <= REJECTED_GCP_FRACTION * len(cps):
        return None

    def names(xs: list[str]) -> str:
        return ", ".join(xs[:5]) + (", ..." if len(xs) > 5 else "")

    far = [c for c in cps if c["point"] in rejected and np.isfinite(_plane_m(c))]
    worst = max(far, key=_plane_m, default=None)
    at = (
        f" ({worst['point']} is {_plane_m(worst):.3g} m from its survey in plane)"
        if worst is not None
        else ""
    )
    kept = [c["point"] for c in cps if c["point"] not in rejected]
    has_gps = bool((report.get("gps") or {}).get("count"))
    if kept:
        what = f"the robust loss rejected {len(rejected)} of {len(cps)} GCPs ({names(rejected)})"
        rests = f"the solution rests on {'the GPS and ' if has_gps else ''}the {len(kept)} GCP(s) it kept ({names(kept)})"
    else:
        what = f"the robust loss rejected every GCP ({len(cps)}: {names(rejected)})"
        rests = "the solution rests on the GPS alone"
    marks = ""
    if no_marks:
        gcps = report.get("gcps") or {}
        ex, n_far = gcps.get("excluded_max_px"), gcps.get("n_excluded_far_outside_image") or 0
        big = (
            f"; up to {ex:.3g} px from the surveyed points" if isinstance(ex, (int, float)) else ""
        )
        if n_far:
            big += f"; {n_far} mark(s) far outside the image the surveyed point projects into"
        marks = f"; every mark of {names(no_marks)} was rejected{big}"
    return (f"{what}{at}{marks}: {rests}. Check the GCPs' coordinates and CRS (the GCP file's first line; "
            "x/y, lon/lat order), their height datum (--geoid-undulation), their marks, and the GPS sigmas "
            "(--gps-sigma-h/-v)")  # fmt: skip


def _fmt(v: float) -> str:
    v = float(v)
    return repr(v) if np.isfinite(v) else ""


def arrow_scale(span_m: float, max_error_m: float) -> tuple[float, float]:
    """Scale factor for error arrows and a round reference length (m) for the legend.

    The largest error is drawn as 10 % of ``span_m`` (the extent of what is plotted; 1 m when
    zero); the reference is the 1-2-5 value nearest to (not above) that largest error."""
    span = span_m if np.isfinite(span_m) and span_m > 0 else 1.0
    err = max_error_m if np.isfinite(max_error_m) and max_error_m > 0 else 0.1 * span
    scale = 0.1 * span / err
    exp10 = 10.0 ** np.floor(np.log10(err))
    ref = max(m * exp10 for m in (1.0, 2.0, 5.0) if m * exp10 <= err * (1 + 1e-9))
    return float(scale), float(ref)


def _plot(result: FrameAdjustmentResult, accuracy: FrameAccuracy, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    b = result.block
    fig, (ax, hx) = plt.subplots(1, 2, figsize=(13, 6))
    ax.plot(result.centre_enu[:, 0], result.centre_enu[:, 1], "k.", ms=4, label="cameras")
    if b.has_gps.any():
        g = result.gps_residual_enu
        ok = b.has_gps
        gh = np.hypot(g[ok, 0], g[ok, 1])
        cspan = float(np.ptp(result.centre_enu[:, :2], axis=0).max(initial=0.0))
        gscale, gref = arrow_scale(cspan, float(np.nanmax(gh)) if np.isfinite(gh).any() else 0.0)
        ax.quiver(
            result.centre_enu[ok, 0], result.centre_enu[ok, 1], g[ok, 0] * gscale, g[ok, 1] * gscale,
            color="0.5", angles="xy", scale_units="xy", scale=1,
            label=f"GPS residual, GPS − estimated centre (x{gscale:.3g}: {gref:.3g} m drawn as {gref * gscale:.3g} m)",
        )  # fmt: skip
        bad = result.gps_outlier
        ax.plot(
            result.centre_enu[bad, 0], result.centre_enu[bad, 1], "rx", ms=9, label="GPS outlier"
        )
    d = accuracy.d_enu
    p = b.control_enu[accuracy.points]
    plane = np.hypot(d[:, 0], d[:, 1])
    # One stated scale for the control arrows, from the span of everything drawn (the cameras of
    # a kite block can span less than the GCPs), with a reference arrow in the legend.
    drawn = np.vstack([result.centre_enu[:, :2], p[:, :2]])
    span = float(np.ptp(drawn[np.isfinite(drawn).all(axis=1)], axis=0).max(initial=0.0))
    scale, ref_m = arrow_scale(span, float(np.nanmax(plane)) if np.isfinite(plane).any() else 0.0)
    for role, colour in ((PointRole.GCP, "tab:blue"), (PointRole.CHECK, "tab:red")):
        sel = np.array([b.point_roles[j] is role for j in accuracy.points], bool)
        if sel.any():
            ax.quiver(
                p[sel, 0], p[sel, 1], d[sel, 0] * scale, d[sel, 1] * scale, color=colour,
                angles="xy", scale_units="xy", scale=1,
                label=f"{role.value} error, intersected − surveyed (x{scale:.3g}: {ref_m:.3g} m drawn as {ref_m * scale:.3g} m)",
            )  # fmt: skip
            ax.plot(p[sel, 0], p[sel, 1], "^", color=colour, ms=6)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    # (below the map: inside it the legend and the reference arrows covered data)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.08), ncol=1, frameon=False)
    ax.set_title("planimetric errors of control points and GPS residuals")
    r = np.linalg.norm(result.obs_residual_px[result.obs_used], axis=1)
    r = r[np.isfinite(r)]
    if r.size:
        # a log count axis: the few outliers stay visible beside thousands of good rays
        thr = result.options.flag_threshold(2) * float(np.median(b.obs_sigma_px))
        below = r[r <= thr]
        rms = float(np.sqrt(np.mean(below**2))) if below.size else float("nan")
        hx.hist(np.clip(r, 0, 10), bins=50, color="tab:gray",
                label=f"{r.size} observations: rms {rms:.3g} px below the threshold, {r.size - below.size} beyond")  # fmt: skip
        hx.axvline(thr, color="r", ls="--", label=f"outlier threshold ({thr:.3g} px)")
        hx.set_yscale("log")
        hx.legend(fontsize=8)
    hx.set_title("image residuals of the solve (observations used)")
    hx.set_xlabel("image residual [px] (clipped at 10)")
    hx.set_ylabel("observations (log)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _enu_geojson(frame: Any, enu: F64, props: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`~blockgraph.io.outputs.geojson_points` of local ENU positions ``enu (N, 3)``."""
    from blockgraph.io.outputs import geojson_points

    enu = np.asarray(enu, dtype=float).reshape(-1, 3)
    lonlath = np.full_like(enu, np.nan)
    ok = np.isfinite(enu).all(axis=1)
    if ok.any():
        lonlath[ok] = np.column_stack(frame.geodetic_from_enu(enu[ok]))
    return geojson_points(lonlath, props)


def _cameras_geojson(result: FrameAdjustmentResult, xyz: F64, opk: F64, crs: str) -> dict[str, Any]:
    """cameras.geojson (RFC 7946: WGS84 lon/lat, ellipsoidal height): one Point per camera centre,
    with cameras.csv's row (x, y, z and omega/phi/kappa in the output CRS) as properties."""
    b = result.block
    props = [{"image": name, "crs": crs, "x": xyz[i, 0], "y": xyz[i, 1], "z": xyz[i, 2],
              "omega_deg": opk[i, 0], "phi_deg": opk[i, 1], "kappa_deg": opk[i, 2]}
             for i, name in enumerate(b.image_names)]  # fmt: skip
    return _enu_geojson(b.frame, result.centre_enu, props)


def _control_geojson(result: FrameAdjustmentResult, acc: Any) -> dict[str, Any]:
    """points.geojson: the GCPs and check points at their surveyed positions (WGS84), with the
    error adjusted − surveyed (dE/dN/dH m, as report.json control_points) and their rays."""
    b = result.block
    js = np.asarray(acc.points, dtype=np.int64).reshape(-1)
    props = [{"id": b.point_names[j], "role": b.point_roles[j].value, "n_rays": int(n),
              "dE_m": float(d[0]), "dN_m": float(d[1]), "dH_m": float(d[2])}
             for j, n, d in zip(js.tolist(), acc.n_rays, acc.d_enu, strict=True)]  # fmt: skip
    return _enu_geojson(b.frame, b.control_enu[js], props)


def write_frame_outputs(
    result: FrameAdjustmentResult,
    out_dir: str | Path,
    crs: str,
    options: dict[str, Any],
    timing: dict[str, float],
    extra: dict[str, Any] | None = None,
    geoid_undulation_m: float | None = None,
    plots: bool = True,
    dod: tuple[Any, tuple[float, float, float, float]] | None = None,
    extra_files: Callable[[Path], Any] | None = None,
    warnings: Sequence[str] = (),
    report_warnings: Callable[[dict[str, Any]], Sequence[str]] | None = None,
    fresh: bool = True,
) -> dict[str, Any]:
    """Write report.json, residuals.csv, cameras.csv (+ cameras.geojson), points.geojson (GCPs and
    check points), colmap/ and residuals.png into ``out_dir``
    atomically; return the report dict. ``dod``: a :class:`~blockgraph.analysis.dem_difference.DodResult`
    and its map extent, written as ``report["dem_of_difference"]`` and ``dod.png``.
    ``extra_files(stage_dir)`` writes further files into the same atomic output (the session).
    ``report["warnings"]``: ``warnings`` (what the run warned about), :func:`rejected_gcps_named`,
    :func:`rejected_gcps` and
    ``report_warnings(report)`` (warnings drawn from the report itself), each once. ``fresh`` (a
    new adjustment): the folder's earlier session files and ``history/`` reports are removed
    (``blockgraph update`` passes False: it continues that session)."""
    from blockgraph.graphs.frame_assembly import FrameModelParts
    from blockgraph.io.colmap import colmap_from_parts, write_colmap_text
    from blockgraph.io.outputs import (
        other_kind_warning,
        staged_output,
        stale_session_outputs,
        write_json,
    )

    b = result.block
    acc = frame_accuracy(result)
    xyz, rot_map, opk = cameras_in_crs(result, crs, geoid_undulation_m)
    report = frame_report_dict(result, acc, options, timing, extra)
    geographic = is_geographic(crs)
    report["output_crs"] = crs
    report["colmap_frame"] = (
        f"local ENU at lon {b.frame.lon0_deg}, lat {b.frame.lat0_deg}, h {b.frame.h0_m} (output CRS is geographic)"
        if geographic
        else crs
    )
    # report.json gcps.rejected: the GCPs the robust solve rejected (as the satellite report's)
    if isinstance(report.get("gcps"), dict):
        report["gcps"]["rejected"] = rejected_gcp_names(report)
    # every rejected GCP named, then (when most are) the majority warning, as the satellite path
    warned = [*warnings, *filter(None, [rejected_gcps_named(report), rejected_gcps(report), implausible_checks(report)])]  # fmt: skip
    if report_warnings is not None:
        warned += list(report_warnings(report))
    other = other_kind_warning(out_dir, "frame")
    if other is not None:
        logging.getLogger(__name__).warning("%s", other)
        warned.append(other)
    report["warnings"] = list(dict.fromkeys(warned))
    # fresh (a new adjustment): the folder's earlier session and its history/ reports are stale
    # (``extra_files`` writes the new session); ``blockgraph update`` passes fresh=False
    # and a plot this run does not draw (--no-plots, no DEM) is the previous run's: removed
    stale = [*FRAME_PLOT_FILES, *(stale_session_outputs(out_dir) if fresh else ())]
    with staged_output(out_dir, stale) as stage:
        # residuals.csv: measured - predicted for every observation (check points: surveyed coordinates).
        pts = np.where(np.isfinite(result.points_enu), result.points_enu, b.control_enu)
        res, _, _ = evaluate_block(
            b, result.world_from_cam_rotation, result.centre_enu, pts, result.cameras
        )
        lines = ["image,point,role,dcol_px,drow_px,weight,outlier"]
        outlier = (
            result.obs_outlier | acc.rejected_obs
        )  # as report["outliers"]: solve + intersection
        for k in range(b.obs_image.size):
            j = int(b.obs_point[k])
            lines.append(
                f"{b.image_names[b.obs_image[k]]},{b.point_names[j]},{b.point_roles[j].value},{_fmt(res[k, 0])},{_fmt(res[k, 1])},"
                f"{_fmt(result.obs_weight[k])},{str(bool(outlier[k])).lower()}"
            )
        (stage / "residuals.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        lines = ["image,x,y,z,omega_deg,phi_deg,kappa_deg"]
        for i, name in enumerate(b.image_names):
            lines.append(",".join([name] + [_fmt(v) for v in xyz[i]] + [_fmt(v) for v in opk[i]]))
        (stage / "cameras.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        write_json(stage / "cameras.geojson", _cameras_geojson(result, xyz, opk, crs))
        write_json(stage / "points.geojson", _control_geojson(result, acc))
        # points_enu is (J, 3), so this is a (J,) mask, not a scalar
        keep = cast(NDArray[np.bool_], np.isfinite(result.points_enu).all(axis=1))
        new_index = np.cumsum(keep) - 1
        k_keep = keep[b.obs_point] & result.obs_used & ~result.obs_outlier
        if geographic:
            cen_out, rot_out, pts_out = (
                result.centre_enu,
                result.world_from_cam_rotation,
                result.points_enu[keep],
            )
        else:
            cen_out, rot_out = xyz, rot_map
            pts_out = (
                map_from_enu(result.points_enu[keep], crs, b.frame, geoid_undulation_m)
                if keep.any()
                else np.zeros((0, 3))
            )
        parts = FrameModelParts(
            b.image_names, result.cameras, b.camera_index, rot_out, cen_out,
            tuple(n for n, kp in zip(b.point_names, keep, strict=True) if kp), pts_out,
            b.obs_image[k_keep], new_index[b.obs_point[k_keep]], b.obs_uv_px[k_keep],
        )  # fmt: skip
        write_colmap_text(colmap_from_parts(parts), stage / "colmap")
        if plots:
            _plot(result, acc, stage / "residuals.png")
        if dod is not None:
            from blockgraph.analysis.dem_difference import plot_dod

            report["dem_of_difference"] = dod[0].as_dict()
            if plots:
                plot_dod(dod[0], stage / "dod.png", extent=dod[1], title="DEM of difference")
        if extra_files is not None:
            extra_files(stage)
        write_json(stage / "report.json", report)
    return report

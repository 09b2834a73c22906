"""Rigorous pushbroom adjustment end to end: solve, adjusted models, accuracy, RPC regeneration, outputs.

* :func:`solve_pushbroom` (:mod:`blockgraph.solvers.pushbroom`, re-exported here with
  :class:`PushbroomSolution`, :class:`CorrectionEstimate` and :func:`check_sigmas`) runs the
  engine of :func:`blockgraph.solvers.adjust.adjust` on a
  :class:`~blockgraph.graphs.pushbroom_block.PushbroomBlockProblem`;
* :func:`adjust_pushbroom` is the one library call behind ``blockgraph adjust pushbroom``:
  problem → solve → adjusted :class:`~blockgraph.sensors.pushbroom.PushbroomModel`\\ s → check
  point and GCP accuracy (:mod:`blockgraph.analysis.accuracy`) → RPC00B fitted to every adjusted
  model (:func:`~blockgraph.sensors.rpc.fit.fit_rpc`);
* :func:`write_pushbroom_outputs` writes report.json (the satellite adjustment's schema plus the
  correction parameters with sigmas), residuals.csv, points.csv, rpc/<image>_RPC.TXT and
  residuals.png atomically; :func:`predicted_check_rmse` gives the covariance-predicted check RMSE.

Correction parameters are reported in theta units: attitude polynomial coefficients in µrad
(``roll_k_urad`` multiplies ``tau**k``, ``tau`` the group's normalised time), position bias in m
(orbital along/across/radial, radial up), look-angle scale in ppm.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.accuracy import AccuracySummary, PointErrors, point_errors, summarise
from blockgraph.analysis.block_outputs import (
    geojson_skipped,
    previous_outputs,
    solution_report,
    write_block_files,
)
from blockgraph.analysis.satellite import RejectedGcps, refuse_rejected_redundancy, rejected_gcps
from blockgraph.errors import (
    ConvergenceError,
    InvalidInputError,
    SensorModelError,
    UnderconstrainedError,
)
from blockgraph.factors.pushbroom_reprojection import CorrectionSet, PushbroomReprojection
from blockgraph.factors.robust import RobustLoss, RobustSchedule
from blockgraph.graphs.observations import GroundPoints, PointRole
from blockgraph.graphs.pushbroom_block import (
    DEFAULT_GCP_SIGMA_H_M,
    DEFAULT_GCP_SIGMA_XY_M,
    PushbroomBlock,
    PushbroomBlockProblem,
    PushbroomProblemInfo,
)
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.sensors.rpc.fit import RpcFitResult, fit_rpc
from blockgraph.solvers.adjust import SolverOptions
from blockgraph.solvers.lm import LMOptions
from blockgraph.solvers.pushbroom import (
    MAX_GROUND_DILUTION,
    CorrectionEstimate,
    PushbroomSolution,
    check_sigmas,
    solve_pushbroom,
)

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

__all__ = [
    "CorrectionEstimate",
    "PushbroomSolution",
    "solve_pushbroom",
    "check_sigmas",
    "PushbroomOptions",
    "PushbroomAdjustment",
    "adjust_pushbroom",
    "report_dict",
    "write_pushbroom_outputs",
    "predicted_check_rmse",
    "MAX_OUTLIER_FRACTION",
]

#: A solution whose robust loss rejected more than this fraction of the image observations is
#: refused (:func:`adjust_pushbroom` raises :class:`~blockgraph.errors.ConvergenceError`).
MAX_OUTLIER_FRACTION = 0.5


# ---------------------------------------------------------------------- end to end
@dataclass(frozen=True)
class PushbroomOptions:
    """Options of a pushbroom adjustment (the defaults of ``blockgraph adjust pushbroom``).

    ``attitude_order``: 0 = constant roll/pitch/yaw offsets, N adds ``tau**1..N`` drifts;
    ``position``/``look_scale``: also estimate a constant orbital position bias (m) / a
    look-angle scale (ppm), each with a zero-mean prior of ``position_prior_sigma_m`` /
    ``look_scale_prior_sigma_ppm`` when given (physically: the ephemeris and calibration accuracy);
    ``attitude_prior_sigma_urad``: optional weak prior on every attitude coefficient;
    ``max_dilution``: directions of the corrections whose ground-equivalent a-priori sigma
    exceeds this many median observation sigmas on the ground are reported as under-constrained
    (:func:`check_sigmas`, :data:`~blockgraph.solvers.pushbroom.MAX_GROUND_DILUTION`);
    ``max_sigma``: so are directions with a larger a-priori sigma in theta units
    (µrad / m / ppm, a gross test); ``scale_covariance``: scale sigmas by σ0²;
    ``rpc_fit``: regenerate RPC00B (grid ``rpc_n_xy`` × ``rpc_n_h`` over each image and its
    height range).
    """

    attitude_order: int = 0
    position: bool = False
    look_scale: bool = False
    position_prior_sigma_m: float | None = None
    look_scale_prior_sigma_ppm: float | None = None
    attitude_prior_sigma_urad: float | None = None
    robust: RobustLoss = RobustLoss.TUKEY
    tukey_threshold: float = 4.685
    gcp_sigma_xy_m: float = DEFAULT_GCP_SIGMA_XY_M
    gcp_sigma_h_m: float = DEFAULT_GCP_SIGMA_H_M
    max_iterations: int = 50
    gcp_ids: tuple[str, ...] | None = None
    rpc_fit: bool = True
    rpc_n_xy: int = 15
    rpc_n_h: int = 7
    rank_rtol: float = 1e-10
    max_sigma: float = 1e4
    max_dilution: float = MAX_GROUND_DILUTION
    scale_covariance: bool = True

    def __post_init__(self) -> None:
        for name in ("gcp_sigma_xy_m", "gcp_sigma_h_m", "tukey_threshold"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"option {name} must be positive, got {v}")
        for name in (
            "position_prior_sigma_m",
            "look_scale_prior_sigma_ppm",
            "attitude_prior_sigma_urad",
        ):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"option {name} must be positive, got {v}")
        for name in ("max_sigma", "max_dilution"):  # inf disables the test
            v = getattr(self, name)
            if not v > 0:
                raise InvalidInputError(
                    f"option {name} must be positive (inf disables it), got {v}"
                )
        if self.max_iterations < 1:
            raise InvalidInputError(f"max_iterations must be >= 1, got {self.max_iterations}")
        CorrectionSet(self.attitude_order, self.position, self.look_scale)  # validates the order

    @property
    def corrections(self) -> CorrectionSet:
        return CorrectionSet(self.attitude_order, self.position, self.look_scale)

    def prior_sigmas(self) -> dict[str, float]:
        out: dict[str, float] = {}
        if self.attitude_prior_sigma_urad is not None:
            out["attitude"] = self.attitude_prior_sigma_urad
        if self.position and self.position_prior_sigma_m is not None:
            out.update(
                {f"{a}_m": self.position_prior_sigma_m for a in ("along", "across", "radial")}
            )
        if self.look_scale and self.look_scale_prior_sigma_ppm is not None:
            out["look_scale_ppm"] = self.look_scale_prior_sigma_ppm
        return out

    def as_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "gcp_ids"}
        d["robust"] = self.robust.value
        d["parameters"] = list(self.corrections.param_names)
        return d

    def solver_options(self) -> SolverOptions:
        schedule = (
            RobustSchedule.tukey(self.tukey_threshold)
            if self.robust is RobustLoss.TUKEY
            else RobustSchedule.from_loss(self.robust)
        )
        return SolverOptions(robust=schedule, lm=LMOptions(max_iterations=self.max_iterations),
                             rank_rtol=self.rank_rtol, scale_covariance=self.scale_covariance)  # fmt: skip


@dataclass(frozen=True)
class PushbroomAdjustment:
    """Everything one pushbroom adjustment produced."""

    block: PushbroomBlock
    options: PushbroomOptions
    problem: PushbroomBlockProblem
    info: PushbroomProblemInfo
    solution: PushbroomSolution
    models: dict[str, PushbroomModel]
    points: GroundPoints  # the block's points with the roles of this run
    errors: PointErrors
    checkpoints: AccuracySummary
    gcps: AccuracySummary
    initial_checkpoints: AccuracySummary
    rpc_fits: dict[str, RpcFitResult]
    rpc_fit_errors: dict[str, str] = field(default_factory=dict)  # image -> why the fit failed
    timing: dict[str, float] = field(default_factory=dict)
    #: what the run warned about (also logged or printed): GCPs the robust loss rejected, RPC
    #: regenerations that failed, and what the CLI adds (a coarse RPC fit, another body);
    #: report.json ``warnings``
    warnings: list[str] = field(default_factory=list)

    @property
    def rejected(self) -> RejectedGcps:
        """The GCPs the robust loss took no control from (report.json ``gcps.rejected*``)."""
        return _rejected_gcps(self.solution, self.block, self.info)

    @property
    def rpc_fit_max_px(self) -> float:
        """Largest RPC fit error (fit and check grids) over the images, px."""
        vals = [max(f.fit_max_px, f.check_max_px if np.isfinite(f.check_max_px) else 0.0) for f in self.rpc_fits.values()]  # fmt: skip
        return max(vals, default=float("nan"))


def _run_points(block: PushbroomBlock, gcp_ids: tuple[str, ...] | None) -> GroundPoints:
    return block.points.with_gcp_subset(gcp_ids)


def _fit_extent(model: PushbroomModel, pts: GroundPoints) -> ImageExtent:
    """The image and the height range of the block's surveyed points ± 500 m (within the model's)."""
    e = model.extent()
    has = pts.has_coordinates
    if not has.any():
        return e
    lo = max(e.h_min_m, float(pts.h_m[has].min()) - 500.0)
    hi = min(e.h_max_m, float(pts.h_m[has].max()) + 500.0)
    return dataclasses.replace(e, h_min_m=lo, h_max_m=hi) if hi > lo else e


def _gcp_deviations(block: PushbroomBlock, pts: GroundPoints) -> list[tuple[str, str, float]]:
    """``(point, image, px)`` for GCP observations, largest first: the distance of each residual
    through the unadjusted model from its image's median residual. The unadjusted attitude error
    is nearly a shift of the image, so a blundered GCP stands out by its deviation."""
    o = block.observations
    gcp = {pts.ids[j] for j in np.flatnonzero(pts.role_mask(PointRole.GCP) & pts.has_coordinates)}
    out: list[tuple[str, str, float]] = []
    for m in block.models:
        ks = [k for k in range(len(o)) if o.image[k] == m.name and o.point[k] in gcp]
        if not ks:
            continue
        j = pts.index_of([o.point[k] for k in ks])
        c, r = m.image_from_ground(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        d = np.column_stack([o.col[ks] - c, o.row[ks] - r])
        dev = np.hypot(*(d - np.median(d, axis=0)).T)
        out += [(o.point[k], m.name, float(v)) for k, v in zip(ks, dev, strict=True)]
    return sorted(out, key=lambda t: -t[2] if np.isfinite(t[2]) else -np.inf)


#: a GCP residual through the unadjusted model this many times the median deviation (and
#: ``BLUNDER_MIN_PX``) stands out as a blunder; without one, a refused solution is an underfit
BLUNDER_FACTOR = 5.0
BLUNDER_MIN_PX = 20.0


def _check_determined(sol: PushbroomSolution, opts: PushbroomOptions) -> None:
    """Refuse a solution the robust loss left undetermined, as the satellite adjustment does: a
    negative redundancy after its rejections (e.g. every GCP prior rejected: GCP heights in
    feet), or a posterior sigma above ``opts.max_sigma`` (theta units) — the a-priori test of
    :func:`~blockgraph.solvers.pushbroom.check_sigmas` runs with every observation's weight,
    before the loss rejected any (measured: a yaw at ±17,342 µrad written as a result)."""
    refuse_rejected_redundancy(sol, opts.robust.value)
    n_rej = int(np.count_nonzero(~(sol.weights > 1e-12)))
    g_rej = int(np.count_nonzero(~(sol.gcp_weights > 1e-12)))
    if not np.isfinite(opts.max_sigma) or not (n_rej or g_rej):
        # nothing rejected: the a-priori test saw the same information (a noisy block's σ0-scaled
        # sigmas are no reason to refuse it)
        return
    # the a-priori test's units: sigmas without the σ0 scaling of the posterior
    unscale = 1.0 / np.sqrt(sol.covariance_scale) if sol.covariance_scale > 0 else 1.0
    bad = [(e.group, n, float(sg) * unscale) for e in sol.estimates for n, sg in zip(e.names, e.sigmas, strict=True)
           if not float(sg) * unscale <= opts.max_sigma]  # fmt: skip
    if bad:
        listed = ", ".join(f"{g}.{n} ±{sg:.3g}" for g, n, sg in bad[:8])
        raise UnderconstrainedError(
            f"the {opts.robust.value} loss rejected {n_rej} of {sol.weights.size} image observations and "
            f"{g_rej} of {sol.gcp_weights.size} GCP priors: what it kept no longer determines "
            f"{len(bad)} correction parameter(s) (posterior sigma above {opts.max_sigma:g} µrad / m / ppm): "
            f"{listed}{', ...' if len(bad) > 8 else ''}. Check the GCP table (datum, CRS, unit (feet?), "
            "height reference: --geoid-undulation) and the marks, or give realistic sigmas",
            free=[f"{g}.{n}" for g, n, _ in bad],
        )


def _check_plausible(
    block: PushbroomBlock,
    pts: GroundPoints,
    sol: PushbroomSolution,
    checkpoints: AccuracySummary,
    initial: AccuracySummary,
    attitude_order: int = 0,
) -> None:
    """Refuse a solution that is evidently wrong rather than write it: the robust loss rejected
    most observations (more than :data:`MAX_OUTLIER_FRACTION`), or the check points got much worse
    (RMSE after > 2 × before + 1 px). Both happen when the GCPs are blundered beyond what the
    robust loss can separate (measured, 12 GCPs on a synthetic strip with 6 of them moved by up
    to 1.5 km: 9 of 12 observations flagged, checks 5.5 px → 113 px, yaw 4.3e4 µrad)."""
    n_out, n_obs = int(np.count_nonzero(sol.outliers)), int(sol.outliers.size)
    too_many = n_obs > 0 and n_out > MAX_OUTLIER_FRACTION * n_obs
    before, after = initial.rmse_px, checkpoints.rmse_px
    worse = bool(np.isfinite(before) and np.isfinite(after) and after > 2.0 * before + 1.0)
    if not (too_many or worse):
        return
    why = []
    if too_many:
        why.append(f"the robust loss rejected {n_out} of the {n_obs} image observations")
    if worse:
        why.append(f"the check points got worse ({before:.2f} px before, {after:.2f} px after)")
    all_devs = [d for d in _gcp_deviations(block, pts) if np.isfinite(d[2])]
    devs = all_devs[:5]
    hint = ", ".join(f"{p} in {i} {v:.0f} px" for p, i, v in devs)
    vals = np.array([d[2] for d in all_devs])
    standout = bool(
        vals.size and vals[0] > max(BLUNDER_MIN_PX, BLUNDER_FACTOR * float(np.median(vals)))
    )
    blunders = (
        "several GCPs are wrong (coordinates of another point, a shifted datum, geoid heights)"
        f"{f'; GCP residuals farthest from the median through the unadjusted model: {hint}' if hint else ''}. "
        "Check or drop them (--gcps), or raise the image/GCP sigmas if the observations are that poor"
    )
    underfit = (
        f"the correction model is too simple for the attitude error (attitude order {attitude_order}: a "
        "drift it cannot follow leaves residuals the robust loss rejects): give --attitude-order "
        f"{attitude_order + 1}, or --robust huber, which down-weights without rejecting"
    )
    # (no GCP stands out through the unadjusted model: a drift, not a blunder — before, an
    # order-0 fit of a drifting strip was blamed on "several GCPs")
    per_image: dict[str, int] = {}
    for _p, img, _v in all_devs:
        per_image[img] = per_image.get(img, 0) + 1
    if min(per_image.values(), default=0) < 3:
        # (with 1 or 2 marks an image's deviations from their median cannot single one out)
        lead = f"Either {blunders}; or {underfit}."
    elif standout:
        lead = f"Most likely {blunders}; or {underfit}."
    else:
        lead = f"Most likely {underfit}; or {blunders}."
    raise ConvergenceError(
        f"the adjustment reached an implausible solution: {' and '.join(why)}. {lead}"
    )


def adjust_pushbroom(
    block: PushbroomBlock,
    options: PushbroomOptions | None = None,
    *,
    callback: Callable[[int, float, float], None] | None = None,
) -> PushbroomAdjustment:
    """Adjust the block's attitude (and optionally position/look-angle) corrections; evaluate checks.

    Raises :class:`~blockgraph.errors.UnderconstrainedError` before the solve for a set-up the
    observations do not determine, and :class:`~blockgraph.errors.ConvergenceError` after it for
    an evidently wrong solution (most observations rejected, or the check points much worse).
    """
    opts = options or PushbroomOptions()
    t0 = time.perf_counter()
    problem, info = block.problem(
        opts.corrections, gcp_ids=opts.gcp_ids, default_sigma_xy_m=opts.gcp_sigma_xy_m,
        default_sigma_h_m=opts.gcp_sigma_h_m, prior_sigmas=opts.prior_sigmas() or None,
    )  # fmt: skip
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    images = tuple(
        tuple(n for n, g in zip(block.image_names, info.image_group, strict=True) if g == q)
        for q in range(len(info.group_names))
    )
    sol = solve_pushbroom(problem, opts.solver_options(), max_sigma=opts.max_sigma,
                          max_dilution=opts.max_dilution, images=images,
                          time_frames_s=info.group_time_frame_s, callback=callback)  # fmt: skip
    t_solve = time.perf_counter() - t1
    obs = problem.observations
    models = {
        im.name: obs.corrected_model(i, sol.thetas[im.group]) for i, im in enumerate(obs.images)
    }
    pts = _run_points(block, opts.gcp_ids)
    errors = point_errors(models, pts, block.observations, block.frame)
    raw = {m.name: m for m in block.models}
    initial = summarise(
        point_errors(raw, pts, block.observations, block.frame, roles=(PointRole.CHECK,)),
        PointRole.CHECK,
    )
    checkpoints = summarise(errors, PointRole.CHECK)
    _check_plausible(block, pts, sol, checkpoints, initial, opts.attitude_order)
    _check_determined(sol, opts)  # (after: its diagnosis of rejected marks is the more specific)
    t2 = time.perf_counter()
    fits: dict[str, RpcFitResult] = {}
    fit_errors: dict[str, str] = {}
    if opts.rpc_fit:
        for n, m in models.items():
            try:
                fits[n] = fit_rpc(m, extent=_fit_extent(m, pts), n_xy=opts.rpc_n_xy, n_h=opts.rpc_n_h, name=n)  # fmt: skip
            except SensorModelError as exc:  # reported, not fatal: the rigorous result stands
                logger.warning("RPC regeneration of %s failed: %s", n, exc)
                fit_errors[n] = str(exc)
    t_fit = time.perf_counter() - t2
    timing = {"build_s": t_build, "solve_s": t_solve, "rpc_fit_s": t_fit, "total_s": time.perf_counter() - t0}  # fmt: skip
    # the GCPs the robust loss took no control from, named (as the satellite adjustment does)
    rejected = _rejected_gcps(sol, block, info)
    warnings = rejected.warnings(opts.robust.value)
    for w in warnings:
        logger.warning("%s", w)
    warnings += [f"RPC regeneration of {n} failed: {why}" for n, why in fit_errors.items()]
    return PushbroomAdjustment(
        block=block, options=opts, problem=problem, info=info, solution=sol, models=models,
        points=pts, errors=errors, checkpoints=checkpoints,
        gcps=summarise(errors, PointRole.GCP), initial_checkpoints=initial, rpc_fits=fits,
        rpc_fit_errors=fit_errors, timing=timing, warnings=warnings,
    )  # fmt: skip


def _rejected_gcps(sol: PushbroomSolution, block: PushbroomBlock, info: PushbroomProblemInfo) -> RejectedGcps:  # fmt: skip
    """:func:`~blockgraph.analysis.satellite.rejected_gcps` of a pushbroom solve."""
    o = block.observations
    return rejected_gcps(sol, [o.point[int(k)] for k in info.obs_index], list(info.gcp_ids))


# ---------------------------------------------------------------------- prediction
def predicted_check_rmse(
    adj: PushbroomAdjustment, survey_sigma_xy_m: float | F64, survey_sigma_h_m: float | F64
) -> dict[str, float]:
    """Covariance-predicted RMSE of the check-point image residuals (px: col, row, radial).

    For a check observation the residual ``measured − projection(surveyed point)`` has the
    covariance ``σ_k² I + J_θ Σ_θ J_θᵀ + J_X Σ_survey J_Xᵀ`` (image noise, posterior correction
    uncertainty of its group, survey noise of the check point); the prediction is the square root
    of the mean of these variances over the check observations.
    """
    block, pts, sol = adj.block, adj.points, adj.solution
    o = block.observations
    chk_ids = {pts.ids[j] for j in np.flatnonzero(pts.role_mask(PointRole.CHECK))}
    ks = np.array([k for k in range(len(o)) if o.point[k] in chk_ids], dtype=np.int64)
    nan = float("nan")
    if ks.size == 0:
        return {"count": 0, "rmse_col_px": nan, "rmse_row_px": nan, "rmse_px": nan}
    uniq = tuple(dict.fromkeys(o.point[k] for k in ks))
    jl = {p: q for q, p in enumerate(uniq)}
    j = pts.index_of(list(uniq))
    x = block.frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
    base = adj.problem.observations
    idx = {im.name: i for i, im in enumerate(base.images)}
    reproj = PushbroomReprojection(
        base.frame, base.images, base.n_groups, base.corrections,
        np.array([idx[o.image[k]] for k in ks]), np.array([jl[o.point[k]] for k in ks]),
        np.column_stack([o.col[ks], o.row[ks]]), o.sigma_px[ks],
    )  # fmt: skip
    pred = reproj.predict(x, sol.thetas)
    if (
        pred.jac_theta is None or pred.jac_point_px is None
    ):  # pragma: no cover - jacobians requested
        raise InvalidInputError("no Jacobians")
    p = base.corrections.n_params
    g = reproj.group_index
    cov_t = np.stack([sol.theta_covariance[q * p : (q + 1) * p, q * p : (q + 1) * p] for q in g])
    sxy = np.broadcast_to(np.asarray(survey_sigma_xy_m, dtype=float), (len(pts),))[j][
        reproj.point_index
    ]
    sh = np.broadcast_to(np.asarray(survey_sigma_h_m, dtype=float), (len(pts),))[j][
        reproj.point_index
    ]
    cov_x = np.zeros((ks.size, 3, 3))
    cov_x[:, 0, 0] = cov_x[:, 1, 1] = sxy**2
    cov_x[:, 2, 2] = sh**2
    jt, jx = pred.jac_theta, pred.jac_point_px
    cov = (
        np.einsum("kap,kpq,kbq->kab", jt, cov_t, jt)
        + np.einsum("kai,kij,kbj->kab", jx, cov_x, jx)
        + (o.sigma_px[ks] ** 2)[:, None, None] * np.eye(2)[None]
    )
    vc, vr = cov[:, 0, 0], cov[:, 1, 1]
    return {
        "count": int(ks.size),
        "rmse_col_px": float(np.sqrt(vc.mean())),
        "rmse_row_px": float(np.sqrt(vr.mean())),
        "rmse_px": float(np.sqrt((vc + vr).mean())),
    }


# ---------------------------------------------------------------------- outputs
def report_dict(adj: PushbroomAdjustment) -> dict[str, Any]:
    """The report.json content: the satellite adjustment's keys plus the correction parameters."""
    sol = adj.solution
    groups = []
    images: dict[str, Any] = {}
    for q, est in enumerate(sol.estimates):
        groups.append({
            "group": est.group, "images": list(est.images),
            "time_ref_s": est.time_ref_s, "time_scale_s": est.time_scale_s,
            # (the group's times are seconds after the epoch of its first image)
            "time_epoch_utc": next((m.epoch_utc for m in adj.block.models if m.name == est.images[0]), ""),
            "parameters": {n: float(v) for n, v in zip(est.names, est.values, strict=True)},
            "sigmas": {n: float(s) for n, s in zip(est.names, est.sigmas, strict=True)},
        })  # fmt: skip
        for name in est.images:
            entry: dict[str, Any] = {"group": est.group, "parameters": groups[q]["parameters"], "sigmas": groups[q]["sigmas"]}  # fmt: skip
            fit = adj.rpc_fits.get(name)
            body = next((m.ellipsoid for m in adj.block.models if m.name == name), None)
            if body is not None:  # the body's ellipsoid of the model (and of its regenerated RPC)
                entry["ellipsoid"] = {"name": body.name, "a_m": body.a_m, "b_m": body.b_m}
            if fit is not None:
                r = fit.rpc
                entry["rpc_fit"] = {"fit_rms_px": fit.fit_rms_px, "fit_max_px": fit.fit_max_px,
                                    "check_rms_px": fit.check_rms_px, "check_max_px": fit.check_max_px,
                                    "fit_h_range_m": [r.h_off - abs(r.h_scale), r.h_off + abs(r.h_scale)]}  # fmt: skip
            if name in adj.rpc_fit_errors:
                entry["rpc_fit_error"] = adj.rpc_fit_errors[name]
            images[name] = entry
    fit_max = adj.rpc_fit_max_px if adj.rpc_fits else None
    return {
        "blockgraph_report": "pushbroom",
        "options": adj.options.as_dict(),
        "checkpoints": adj.checkpoints.as_dict(),
        "checkpoints_before_adjustment": adj.initial_checkpoints.as_dict(),
        "gcps": {**adj.gcps.as_dict(), **adj.rejected.as_dict()},
        "images": images,
        "groups": groups,
        **solution_report(
            sol,
            adj.block.observations,
            adj.info.obs_index,
            adj.info.gcp_ids,
            adj.info.dropped_points,
        ),  # fmt: skip
        "timing": {k: adj.timing.get(k) for k in ("total_s", "solve_s", "build_s", "rpc_fit_s")},
        "rpc_fit_max_px": fit_max,
        "rpc_writeback_max_px": fit_max,
        "warnings": list(adj.warnings),
    }


def write_pushbroom_outputs(
    adj: PushbroomAdjustment,
    out_dir: str | Path,
    *,
    plots: bool = True,
    input_options: dict[str, Any] | None = None,
) -> Path:
    """Write report.json, residuals.csv, points.csv, rpc/<image>_RPC.TXT and residuals.png atomically.

    ``input_options`` (e.g. the reader's default image sigma) are recorded under ``options``.
    """
    from blockgraph.io.outputs import (
        other_kind_warning,
        staged_output,
        stale_session_outputs,
        write_json,
    )

    out = Path(out_dir)
    other = other_kind_warning(out, "pushbroom")
    if other is not None:
        logger.warning("%s", other)
    # (a pushbroom folder holds no session: an earlier run's session and its history are stale)
    with staged_output(out, previous_outputs(out) + stale_session_outputs(out)) as stage:
        report = report_dict(adj)
        report["options"].update(input_options or {})
        if other is not None:
            report["warnings"] = [*report.get("warnings", []), other]
        written = write_block_files(
            stage, adj.solution, adj.block.observations, adj.info.obs_index, adj.points,
            adj.block.frame, adj.models, {name: fit.rpc for name, fit in adj.rpc_fits.items()},
            adj.errors, plots=plots, gcp_ids=adj.info.gcp_ids,
        )  # fmt: skip
        if written:
            report["plots"] = written
        skipped = geojson_skipped(adj.block.frame)
        if skipped is not None:
            report["warnings"] = [*report.get("warnings", []), skipped]
        write_json(stage / "report.json", report)
    return out

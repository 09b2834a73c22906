"""Rigorous pushbroom adjustment end to end: solve, adjusted models, accuracy, RPC regeneration, outputs.

* :func:`solve_pushbroom` runs the shared engine (IRLS stages of
  :func:`~blockgraph.solvers.lm.levenberg_marquardt` with Schur elimination of the ground points,
  rank diagnosis by :func:`~blockgraph.solvers.rank.check_determined`, posterior covariances) on a
  :class:`~blockgraph.graphs.pushbroom_block.PushbroomBlockProblem` and returns a typed
  :class:`PushbroomSolution`; it mirrors :func:`blockgraph.solvers.adjust.adjust` (whose result
  assembly is RPC-specific) and reuses its :class:`~blockgraph.solvers.adjust.RpcObjective`,
  which only needs the problem interface;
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
from blockgraph.errors import InvalidInputError, SensorModelError, UnderconstrainedError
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
from blockgraph.solvers.adjust import BlockState, RpcObjective, SolverOptions
from blockgraph.solvers.covariance import Covariance, posterior_covariance
from blockgraph.solvers.lm import LMOptions, ProgressCallback, Termination, levenberg_marquardt
from blockgraph.solvers.rank import check_determined
from blockgraph.solvers.result import StageReport, Timing
from blockgraph.solvers.schur import NormalEquations, SchurStructure, reduce

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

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
]


# ---------------------------------------------------------------------- solve
@dataclass(frozen=True)
class CorrectionEstimate:
    """One correction group's parameters (theta units: µrad, m, ppm) and posterior sigmas."""

    group: str
    images: tuple[str, ...]
    names: tuple[str, ...]
    values: F64
    sigmas: F64
    time_ref_s: float
    time_scale_s: float

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{param: (value, sigma)}``."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.names, self.values, self.sigmas, strict=True)}  # fmt: skip


@dataclass(frozen=True)
class PushbroomSolution:
    """Outcome of :func:`solve_pushbroom` (arrays in the problem's orders, as
    :class:`~blockgraph.solvers.result.AdjustmentResult`).

    ``residuals_px (K, 2)`` measured − predicted (col, row) through the adjusted models,
    ``residuals_whitened``, ``weights (K,)`` final IRLS weights, ``outliers (K,)``;
    ``gcp_residuals_m (Q, 3)`` surveyed − adjusted (E, N, U); ``estimates`` one per group;
    ``theta_covariance (nb, nb)`` in theta units; ``points_enu (J, 3)``, ``points_cov_enu``,
    ``points_sigma_enu`` (E, N, U m), ``points_lonlath (J, 3)``; covariances are scaled by
    ``covariance_scale`` (σ0² or 1).
    """

    termination: Termination
    iterations: int
    initial_cost: float
    final_cost: float
    stages: tuple[StageReport, ...]
    residuals_px: F64
    residuals_whitened: F64
    weights: F64
    outliers: B
    gcp_residuals_m: F64
    gcp_weights: F64
    gcp_outliers: B
    estimates: tuple[CorrectionEstimate, ...]
    theta_covariance: F64
    point_names: tuple[str, ...]
    points_enu: F64
    points_cov_enu: F64
    points_sigma_enu: F64
    points_lonlath: F64
    sigma0_squared: float
    redundancy: int
    covariance_scale: float
    timing: Timing

    @property
    def converged(self) -> bool:
        return self.termination.converged

    @property
    def thetas(self) -> tuple[F64, ...]:
        return tuple(e.values for e in self.estimates)

    @property
    def rms_px(self) -> float:
        r = self.residuals_px[~self.outliers]
        return float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if r.size else float("nan")


def _check_structure(problem: PushbroomBlockProblem) -> None:
    obs = problem.observations
    n_obs = np.bincount(obs.point_index, minlength=problem.n_points)
    has_prior = np.zeros(problem.n_points, dtype=bool)
    if problem.gcp is not None:
        has_prior[problem.gcp.point_index] = True
    lonely = np.flatnonzero((n_obs < 2) & ~has_prior)
    if lonely.size:
        names = [problem.point_names[j] for j in lonely]
        raise UnderconstrainedError(
            f"{len(names)} point(s) without a ground prior are observed in fewer than two images: "
            + ", ".join(names[:10]) + (" ..." if len(names) > 10 else ""),
            free=[f"{n}.{c}" for n in names for c in ("E", "N", "U")],
        )  # fmt: skip


def check_sigmas(s: F64, names: tuple[str, ...], max_sigma: float, loading: float = 0.3) -> None:
    """Raise :class:`UnderconstrainedError` for directions of the reduced matrix ``S`` (theta
    units, whitened observations) whose a-priori sigma ``1/sqrt(eigenvalue)`` exceeds ``max_sigma``.

    The unit-diagonal rank test (:func:`~blockgraph.solvers.rank.check_determined`) catches exact
    singularities; this one catches the pushbroom's practical ones, e.g. drift terms with all
    GCPs on one image line, where the only information left is the few-pixel spread of their
    line times (measured: sigmas 1e5–1e7 µrad, relative eigenvalues ~1e-9, while weak but
    genuine directions such as the yaw of an image without GCPs stay below ~1e3 µrad).
    """
    if s.size == 0:
        return
    ev, vec = np.linalg.eigh(0.5 * (s + s.T))
    sig = 1.0 / np.sqrt(np.maximum(ev, 1e-300))
    bad = np.flatnonzero(sig > max_sigma)
    if bad.size == 0:
        return
    free: list[str] = []
    parts = []
    for q in bad[np.argsort(-sig[bad])]:
        a = np.abs(vec[:, q])
        ns = [names[i] for i in np.flatnonzero(a >= loading * a.max())]
        free += [n for n in ns if n not in free]
        parts.append(f"[{', '.join(ns[:8])}{', ...' if len(ns) > 8 else ''}] (sigma {sig[q]:.1e})")
    raise UnderconstrainedError(
        f"{bad.size} direction(s) of the correction parameters are not determined by the observations "
        f"(a-priori sigma above {max_sigma:g} µrad / m / ppm): " + "; ".join(parts[:6])
        + ". Use a lower attitude order, spread the GCPs in time (rows) and across the image, or add priors.",
        free=free,
    )  # fmt: skip


def solve_pushbroom(
    problem: PushbroomBlockProblem,
    options: SolverOptions | None = None,
    *,
    max_sigma: float = 1e4,
    images: tuple[tuple[str, ...], ...] | None = None,
    time_frames_s: tuple[tuple[float, float], ...] | None = None,
    callback: ProgressCallback | None = None,
) -> PushbroomSolution:
    """Adjust correction parameters and ground points (see the module docstring).

    ``max_sigma``: see :func:`check_sigmas`. ``images``/``time_frames_s`` (per group) only
    label the estimates. Raises
    :class:`UnderconstrainedError` naming the free parameters when the observations and priors
    do not determine them (e.g. GCPs on one line with a drift term, an attitude order above what
    the GCPs support), before any iteration.
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    _check_structure(problem)
    state = BlockState(
        np.concatenate(problem.thetas0) if problem.thetas0 else np.zeros(0),
        problem.points_enu0.copy(),
    )
    structure: SchurStructure | None = None
    stages: list[StageReport] = []
    t_lin = t_sol = 0.0
    neq: NormalEquations | None = None
    obj: RpcObjective | None = None
    for q, stage in enumerate(opts.robust.stages):
        # RpcObjective only uses families/block_dims/n_points/point_names: duck-typed here.
        obj = RpcObjective(problem, stage, opts.backend, structure)  # type: ignore[arg-type]
        if q == 0:
            neq0 = obj.linearize(state)
            s0 = reduce(neq0, 0.0, problem.point_names).s
            check_determined(s0, problem.param_names, has_control=problem.has_control, rtol=opts.rank_rtol)  # fmt: skip
            check_sigmas(s0, problem.param_names, max_sigma)
        tight = q == len(opts.robust.stages) - 1 and stage.loss is RobustLoss.L2
        lm = opts.lm if tight else dataclasses.replace(
            opts.lm, ftol=max(opts.lm.ftol, opts.stage_ftol), xtol=max(opts.lm.xtol, opts.stage_ftol)
        )  # fmt: skip
        state, neq, rep = levenberg_marquardt(obj, state, lm, callback)
        structure = obj.structure
        t_lin += rep.linearize_s
        t_sol += rep.solve_s
        stages.append(StageReport(stage.loss, stage.threshold, rep.termination, rep.iterations, rep.initial_cost, rep.final_cost))  # fmt: skip
        logger.info("stage %s: %s after %d iterations, cost %.6g -> %.6g", stage.loss.value,
                    rep.termination.value, rep.iterations, rep.initial_cost, rep.final_cost)  # fmt: skip
    if neq is None or obj is None:  # pragma: no cover - a schedule has at least one stage
        raise InvalidInputError("empty robust schedule")
    return _solution(problem, opts, obj, state, neq, stages, t_start, t_lin, t_sol, images, time_frames_s)  # fmt: skip


def _solution(prob: PushbroomBlockProblem, opts: SolverOptions, obj: RpcObjective, state: BlockState,
              neq: NormalEquations, stages: list[StageReport], t_start: float, t_lin: float, t_sol: float,
              images: tuple[tuple[str, ...], ...] | None,
              time_frames_s: tuple[tuple[float, float], ...] | None) -> PushbroomSolution:  # fmt: skip
    t0 = time.perf_counter()
    fams = obj.families(state, jacobians=False)
    ws, _ = obj.weights_and_cost(fams)
    pb, w_obs = fams[0], ws[0]
    used = sum(int(np.count_nonzero(w > 1e-12)) * f.dim for f, w in zip(fams, ws, strict=True))
    wsum = sum(float(np.sum(w * np.einsum("km,km->k", f.residual, f.residual))) for f, w in zip(fams, ws, strict=True))  # fmt: skip
    thetas = obj.thetas(state.theta)
    res_px = prob.observations.residual_px(state.points_enu, thetas)
    if prob.gcp is not None and prob.gcp.size:
        gcp_w = ws[1]
        gcp_res = prob.gcp.residual_m(state.points_enu)
        gcp_out = opts.robust.outliers(fams[1].norms())
    else:
        gcp_w, gcp_res, gcp_out = np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=bool)
    n_unknown = obj.layout.n_params + 3 * prob.n_points
    redundancy = used - n_unknown
    sigma0_sq = wsum / redundancy if redundancy > 0 else float("nan")
    scale = sigma0_sq if (opts.scale_covariance and redundancy > 0) else 1.0
    if opts.compute_covariance:
        cov = posterior_covariance(neq, scale)
    else:
        nb = obj.layout.n_params
        cov = Covariance(np.full((nb, nb), np.nan), np.full((prob.n_points, 3, 3), np.nan), scale)
    sig = np.sqrt(np.maximum(np.diag(cov.bias), 0.0))
    off = obj.layout.offsets
    names = prob.corrections.param_names
    groups_images = images or tuple((g,) for g in prob.group_names)
    frames = time_frames_s or tuple((float("nan"), float("nan")) for _ in prob.group_names)
    estimates = tuple(
        CorrectionEstimate(g, groups_images[q], names, state.theta[off[q] : off[q + 1]].copy(),
                           sig[off[q] : off[q + 1]].copy(), frames[q][0], frames[q][1])
        for q, g in enumerate(prob.group_names)
    )  # fmt: skip
    lon, lat, h = prob.frame.geodetic_from_enu(state.points_enu)
    t_cov = time.perf_counter() - t0
    return PushbroomSolution(
        termination=stages[-1].termination, iterations=sum(s.iterations for s in stages),
        initial_cost=stages[0].initial_cost, final_cost=stages[-1].final_cost, stages=tuple(stages),
        residuals_px=res_px, residuals_whitened=pb.residual, weights=w_obs,
        outliers=opts.robust.outliers(pb.norms()), gcp_residuals_m=gcp_res, gcp_weights=gcp_w,
        gcp_outliers=gcp_out, estimates=estimates, theta_covariance=cov.bias,
        point_names=prob.point_names, points_enu=state.points_enu, points_cov_enu=cov.points,
        points_sigma_enu=np.sqrt(np.maximum(np.einsum("jaa->ja", cov.points), 0.0)),
        points_lonlath=np.stack([lon, lat, h], axis=1), sigma0_squared=sigma0_sq,
        redundancy=int(redundancy), covariance_scale=scale,
        timing=Timing(time.perf_counter() - t_start, t_lin, t_sol, t_cov),
    )  # fmt: skip


# ---------------------------------------------------------------------- end to end
@dataclass(frozen=True)
class PushbroomOptions:
    """Options of a pushbroom adjustment (the defaults of ``blockgraph adjust pushbroom``).

    ``attitude_order``: 0 = constant roll/pitch/yaw offsets, N adds ``tau**1..N`` drifts;
    ``position``/``look_scale``: also estimate a constant orbital position bias (m) / a
    look-angle scale (ppm), each with a zero-mean prior of ``position_prior_sigma_m`` /
    ``look_scale_prior_sigma_ppm`` when given (physically: the ephemeris and calibration accuracy);
    ``attitude_prior_sigma_urad``: optional weak prior on every attitude coefficient;
    ``max_sigma``: directions with a larger a-priori sigma (µrad / m / ppm) are reported as
    under-constrained (:func:`check_sigmas`); ``scale_covariance``: scale sigmas by σ0²;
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


def adjust_pushbroom(
    block: PushbroomBlock,
    options: PushbroomOptions | None = None,
    *,
    callback: Callable[[int, float, float], None] | None = None,
) -> PushbroomAdjustment:
    """Adjust the block's attitude (and optionally position/look-angle) corrections; evaluate checks."""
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
    sol = solve_pushbroom(problem, opts.solver_options(), max_sigma=opts.max_sigma, images=images,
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
    return PushbroomAdjustment(
        block=block, options=opts, problem=problem, info=info, solution=sol, models=models,
        points=pts, errors=errors, checkpoints=summarise(errors, PointRole.CHECK),
        gcps=summarise(errors, PointRole.GCP), initial_checkpoints=initial, rpc_fits=fits,
        rpc_fit_errors=fit_errors, timing=timing,
    )  # fmt: skip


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
def _f(v: float) -> str:
    v = float(v)
    return repr(v) if np.isfinite(v) else ""


def report_dict(adj: PushbroomAdjustment) -> dict[str, Any]:
    """The report.json content: the satellite adjustment's keys plus the correction parameters."""
    sol = adj.solution
    groups = []
    images: dict[str, Any] = {}
    for q, est in enumerate(sol.estimates):
        groups.append({
            "group": est.group, "images": list(est.images),
            "time_ref_s": est.time_ref_s, "time_scale_s": est.time_scale_s,
            "parameters": {n: float(v) for n, v in zip(est.names, est.values, strict=True)},
            "sigmas": {n: float(s) for n, s in zip(est.names, est.sigmas, strict=True)},
        })  # fmt: skip
        for name in est.images:
            entry: dict[str, Any] = {"group": est.group, "parameters": groups[q]["parameters"], "sigmas": groups[q]["sigmas"]}  # fmt: skip
            fit = adj.rpc_fits.get(name)
            if fit is not None:
                entry["rpc_fit"] = {"fit_rms_px": fit.fit_rms_px, "fit_max_px": fit.fit_max_px,
                                    "check_rms_px": fit.check_rms_px, "check_max_px": fit.check_max_px}  # fmt: skip
            if name in adj.rpc_fit_errors:
                entry["rpc_fit_error"] = adj.rpc_fit_errors[name]
            images[name] = entry
    o = adj.block.observations
    oi = adj.info.obs_index
    outliers: list[dict[str, Any]] = [{"image": o.image[oi[k]], "point": o.point[oi[k]]} for k in np.flatnonzero(sol.outliers)]  # fmt: skip
    outliers += [{"image": None, "point": adj.info.gcp_ids[q]} for q in np.flatnonzero(sol.gcp_outliers)]  # fmt: skip
    fit_max = adj.rpc_fit_max_px if adj.rpc_fits else None
    return {
        "blockgraph_report": "pushbroom",
        "options": adj.options.as_dict(),
        "checkpoints": adj.checkpoints.as_dict(),
        "checkpoints_before_adjustment": adj.initial_checkpoints.as_dict(),
        "gcps": adj.gcps.as_dict(),
        "images": images,
        "groups": groups,
        "termination": sol.termination.value,
        "iterations": sol.iterations,
        "initial_cost": sol.initial_cost,
        "final_cost": sol.final_cost,
        "stages": [
            {
                "loss": s.loss.value,
                "threshold": s.threshold,
                "termination": s.termination.value,
                "iterations": s.iterations,
                "initial_cost": s.initial_cost,
                "final_cost": s.final_cost,
            }
            for s in sol.stages
        ],  # fmt: skip
        "sigma0": float(np.sqrt(sol.sigma0_squared)),
        "redundancy": sol.redundancy,
        "n_observations": int(oi.size),
        "n_points": len(sol.point_names),
        "dropped_points": list(adj.info.dropped_points),
        "outliers": outliers,
        "timing": {k: adj.timing.get(k) for k in ("total_s", "solve_s", "build_s", "rpc_fit_s")},
        "rpc_fit_max_px": fit_max,
        "rpc_writeback_max_px": fit_max,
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
    from blockgraph.io import write_rpc_txt
    from blockgraph.io.outputs import staged_output, write_json
    from blockgraph.io.tables import atomic_write_text
    from blockgraph.sensors.intersection import intersect

    out = Path(out_dir)
    block, sol, pts = adj.block, adj.solution, adj.points
    o = block.observations
    roles = dict(zip(pts.ids, pts.roles, strict=True))
    with staged_output(out) as stage:
        report = report_dict(adj)
        report["options"].update(input_options or {})
        # residuals.csv: every observation (solve and check), surveyed or adjusted coordinates.
        pid = {p: q for q, p in enumerate(sol.point_names)}
        lonlath = np.empty((len(o), 3))
        for k in range(len(o)):
            p = o.point[k]
            if p in pid and roles[p] is not PointRole.CHECK:
                lonlath[k] = sol.points_lonlath[pid[p]]
            else:
                j = int(pts.index_of([p])[0])
                lonlath[k] = (pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        pred = np.full((len(o), 2), np.nan)
        for name in o.image_names:
            ks = np.flatnonzero(np.array(o.image) == name)
            c, r = adj.models[name].image_from_ground(
                lonlath[ks, 0], lonlath[ks, 1], lonlath[ks, 2]
            )
            pred[ks, 0], pred[ks, 1] = c, r
        solve_pos = {int(k): q for q, k in enumerate(adj.info.obs_index)}
        lines = ["image,point,role,dcol_px,drow_px,weight,outlier"]
        for k in range(len(o)):
            q = solve_pos.get(k)
            w = float(sol.weights[q]) if q is not None else 0.0
            flag = bool(sol.outliers[q]) if q is not None else False
            lines.append(f"{o.image[k]},{o.point[k]},{roles[o.point[k]].value},{_f(o.col[k] - pred[k, 0])},"
                         f"{_f(o.row[k] - pred[k, 1])},{_f(w)},{str(flag).lower()}")  # fmt: skip
        atomic_write_text(stage / "residuals.csv", "\n".join(lines) + "\n")
        pl = ["id,role,lon_deg,lat_deg,h_m,sigma_x_m,sigma_y_m,sigma_h_m"]
        for q, p in enumerate(sol.point_names):
            vals = (*sol.points_lonlath[q], *sol.points_sigma_enu[q])
            pl.append(",".join([p, roles[p].value] + [_f(v) for v in vals]))
        chk = [k for k in range(len(o)) if roles[o.point[k]] is PointRole.CHECK]
        if chk:
            res = intersect(adj.models, [o.image[k] for k in chk], [o.point[k] for k in chk], o.col[chk],
                            o.row[chk], sigma_px=o.sigma_px[chk], frame=block.frame)  # fmt: skip
            for q, p in enumerate(res.point_ids):
                if res.ok[q]:
                    vals = (res.lon_deg[q], res.lat_deg[q], res.h_m[q], *res.sigma_enu_m[q])
                    pl.append(",".join([p, "check"] + [_f(v) for v in vals]))
        atomic_write_text(stage / "points.csv", "\n".join(pl) + "\n")
        if adj.rpc_fits:
            (stage / "rpc").mkdir()
            for name, fit in adj.rpc_fits.items():
                write_rpc_txt(fit.rpc, stage / "rpc" / f"{name}_RPC.TXT")
        if plots:
            from blockgraph.analysis.plots import residual_histogram, residual_vector_map

            e = adj.errors
            jp = pts.index_of(list(e.point_ids))
            en = block.frame.enu_from_geodetic(pts.lon_deg[jp], pts.lat_deg[jp], pts.h_m[jp])[:, :2]
            residual_vector_map(stage / "residuals.png", adj.models, block.frame, en, np.column_stack([e.dx_m, e.dy_m]),
                                [r.value for r in e.roles], title="check points and GCPs: intersected − surveyed")  # fmt: skip
            radial = np.hypot(e.dcol_px, e.drow_px)
            residual_histogram(stage / "residuals_hist.png",
                               {rl.value: radial[np.array([roles[p] is rl for p in e.obs_point], dtype=bool)]
                                for rl in (PointRole.CHECK, PointRole.GCP)},
                               title="image residuals of check points and GCPs (px)")  # fmt: skip
            report["plots"] = ["residuals.png", "residuals_hist.png"]
        write_json(stage / "report.json", report)
    return out

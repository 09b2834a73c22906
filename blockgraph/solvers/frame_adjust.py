"""Robust bundle adjustment of a :class:`~blockgraph.graphs.frame_block.FrameBlock`.

Plain Tukey from a poor start can lock onto a wrong minimum (measured in issue 5: 15 px RMSE
from a 22 px start), so the robust loss is reached through a schedule: an L2 solve, then Huber,
then Tukey, each Levenberg–Marquardt run starting from the previous optimum (graduated
robustness). GTSAM's graduated non-convexity (``GncLMOptimizer`` with a truncated-least-squares
loss) is the alternative strategy. All factors are GTSAM C++ built-ins, so the optimiser never
calls back into Python.

After the solve the datum is tested again with the final robust weights
(:func:`~blockgraph.graphs.frame_block.check_datum_after_weights`): a schedule that rejected the
control fixing the datum raises :class:`~blockgraph.errors.UnderconstrainedError` naming it,
rather than reporting an arbitrary solution as converged.

Outliers are flagged after the final stage from the whitened residual norm: ``‖Σ^{-1/2} r‖² >
χ²(p, dof)`` with ``p = outlier_probability`` (default 0.999; dof 2 for image observations,
3 for GPS and GCP priors), for every residual whatever the loss; ``outlier_threshold`` overrides
it with one fixed norm.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from enum import Enum
from statistics import NormalDist

import gtsam
import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import ConvergenceError, InvalidInputError, closest_key_hint
from blockgraph.factors.frame import (
    DEFAULT_HUBER_K,
    DEFAULT_TUKEY_C,
    BehindCameraLog,
    Calibration,
    CalibrationModel,
    RobustLoss,
    intrinsics_from_calibration,
    project_with_intrinsics,
)
from blockgraph.features.progress import ProgressLine
from blockgraph.graphs.frame_block import (
    FrameBlock,
    FrameGraph,
    GraphLosses,
    build_frame_graph,
    calibration_key,
    check_datum_after_weights,
    initial_values,
    points_first_ordering,
)
from blockgraph.sensors.frame import FrameIntrinsics

__all__ = [
    "RobustStrategy",
    "Termination",
    "FrameAdjustOptions",
    "StageReport",
    "FrameAdjustmentResult",
    "adjust_frame_block",
    "ProgressLine",
    "assemble_frame_result",
    "evaluate_block",
    "prior_weights",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
B = NDArray[np.bool_]


ORDERINGS = ("POINTS_FIRST", "METIS", "COLAMD")
LINEAR_SOLVERS = ("SEQUENTIAL_CHOLESKY", "MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR")


class RobustStrategy(Enum):
    """How the robust loss is reached: a loss schedule (L2 → Huber → Tukey), GTSAM's GNC, or
    directly (the final loss from the start: the failure mode measured in issue 5)."""

    SCHEDULE = "schedule"
    GNC = "gnc"
    DIRECT = "direct"  #: the final loss alone from the start (for comparison; not robust to a poor start)

    @classmethod
    def parse(cls, text: str) -> RobustStrategy:
        key = text.strip().lower()
        try:
            return cls(key)
        except ValueError:
            valid = [m.value for m in cls]
            raise InvalidInputError(
                f"unknown robust strategy {text!r}{closest_key_hint(key, valid)}"
            ) from None


class Termination(Enum):
    """Why the last optimisation stage stopped."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"


@dataclass(frozen=True)
class FrameAdjustOptions:
    """Solver options (separate from the block).

    ``robust``: the final loss (NONE: L2 only; HUBER: L2 → Huber; TUKEY: L2 → Huber → Tukey).
    ``robust_gps`` / ``robust_gcp``: apply the loss to GPS and GCP priors too. ``huber_k`` and
    ``tukey_c`` are thresholds on whitened residual norms. ``max_iterations`` is per stage.
    ``ordering``: GTSAM elimination ordering: ``"POINTS_FIRST"`` (every ground point, then the
    poses, then the calibrations: the Schur-complement order of bundle adjustment, computed
    without a graph partitioner), ``"METIS"`` or ``"COLAMD"``. ``linear_solver``: GTSAM's
    ``linearSolverType`` (``"SEQUENTIAL_CHOLESKY"``, ``"MULTIFRONTAL_CHOLESKY"``,
    ``"MULTIFRONTAL_QR"``). The defaults were the fastest on the issue-5 benchmark
    (benchmarks/README.md, UAV section) and give the same optimum as the others.
    """

    robust: RobustLoss = RobustLoss.TUKEY
    strategy: RobustStrategy = RobustStrategy.SCHEDULE
    huber_k: float = DEFAULT_HUBER_K
    tukey_c: float = DEFAULT_TUKEY_C
    outlier_probability: float = 0.999
    outlier_threshold: float | None = None
    robust_gps: bool = True
    robust_gcp: bool = True
    self_calibrate: bool | tuple[bool, ...] = False  # all cameras, or one flag per camera
    max_iterations: int = 100
    relative_error_tol: float = 1e-7
    absolute_error_tol: float = 1e-9
    ordering: str = "POINTS_FIRST"
    linear_solver: str = "SEQUENTIAL_CHOLESKY"
    intermediate_relative_error_tol: float = 1e-4

    def flag_threshold(self, dof: int) -> float:
        """Whitened-norm threshold for flagging a ``dof``-dimensional residual as an outlier."""
        if self.outlier_threshold is not None:
            return self.outlier_threshold
        return chi2_norm_quantile(self.outlier_probability, dof)

    def __post_init__(self) -> None:
        if self.outlier_threshold is not None and not (
            np.isfinite(self.outlier_threshold) and self.outlier_threshold > 0
        ):
            raise InvalidInputError(
                f"FrameAdjustOptions.outlier_threshold must be positive, got {self.outlier_threshold}"
            )
        if not 0.5 < self.outlier_probability < 1:
            raise InvalidInputError(
                f"FrameAdjustOptions.outlier_probability must be in (0.5, 1), got {self.outlier_probability}"
            )
        for name in ("huber_k", "tukey_c", "relative_error_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"FrameAdjustOptions.{name} must be positive, got {v}")
        if self.max_iterations < 1:
            raise InvalidInputError(
                f"FrameAdjustOptions.max_iterations must be >= 1, got {self.max_iterations}"
            )
        if self.ordering not in ORDERINGS:
            raise InvalidInputError(
                f"FrameAdjustOptions.ordering must be one of {ORDERINGS}, got {self.ordering!r}"
                f"{closest_key_hint(str(self.ordering), ORDERINGS)}"
            )
        if self.linear_solver not in LINEAR_SOLVERS:
            raise InvalidInputError(
                f"FrameAdjustOptions.linear_solver must be one of {LINEAR_SOLVERS}, got {self.linear_solver!r}"
                f"{closest_key_hint(str(self.linear_solver), LINEAR_SOLVERS)}"
            )


@dataclass(frozen=True)
class StageReport:
    """One optimisation stage: its loss, LM iterations and costs (GTSAM error = ½‖r‖² robustified)."""

    loss: str
    iterations: int
    initial_cost: float
    final_cost: float


@dataclass(frozen=True)
class FrameAdjustmentResult:
    """Adjusted block state and per-residual diagnostics.

    ``world_from_cam_rotation (I, 3, 3)``, ``centre_enu (I, 3)``, ``points_enu (J, 3)`` (NaN for
    points without a variable, e.g. check points), ``cameras`` (adjusted intrinsics).
    Image observations ``(K, ...)``: ``obs_residual_px`` measured − predicted, ``obs_used`` (in the
    graph), ``obs_weight`` (final robust weight, 0 when unused), ``obs_outlier``.
    GPS ``(I, ...)``: ``gps_residual_enu`` measured − adjusted antenna (NaN without GPS),
    ``gps_outlier``. GCP priors ``(J, ...)``: ``gcp_residual_enu`` surveyed − adjusted,
    ``gcp_outlier`` (False for non-GCPs).
    """

    block: FrameBlock
    options: FrameAdjustOptions
    world_from_cam_rotation: F64
    centre_enu: F64
    points_enu: F64
    cameras: tuple[FrameIntrinsics, ...]
    termination: Termination
    iterations: int
    initial_cost: float
    final_cost: float
    stages: tuple[StageReport, ...]
    obs_residual_px: F64
    obs_used: B
    obs_weight: F64
    obs_outlier: B
    gps_residual_enu: F64
    gps_outlier: B
    gcp_residual_enu: F64
    gcp_outlier: B
    solve_s: float

    def adjusted_block(self) -> FrameBlock:
        """The input block with the adjusted poses, points and intrinsics as initial values."""
        pts = np.where(np.isfinite(self.points_enu), self.points_enu, self.block.points_enu)
        return replace(
            self.block,
            world_from_cam_rotation=self.world_from_cam_rotation,
            centre_enu=self.centre_enu,
            points_enu=pts,
            cameras=self.cameras,
        )


def _weights(norm: F64, loss: RobustLoss, threshold: float) -> F64:
    if loss is RobustLoss.NONE:
        return np.ones_like(norm)
    if loss is RobustLoss.HUBER:
        with np.errstate(divide="ignore"):
            return np.where(norm <= threshold, 1.0, threshold / norm)
    return np.where(norm <= threshold, (1.0 - (norm / threshold) ** 2) ** 2, 0.0)


def stage_losses(opts: FrameAdjustOptions) -> list[GraphLosses]:
    chain = {
        RobustLoss.NONE: [RobustLoss.NONE],
        RobustLoss.HUBER: [RobustLoss.NONE, RobustLoss.HUBER],
    }
    seq = chain.get(opts.robust, [RobustLoss.NONE, RobustLoss.HUBER, RobustLoss.TUKEY])
    if opts.strategy is RobustStrategy.DIRECT:
        seq = [opts.robust]
    out = []
    for loss in seq:
        thr = opts.huber_k if loss is RobustLoss.HUBER else opts.tukey_c
        out.append(
            GraphLosses(
                image=loss,
                gps=loss if opts.robust_gps else RobustLoss.NONE,
                gcp=loss if opts.robust_gcp else RobustLoss.NONE,
                threshold=thr,
            )
        )
    return out


def chi2_norm_quantile(p: float, dof: int) -> float:
    """``sqrt(χ²_dof quantile(p))``: exact for 2 dof, Wilson–Hilferty otherwise (< 0.5 % error)."""
    if dof == 2:
        return float(np.sqrt(-2.0 * np.log1p(-p)))
    z = NormalDist().inv_cdf(p)
    a = 2.0 / (9.0 * dof)
    return float(np.sqrt(dof * (1.0 - a + z * np.sqrt(a)) ** 3))


def _lm_params(
    opts: FrameAdjustOptions,
    final: bool = True,
    ordering: gtsam.Ordering | None = None,
) -> gtsam.LevenbergMarquardtParams:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(opts.max_iterations)
    params.setRelativeErrorTol(
        opts.relative_error_tol if final else opts.intermediate_relative_error_tol
    )
    params.setAbsoluteErrorTol(opts.absolute_error_tol)
    if opts.ordering == "POINTS_FIRST":
        if ordering is None:
            raise InvalidInputError("POINTS_FIRST needs the graph's ordering")
        params.setOrdering(ordering)
    else:
        params.setOrderingType(opts.ordering)
    params.setLinearSolverType(opts.linear_solver)
    return params


def _unpack(
    block: FrameBlock, fgraph: FrameGraph, values: gtsam.Values
) -> tuple[F64, F64, F64, tuple[FrameIntrinsics, ...]]:
    # extractPose3 / extractPoint3 return every Pose3 / Point3 in key order: images i and used
    # points j ascending (the only variables of those types), each row R (row-major) then t.
    poses = np.asarray(gtsam.utilities.extractPose3(values), dtype=float)
    rot = poses[:, :9].reshape(-1, 3, 3)
    cen = poses[:, 9:].copy()
    pts = np.full((block.n_points, 3), np.nan)
    pts[fgraph.point_used] = np.asarray(gtsam.utilities.extractPoint3(values), dtype=float)
    if rot.shape[0] != block.n_images:  # pragma: no cover (guards the key-order assumption)
        raise ConvergenceError(f"{rot.shape[0]} poses in the solution for {block.n_images} images")
    cams = block.cameras
    if fgraph.any_calibrated:
        new = []
        for c, cam in enumerate(block.cameras):
            if not fgraph.self_calibrate[c]:
                new.append(cam)
                continue
            key = calibration_key(c)
            model = fgraph.calibration_models[c]
            if model is CalibrationModel.FISHEYE:
                cal: Calibration = values.atCal3Fisheye(key)
            elif model is CalibrationModel.BROWN:
                cal = values.atCal3DS2(key)
            else:
                cal = values.atCal3_S2(key)
            new.append(intrinsics_from_calibration(cal, cam))
        cams = tuple(new)
    return rot, cen, pts, cams


def evaluate_block(
    block: FrameBlock,
    world_from_cam_rotation: F64,
    centre_enu: F64,
    points_enu: F64,
    cameras: tuple[FrameIntrinsics, ...],
) -> tuple[F64, F64, F64]:
    """Residuals of a block state, vectorised (numpy, no GTSAM).

    Returns ``obs_residual_px (K, 2)`` (measured − projected; NaN where the point is NaN or
    behind the camera), ``gps_residual_enu (I, 3)`` (measured − antenna) and
    ``gcp_residual_enu (J, 3)`` (surveyed − ``points_enu``; NaN for ties).
    """
    i, j = block.obs_image, block.obs_point
    cam_of = block.camera_index[i]
    uv = np.full((i.size, 2), np.nan)
    for c, cam in enumerate(cameras):  # one vectorised projection per camera model
        sel = np.flatnonzero(cam_of == c)
        if sel.size:
            uv[sel], _ = project_with_intrinsics(
                world_from_cam_rotation[i[sel]], centre_enu[i[sel]], points_enu[j[sel]], cam
            )
    obs_res = block.obs_uv_px - uv
    antenna = centre_enu + np.einsum("iab,b->ia", world_from_cam_rotation, block.lever_arm_cam)
    gps_res = block.gps_enu - antenna
    gcp_res = block.control_enu - points_enu
    return obs_res, gps_res, gcp_res


def _whitened_enu(res: F64, sigma_h: F64, sigma_v: F64) -> F64:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt((res[:, 0] ** 2 + res[:, 1] ** 2) / sigma_h**2 + res[:, 2] ** 2 / sigma_v**2)


def adjust_frame_block(
    block: FrameBlock,
    options: FrameAdjustOptions = FrameAdjustOptions(),
    progress: ProgressLine | None = None,
) -> FrameAdjustmentResult:
    """Adjust ``block`` (poses, used points and, with self-calibration, intrinsics).

    ``progress``: called with one line per optimisation stage (its loss, iterations, cost and
    time) and a final line. GTSAM's reports of points behind their camera (C++ text on standard
    output) are kept off the console and summarised in one logged warning
    (:class:`~blockgraph.factors.frame.BehindCameraLog`).

    Raises :class:`~blockgraph.errors.UnderconstrainedError` for a block without datum and
    :class:`~blockgraph.errors.ConvergenceError` if the cost becomes non-finite.
    """
    behind = BehindCameraLog()
    result: FrameAdjustmentResult | None = None
    try:
        result, fgraph, gnc_weights = _solve(block, options, behind, progress)
    finally:  # (also when a stage fails: what GTSAM reported is part of the story)
        _warn_behind_camera(behind, block, result)
    gps_w, gcp_w = prior_weights(result, fgraph.gps_rows, fgraph.gcp_rows, gnc_weights)
    # The pre-solve datum test counted every prior; the robust loss may have rejected them.
    check_datum_after_weights(
        block, result.obs_weight, gps_w, gcp_w, result.gps_residual_enu, result.gcp_residual_enu
    )
    if progress is not None:  # (after the datum test: not "converged" before its error)
        progress(
            f"solve: {result.termination.value} after {result.iterations} iterations in "
            f"{result.solve_s:.1f} s"
        )
    return result


def _warn_behind_camera(
    behind: BehindCameraLog, block: FrameBlock, result: FrameAdjustmentResult | None
) -> None:
    """One warning for every report of a point behind its camera during the solve, with how many
    observations are behind their camera at the solution."""
    text = behind.summary(block.image_names, block.point_names)
    if text is None:
        return
    if result is not None:
        bad = result.obs_used & ~np.isfinite(result.obs_residual_px).all(axis=1)
        n_bad = int(bad.sum())
        if n_bad:
            names = sorted({block.point_names[j] for j in block.obs_point[bad].tolist()})
            listed = ", ".join(names[:5]) + (
                f" and {len(names) - 5} more" if len(names) > 5 else ""
            )
            are = "observations are" if n_bad != 1 else "observation is"
            text += (
                f"; at the solution {n_bad} {are} behind their camera (point"
                f"{'s' * (len(names) != 1)} {listed}: no residual, no part in the solution)"
            )
        else:
            text += "; at the solution every point is in front of the cameras that see it"
    log.warning("%s", text)


def _solve(
    block: FrameBlock,
    options: FrameAdjustOptions,
    behind: BehindCameraLog,
    progress: ProgressLine | None,
) -> tuple[FrameAdjustmentResult, FrameGraph, F64 | None]:
    """The stages of :func:`adjust_frame_block` (GTSAM's calls inside ``behind.capture()``)."""
    t0 = time.perf_counter()
    stages: list[StageReport] = []
    values: gtsam.Values | None = None
    fgraph: FrameGraph | None = None
    termination = Termination.CONVERGED
    gnc_weights: F64 | None = None

    def report(what: str, n: int, q: int, iterations: int, e0: float, e1: float, t: float) -> None:
        log.info("stage %s: %d iterations, cost %.6g -> %.6g", what, iterations, e0, e1)
        if progress is not None:
            its = f"{iterations} iterations, " if iterations >= 0 else ""
            progress(
                f"solve stage {q}/{n} ({what}): {its}cost {e0:.6g} -> {e1:.6g} "
                f"({time.perf_counter() - t:.1f} s)"
            )

    if options.strategy is RobustStrategy.GNC and options.robust is not RobustLoss.NONE:
        fgraph = build_frame_graph(block, GraphLosses(), options.self_calibrate)
        values = initial_values(block, fgraph)
        order = points_first_ordering(block, fgraph)
        # Start GNC from the L2 optimum (GNC's convex surrogate needs a reasonable linearisation point).
        t1 = time.perf_counter()
        with behind.capture():
            lm = gtsam.LevenbergMarquardtOptimizer(
                fgraph.graph, values, _lm_params(options, ordering=order)
            )
            e0 = lm.error()
            values = lm.optimize()
            e1 = lm.error()
        stages.append(StageReport("none", lm.iterations(), e0, e1))
        report("none", 2, 1, lm.iterations(), e0, e1, t1)
        gparams = gtsam.GncLMParams(_lm_params(options, ordering=order))
        gparams.setLossType(gtsam.GncLossType.TLS)
        n_obs = len(fgraph.obs_rows)
        n_fac = fgraph.graph.size()
        if not options.robust_gcp or not options.robust_gps:
            known = []
            if not options.robust_gps:
                known += list(range(n_obs, n_obs + len(fgraph.gps_rows)))
            if not options.robust_gcp:
                known += list(
                    range(
                        n_obs + len(fgraph.gps_rows),
                        n_obs + len(fgraph.gps_rows) + len(fgraph.gcp_rows),
                    )
                )
            gparams.setKnownInliers(known)
        t1 = time.perf_counter()
        with behind.capture():
            gnc = gtsam.GncLMOptimizer(fgraph.graph, values, gparams)
            # TLS: a factor is an inlier when ½‖r‖² ≤ ½ c² (c on the whitened norm).
            gnc.setInlierCostThresholds(0.5 * options.tukey_c**2)
            values = gnc.optimize()
            e2 = fgraph.graph.error(values)
        gnc_weights = np.asarray(gnc.getWeights(), dtype=float)[:n_fac]
        stages.append(StageReport("gnc-tls", -1, e1, e2))
        report("gnc-tls", 2, 2, -1, e1, e2, t1)
    else:
        schedule = stage_losses(options)
        order = None
        for n_stage, losses in enumerate(schedule):
            fgraph = build_frame_graph(
                block, losses, options.self_calibrate, warn_weak_datum=n_stage == 0
            )
            if values is None:
                values = initial_values(block, fgraph)
            if order is None:  # the same variables in every stage
                order = points_first_ordering(block, fgraph)
            final = n_stage == len(schedule) - 1
            t1 = time.perf_counter()
            with behind.capture():
                lm = gtsam.LevenbergMarquardtOptimizer(
                    fgraph.graph, values, _lm_params(options, final, order)
                )
                e0 = lm.error()  # the optimiser's own evaluation: no extra pass over the graph
                values = lm.optimize()
                e1 = lm.error()
            if not np.isfinite(e1):
                raise ConvergenceError(f"stage {losses.image.value}: cost became non-finite")
            termination = (
                Termination.MAX_ITERATIONS
                if lm.iterations() >= options.max_iterations
                else Termination.CONVERGED
            )
            stages.append(StageReport(losses.image.value, lm.iterations(), e0, e1))
            report(losses.image.value, len(schedule), n_stage + 1, lm.iterations(), e0, e1, t1)
    if fgraph is None or values is None:  # pragma: no cover (every path runs a stage)
        raise ConvergenceError("no optimisation stage ran")
    solve_s = time.perf_counter() - t0
    rot, cen, pts, cams = _unpack(block, fgraph, values)
    result = assemble_frame_result(
        block, options, fgraph.obs_rows, fgraph.gps_rows, fgraph.gcp_rows, rot, cen, pts, cams,
        tuple(stages), termination, solve_s, gnc_weights,
    )  # fmt: skip
    return result, fgraph, gnc_weights


def prior_weights(
    result: FrameAdjustmentResult,
    gps_rows: NDArray[np.int64],
    gcp_rows: NDArray[np.int64],
    gnc_weights: F64 | None = None,
) -> tuple[F64, F64]:
    """Final robust weights of the GPS priors ``(I,)`` and GCP priors ``(J,)`` (0 where there is
    no prior): the last stage's loss on the whitened residual norm (1 for a prior the options
    keep out of the robust loss), or GNC's weights."""
    b, opts = result.block, result.options
    gps_w = np.zeros(b.n_images)
    gcp_w = np.zeros(b.n_points)
    if gnc_weights is not None:
        n_obs = int(result.obs_used.sum())
        gps_w[gps_rows] = gnc_weights[n_obs : n_obs + len(gps_rows)]
        gcp_w[gcp_rows] = gnc_weights[n_obs + len(gps_rows) : n_obs + len(gps_rows) + len(gcp_rows)]
        return gps_w, gcp_w
    last = stage_losses(opts)[-1]
    gps_norm = _whitened_enu(result.gps_residual_enu, b.gps_sigma_h_m, b.gps_sigma_v_m)
    gcp_norm = _whitened_enu(result.gcp_residual_enu, b.control_sigma_h_m, b.control_sigma_v_m)
    gps_w[gps_rows] = _weights(gps_norm[gps_rows], last.gps, last.threshold)
    gcp_w[gcp_rows] = _weights(gcp_norm[gcp_rows], last.gcp, last.threshold)
    return gps_w, gcp_w


def assemble_frame_result(
    block: FrameBlock,
    options: FrameAdjustOptions,
    obs_rows: NDArray[np.int64],
    gps_rows: NDArray[np.int64],
    gcp_rows: NDArray[np.int64],
    rot: F64,
    cen: F64,
    pts: F64,
    cams: tuple[FrameIntrinsics, ...],
    stages: tuple[StageReport, ...],
    termination: Termination,
    solve_s: float,
    gnc_weights: F64 | None = None,
) -> FrameAdjustmentResult:
    """A :class:`FrameAdjustmentResult` for poses ``rot``/``cen`` and points ``pts`` of ``block``:
    residuals of every observation and prior, the final robust stage's weights and the outlier
    flags (``obs_rows`` / ``gps_rows`` / ``gcp_rows``: the factors in the solve). Shared by the
    batch solve and :class:`~blockgraph.solvers.frame_session.FrameSession`."""
    obs_res, gps_res, gcp_res = evaluate_block(block, rot, cen, pts, cams)
    used = np.zeros(block.obs_image.size, bool)
    used[obs_rows] = True
    thr2, thr3 = options.flag_threshold(2), options.flag_threshold(3)
    obs_norm = np.linalg.norm(obs_res, axis=1) / block.obs_sigma_px
    obs_outlier = used & ~(obs_norm <= thr2)
    gps_norm = _whitened_enu(gps_res, block.gps_sigma_h_m, block.gps_sigma_v_m)
    gps_outlier = np.zeros(block.n_images, bool)
    gps_outlier[gps_rows] = ~(gps_norm[gps_rows] <= thr3)
    gcp_norm = _whitened_enu(gcp_res, block.control_sigma_h_m, block.control_sigma_v_m)
    gcp_outlier = np.zeros(block.n_points, bool)
    gcp_outlier[gcp_rows] = ~(gcp_norm[gcp_rows] <= thr3)
    weight = np.zeros(block.obs_image.size)
    if gnc_weights is not None:
        weight[obs_rows] = gnc_weights[: len(obs_rows)]
        gnc_gps = gnc_weights[len(obs_rows) : len(obs_rows) + len(gps_rows)]
        gps_outlier[gps_rows] |= gnc_gps < 0.5
        obs_outlier |= used & (weight < 0.5)
    else:
        last = stage_losses(options)[-1]
        weight[obs_rows] = _weights(obs_norm[obs_rows], last.image, last.threshold)
    gps_res[~block.has_gps] = np.nan
    return FrameAdjustmentResult(
        block=block,
        options=options,
        world_from_cam_rotation=rot,
        centre_enu=cen,
        points_enu=pts,
        cameras=cams,
        termination=termination,
        iterations=int(sum(max(s.iterations, 0) for s in stages)),
        initial_cost=stages[0].initial_cost,
        final_cost=stages[-1].final_cost,
        stages=tuple(stages),
        obs_residual_px=obs_res,
        obs_used=used,
        obs_weight=weight,
        obs_outlier=obs_outlier,
        gps_residual_enu=gps_res,
        gps_outlier=gps_outlier,
        gcp_residual_enu=gcp_res,
        gcp_outlier=gcp_outlier,
        solve_s=solve_s,
    )

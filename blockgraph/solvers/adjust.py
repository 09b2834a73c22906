"""Batch adjustment of an :class:`RpcBlockProblem`: IRLS stages of Levenberg–Marquardt with Schur.

Per LM iteration the cost is one vectorised linearisation of all factors (one RPC evaluation per
image, numpy Jacobians), one ``bincount`` assembly of the normal equations, one numpy elimination
of all ground points and one dense (or GTSAM) factorisation of the small reduced system: linear in
the number of observations. No GTSAM ``Values`` and no Python callbacks are involved.

Robust estimation (:class:`RobustSchedule`): each stage runs LM to convergence with IRLS weights
recomputed at every linearisation (the robust cost ``Σ rho`` drives the gain ratio, as GTSAM's
robust noise models do); the default L2 → Huber → Tukey converges from a poor (20+ px) start.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.bias_prior import BiasPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.robust import RobustLoss, RobustSchedule, RobustStage
from blockgraph.graphs.observations import check_sigmas
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.solvers.covariance import Covariance, posterior_covariance
from blockgraph.solvers.lm import LMOptions, ProgressCallback, levenberg_marquardt
from blockgraph.solvers.rank import (
    RPC_WORDING,
    RankWording,
    check_determined,
    rejected_redundancy_message,
)
from blockgraph.solvers.result import AdjustmentResult, BiasEstimate, StageReport, Timing
from blockgraph.solvers.schur import (
    BlockLayout,
    NormalEquations,
    ReducedBackend,
    SchurStep,
    SchurStructure,
    damped_step,
    reduce,
    reuse_heap_pages,
)

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: Smallest IRLS weight used in the normal equations (reported weights are not floored).
_WEIGHT_FLOOR = 1e-6

__all__ = [
    "SolverOptions",
    "BlockState",
    "RpcObjective",
    "adjust",
    "assemble_result",
    "with_weak_prior",
]


@dataclass(frozen=True)
class SolverOptions:
    """How to solve (separate from the problem).

    * ``robust``: IRLS schedule (default L2 → Huber 1.345 → Tukey 4.685);
    * ``lm``: LM options per stage;
    * ``backend``: who factorises the reduced system;
    * ``bias_prior_sigma_px``: if set, a zero-mean weak prior of this sigma on every bias parameter
      (added unless the problem already has bias priors);
    * ``rank_rtol``: relative eigenvalue below which a direction is free (raises
      :class:`UnderconstrainedError`); ``weak_rtol``: below which it is reported as weakly
      determined (``AdjustmentResult.weak_parameters``, and a logged warning);
    * ``scale_covariance``: multiply covariances by σ0²;
    * ``stage_ftol``: relative cost (and step) tolerance of every stage except a final L2 one
      (which uses ``lm``): intermediate stages only provide the start of the next, and IRLS
      converges linearly — with a redescending loss a two-ray point can keep creeping towards
      rejecting one of its rays for dozens of iterations at relative cost changes near 1e-6
      (measured on a clean 34k-observation block: 44 Tukey iterations at 1e-6, 28 at 1e-5);
    * ``compute_covariance``: False skips the posterior covariance (sigmas are then NaN).
    """

    robust: RobustSchedule = field(default_factory=RobustSchedule.tukey)
    lm: LMOptions = field(default_factory=LMOptions)
    backend: ReducedBackend = ReducedBackend.NUMPY
    bias_prior_sigma_px: float | None = None
    rank_rtol: float = 1e-10
    weak_rtol: float = 1e-6
    scale_covariance: bool = True
    stage_ftol: float = 1e-5
    compute_covariance: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.backend, ReducedBackend):
            raise InvalidInputError(
                f"SolverOptions.backend must be a ReducedBackend, got {self.backend!r}"
            )
        if self.bias_prior_sigma_px is not None:
            if not self.bias_prior_sigma_px > 0:
                raise InvalidInputError(
                    f"bias_prior_sigma_px must be positive, got {self.bias_prior_sigma_px}"
                )
            # (and no tighter than an image measurement can be: 1e-300 overflowed the normal
            # equations, then iSAM2 called the biases indeterminate)
            check_sigmas(self.bias_prior_sigma_px, "px", "SolverOptions.bias_prior_sigma_px")


@dataclass(frozen=True)
class BlockState:
    """Solver state: all bias parameters stacked ``(nb,)`` and ground points ``(J, 3)`` ENU m."""

    theta: F64
    points_enu: F64


class RpcObjective:
    """:class:`~blockgraph.solvers.lm.LMProblem` for one IRLS stage of an :class:`RpcBlockProblem`."""

    def __init__(self, problem: RpcBlockProblem, stage: RobustStage, backend: ReducedBackend = ReducedBackend.NUMPY,
                 structure: SchurStructure | None = None) -> None:  # fmt: skip
        self.problem = problem
        self.stage = stage
        self.backend = backend
        self.layout = BlockLayout(problem.block_dims, problem.n_points)
        self._off = self.layout.offsets
        self.structure = structure
        self.linearize_calls = 0
        #: test the rows at the first linearisation (:meth:`_check_start_domain`): set for the
        #: first stage of a solve only (not for a result's evaluation at a finished solution)
        self.check_start = False
        #: the last trial evaluated rows outside the current state's domain that entered it
        #: (their cost is not in the comparison): LM must not call such a step converged
        self.trial_rows_entered = False
        self._trial: tuple[BlockState, list[LinearizedFamily]] | None = None
        #: the last linearisation ``(state, families, normal equations)`` (reused when asked again)
        self.last: tuple[BlockState, list[LinearizedFamily], NormalEquations] | None = None
        #: per family, the rows evaluable at the last linearisation (None: the family has no mask)
        self._valid_at: list[NDArray[np.bool_] | None] | None = None

    def thetas(self, theta: F64) -> list[F64]:
        return [theta[self._off[g] : self._off[g + 1]] for g in range(len(self._off) - 1)]

    def families(self, state: BlockState, jacobians: bool = True) -> list[LinearizedFamily]:
        return self.problem.families(
            state.points_enu, self.thetas(state.theta), jacobians=jacobians
        )

    def weights_and_cost(
        self,
        fams: Sequence[LinearizedFamily],
        valid: Sequence[NDArray[np.bool_] | None] | None = None,
    ) -> tuple[list[F64], float]:
        """Robust weights per family and the cost; a row outside its model's domain (or, given
        ``valid`` per family, outside that mask) has weight 0 and adds nothing."""
        ws, cost = [], 0.0
        for q, f in enumerate(fams):
            s = f.norms()
            if f.robust:
                w, rho = self.stage.weight(s), self.stage.rho(s)
            else:
                w, rho = np.ones_like(s), 0.5 * s * s
            ok = f.valid
            vq = valid[q] if valid is not None else None
            if vq is not None:
                ok = vq if ok is None else ok & vq
            if ok is not None:
                w = np.where(ok, w, 0.0)
                rho = np.where(ok, rho, 0.0)
            ws.append(w)
            cost += float(np.sum(rho))
        return ws, cost

    def linearize(self, state: BlockState) -> NormalEquations:
        if self.last is not None and self.last[0] is state:
            return self.last[2]
        cached = self._trial
        fams = cached[1] if cached is not None and cached[0] is state else self.families(state)
        self._trial = None
        if self.structure is None:
            self.structure = SchurStructure(self.layout, fams)
        ws, cost = self.weights_and_cost(fams)
        self._valid_at = [None if f.valid is None else f.valid.copy() for f in fams]
        if self.linearize_calls == 0 and self.check_start:
            self._check_start_domain(fams)
        self.linearize_calls += 1
        # A rejected ray (Tukey weight 0) may leave a two-ray tie point with one ray; a weight
        # floor keeps its 3×3 block invertible without moving anything else measurably.
        ws = [
            np.maximum(w, _WEIGHT_FLOOR) if f.robust else w for f, w in zip(fams, ws, strict=True)
        ]
        neq = self.structure.assemble(fams, ws, cost)
        self.last = (state, fams, neq)
        return neq

    def _check_start_domain(self, fams: Sequence[LinearizedFamily]) -> None:
        """Rows that cannot be evaluated where the solve starts (e.g. a point outside the RPC
        ground domain) are left out while they stay outside, and said so; a point left with
        fewer than two evaluable rays and no ground prior cannot be solved: named. (Before: every
        trial step was rejected until the step test reported convergence after 0 iterations.)"""
        prob = self.problem
        n_pts = prob.n_points
        rays = np.zeros(n_pts, np.int64)
        bad_rays = np.zeros(n_pts, np.int64)
        for f in fams:
            if f.valid is not None and f.point_index is not None:
                rays += np.bincount(f.point_index, minlength=n_pts)
                bad_rays += np.bincount(f.point_index[~f.valid], minlength=n_pts)
        n_bad = int(bad_rays.sum())
        if not n_bad:
            return
        has_prior = _has_ground_prior(prob)
        lost = np.flatnonzero((bad_rays > 0) & (rays - bad_rays < 2) & ~has_prior)
        if lost.size:
            names = [f"{prob.point_names[j]} ({bad_rays[j]} of {rays[j]})" for j in lost[:10]]
            # undetermined where the solve starts, as check_structure's points with < 2 rays
            raise UnderconstrainedError(
                f"{lost.size} point(s) cannot be solved: their start position is outside the "
                "sensor model's domain for all but fewer than two of their observations "
                "(point (rays outside of rays)): " + ", ".join(names)
                + (" ..." if lost.size > 10 else "")
                + "; check their initial coordinates (a height or a coordinate typo) and the "
                "images' models",
                free=[f"{prob.point_names[j]}.{c}" for j in lost for c in ("E", "N", "U")],
            )  # fmt: skip
        logger.warning(
            "%d observation row(s) of %d point(s) cannot be evaluated at the start (outside the "
            "sensor model's domain); left out while they stay outside (their residuals are NaN "
            "in the outputs)",
            n_bad,
            int((bad_rays > 0).sum()),
        )

    def cost(self, state: BlockState) -> float | None:
        # Linearise the trial fully: LM accepts most trials and then linearises there, so the
        # Jacobians are kept for that (one RPC evaluation per iteration instead of two).
        fams = self.families(state, jacobians=True)
        self._trial = (state, fams)
        ref = self._valid_at
        if ref is None or len(ref) != len(fams):
            ref = [None] * len(fams)
        self.trial_rows_entered = False
        for f, v in zip(fams, ref, strict=True):
            if f.valid is not None and not (f.valid.all() if v is None else f.valid[v].all()):
                return None  # the trial leaves the domain of a row evaluated at the current state
            if f.valid is not None and v is not None and bool((f.valid & ~v).any()):
                self.trial_rows_entered = True
        # compared over the rows of the current state (a row entering the domain is not a cost)
        return self.weights_and_cost(fams, ref)[1]

    def step(self, neq: NormalEquations, lam: float) -> SchurStep | None:
        return damped_step(neq, lam, self.backend, self.problem.point_names)

    def retract(self, state: BlockState, step: SchurStep) -> BlockState:
        return BlockState(state.theta + step.d_b, state.points_enu + step.d_p)


def with_weak_prior(problem: RpcBlockProblem, sigma_px: float | None) -> RpcBlockProblem:
    if sigma_px is None or problem.bias_prior is not None:
        return problem
    return problem.replace(bias_prior=BiasPrior.weak(problem.block_dims, sigma_px))


def _has_ground_prior(problem: RpcBlockProblem) -> NDArray[np.bool_]:
    """``(J,)``: the points with a ground prior (GCPs)."""
    out = np.zeros(problem.n_points, dtype=bool)
    if problem.gcp is not None:
        out[problem.gcp.point_index] = True
    return out


def check_structure(problem: RpcBlockProblem) -> None:
    """Raise :class:`UnderconstrainedError` for points without a ground prior seen in < 2 images."""
    obs = problem.observations
    n_obs = np.bincount(obs.point_index, minlength=problem.n_points)
    has_prior = _has_ground_prior(problem)
    lonely = np.flatnonzero((n_obs < 2) & ~has_prior)
    if lonely.size:
        names = [problem.point_names[j] for j in lonely]
        raise UnderconstrainedError(
            f"{len(names)} point(s) without a ground prior are observed in fewer than two images: "
            + ", ".join(names[:10])
            + (" ..." if len(names) > 10 else ""),
            free=[f"{n}.{c}" for n in names for c in ("E", "N", "U")],
        )


def adjust(
    problem: RpcBlockProblem,
    options: SolverOptions | None = None,
    *,
    callback: ProgressCallback | None = None,
    wording: RankWording = RPC_WORDING,
) -> AdjustmentResult:
    """Adjust bias parameters and ground points; see the module docstring.

    Raises :class:`UnderconstrainedError` (naming the free parameters or points) when the
    observations and priors do not determine the unknowns; ``wording`` is its advice (the
    default names ``SolverOptions.bias_prior_sigma_px``; a caller with its own options class,
    e.g. :func:`~blockgraph.analysis.satellite.adjust_satellite`, names its own).
    """
    with reuse_heap_pages():
        return _adjust(problem, options, callback, wording)


def _adjust(
    problem: RpcBlockProblem,
    options: SolverOptions | None,
    callback: ProgressCallback | None,
    wording: RankWording = RPC_WORDING,
) -> AdjustmentResult:
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    prob = with_weak_prior(problem, opts.bias_prior_sigma_px)
    has_control = (prob.gcp is not None and prob.gcp.size > 0) or prob.bias_prior is not None
    run = run_stages(prob, opts, callback, has_control=has_control, weak_rtol=opts.weak_rtol,
                     wording=wording)  # fmt: skip
    return assemble_result(prob, opts, run.objective, run.state, run.neq, run.stages, t_start,
                           run.linearize_s, run.solve_s, run.weak)  # fmt: skip


@dataclass(frozen=True)
class StageRun:
    """What :func:`run_stages` ends with: the last stage's objective, state and normal equations."""

    objective: RpcObjective
    state: BlockState
    neq: NormalEquations
    stages: list[StageReport]
    linearize_s: float
    solve_s: float
    weak: tuple[str, ...]


def run_stages(
    prob: RpcBlockProblem,
    opts: SolverOptions,
    callback: ProgressCallback | None,
    *,
    has_control: bool,
    weak_rtol: float | None,
    check: Callable[[F64], None] | None = None,
    reuse_families: bool = True,
    wording: RankWording = RPC_WORDING,
) -> StageRun:
    """The IRLS stages of ``opts.robust``, each LM to convergence, from the problem's start.

    Before the first iteration: :func:`check_structure`, then the rank test
    (:func:`~blockgraph.solvers.rank.check_determined` with ``has_control``/``weak_rtol``, its
    message in ``wording``) and
    ``check`` (if given) on the reduced matrix at the start. ``reuse_families``: a stage starts
    from the previous stage's families at the same point instead of relinearising there (the
    same values, unless the factors' evaluation depends on its history, e.g. the warm-started
    projection of :class:`~blockgraph.factors.pushbroom_reprojection.PushbroomReprojection`:
    differences of ~1e-8 m). Every problem with the solver
    interface (``families``, ``block_dims``, ``n_points``, ``point_names``, ``param_names``,
    ``gcp``, ``observations.point_index``) works, e.g. a pushbroom problem.
    """
    check_structure(prob)
    state = BlockState(
        np.concatenate(prob.thetas0) if prob.thetas0 else np.zeros(0), prob.points_enu0.copy()
    )
    structure: SchurStructure | None = None
    stages: list[StageReport] = []
    t_lin = t_sol = 0.0
    neq: NormalEquations | None = None
    obj: RpcObjective | None = None
    weak: list[str] = []
    for q, stage in enumerate(opts.robust.stages):
        prev = obj
        obj = RpcObjective(prob, stage, opts.backend, structure)
        obj.check_start = q == 0
        if reuse_families and prev is not None and prev.last is not None and prev.last[0] is state:
            obj._trial = (state, prev.last[1])  # same point, new weights: reuse the families
        if q == 0:
            neq0 = obj.linearize(state)
            s0 = reduce(neq0, 0.0, prob.point_names).s
            weak = check_determined(
                s0, prob.param_names, has_control=has_control, rtol=opts.rank_rtol, weak_rtol=weak_rtol,
                wording=wording,
            )  # fmt: skip
            if weak:
                logger.warning(
                    "weakly determined bias parameters (relative eigenvalue < %.0e): %s",
                    weak_rtol,
                    ", ".join(weak[:20]),
                )
            if check is not None:
                check(s0)
        tight = q == len(opts.robust.stages) - 1 and stage.loss is RobustLoss.L2
        lm = (
            opts.lm
            if tight
            else dataclasses.replace(
                opts.lm,
                ftol=max(opts.lm.ftol, opts.stage_ftol),
                xtol=max(opts.lm.xtol, opts.stage_ftol),
            )
        )
        announce = getattr(callback, "stage", None)
        if callable(announce):  # a progress callback that labels its stages (the CLI's)
            announce(q, len(opts.robust.stages), stage)
        state, neq, rep = levenberg_marquardt(obj, state, lm, callback)
        structure = obj.structure
        t_lin += rep.linearize_s
        t_sol += rep.solve_s
        stages.append(
            StageReport(
                stage.loss,
                stage.threshold,
                rep.termination,
                rep.iterations,
                rep.initial_cost,
                rep.final_cost,
            )
        )
        logger.info("stage %s(%.3g): %s after %d iterations, cost %.6g -> %.6g", stage.loss.value, stage.threshold,
                    rep.termination.value, rep.iterations, rep.initial_cost, rep.final_cost)  # fmt: skip
    if neq is None or obj is None:  # pragma: no cover - a schedule has at least one stage
        raise InvalidInputError("empty robust schedule")
    return StageRun(obj, state, neq, stages, t_lin, t_sol, tuple(weak))


@dataclass(frozen=True)
class Posterior:
    """The :class:`~blockgraph.solvers.result.BlockSolution` fields every solve computes alike
    (all but the observation residuals: ``fields``), the posterior covariance and the sigmas of
    all parameters in solver order."""

    fields: dict[str, Any]
    covariance: Covariance
    sigmas: F64


def posterior(
    prob: RpcBlockProblem,
    opts: SolverOptions,
    obj: RpcObjective,
    state: BlockState,
    neq: NormalEquations,
    stages: Sequence[StageReport],
    fams: Sequence[LinearizedFamily],
    ws: Sequence[F64],
    gcp_family: int,
    timer: tuple[float, float, float, float],
) -> Posterior:
    """Redundancy, σ0², covariances, GCP residuals and adjusted points at the solution.

    ``fams``/``ws``: the families at ``state`` and their final weights (the GCP family at index
    ``gcp_family`` when the problem has GCPs); ``timer``: ``(t_start, linearize_s, solve_s, t0)``
    with ``t0`` the start of the result assembly.
    """
    t_start, t_lin, t_sol, t0 = timer
    used = 0
    wsum = 0.0
    for f, w in zip(fams, ws, strict=False):
        used += int(np.count_nonzero(w > 1e-12)) * f.dim
        wsum += float(np.sum(w * np.einsum("km,km->k", f.residual, f.residual)))
    if prob.gcp is not None and prob.gcp.size:
        gcp_w = ws[gcp_family]
        gcp_res = prob.gcp.residual_m(state.points_enu)
        gcp_out = opts.robust.outliers(fams[gcp_family].norms())
    else:
        gcp_w, gcp_res, gcp_out = np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=bool)
    n_unknown = obj.layout.n_params + 3 * prob.n_points
    redundancy = used - n_unknown
    sigma0_sq = wsum / redundancy if redundancy > 0 else float("nan")
    scale = sigma0_sq if (opts.scale_covariance and redundancy > 0) else 1.0
    if opts.compute_covariance:

        def rejected() -> tuple[int, str]:
            """How many observations and priors the final robust weights rejected, and why."""
            w0 = ws[0]
            n_rej = int(np.count_nonzero(~(w0 > 1e-12)))
            g_rej = int(np.count_nonzero(~(gcp_w > 1e-12))) if gcp_w.size else 0
            norm = fams[0].norms()
            med = float(np.nanmedian(norm)) if norm.size else float("nan")
            return n_rej + g_rej, rejected_redundancy_message(
                opts.robust.final.loss.value, n_rej, int(w0.size), g_rej, int(gcp_w.size),
                int(redundancy), med,
            )  # fmt: skip

        try:
            cov = posterior_covariance(neq, scale, point_names=prob.point_names)
        except np.linalg.LinAlgError:
            # (scipy's Cholesky: "leading minor not positive definite") the final robust weights
            # left directions of the unknowns without information
            raise UnderconstrainedError(
                "the solution's normal matrix is singular (no covariance): " + rejected()[1]
            ) from None
        except UnderconstrainedError as exc:
            # points the start determined, left with a ray or a prior that the robust loss
            # rejected (weight floored at 1e-6): say so (before: "not determined", unexplained)
            names = list(dict.fromkeys(f.rsplit(".", 1)[0] for f in exc.free))
            # the named points' own rays and priors: a point undetermined by its geometry in a
            # block with an unrelated outlier keeps the plain message (review 10b)
            index = {n: j for j, n in enumerate(prob.point_names)}
            own = np.array([index[n] for n in names if n in index], dtype=np.int64)
            rays = np.isin(prob.observations.point_index, own)
            own_rej = int(np.count_nonzero(rays & ~(ws[0] > 1e-12)))
            if prob.gcp is not None and gcp_w.size:
                pri = np.isin(prob.gcp.point_index, own)
                own_rej += int(np.count_nonzero(pri & ~(gcp_w > 1e-12)))
            if not own_rej:
                raise
            _n_rej, why = rejected()
            shown = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")  # fmt: skip
            raise UnderconstrainedError(
                f"at the solution, {len(names)} ground point(s) are no longer determined: {shown}. "
                f"{why[0].upper()}{why[1:]}",
                free=exc.free,
            ) from None
    else:
        nb = obj.layout.n_params
        cov = Covariance(np.full((nb, nb), np.nan), np.full((prob.n_points, 3, 3), np.nan), scale)
    lon, lat, h = prob.frame.geodetic_from_enu(state.points_enu)
    t_cov = time.perf_counter() - t0
    fields = dict(
        termination=stages[-1].termination,
        iterations=sum(s.iterations for s in stages),
        initial_cost=stages[0].initial_cost,
        final_cost=stages[-1].final_cost,
        stages=tuple(stages),
        gcp_residuals_m=gcp_res,
        gcp_weights=gcp_w,
        gcp_outliers=gcp_out,
        point_names=prob.point_names,
        points_enu=state.points_enu,
        points_cov_enu=cov.points,
        points_sigma_enu=np.sqrt(np.maximum(np.einsum("jaa->ja", cov.points), 0.0)),
        points_lonlath=np.stack([lon, lat, h], axis=1),
        sigma0_squared=sigma0_sq,
        redundancy=int(redundancy),
        covariance_scale=scale,
        timing=Timing(time.perf_counter() - t_start, t_lin, t_sol, t_cov),
    )
    return Posterior(fields, cov, np.sqrt(np.maximum(np.diag(cov.bias), 0.0)))


def assemble_result(prob: RpcBlockProblem, opts: SolverOptions, obj: RpcObjective, state: BlockState, neq: NormalEquations,
            stages: list[StageReport], t_start: float, t_lin: float, t_sol: float, weak: tuple[str, ...] = (),
            families: list[LinearizedFamily] | None = None) -> AdjustmentResult:  # fmt: skip
    """The typed result at ``state``; its residuals from ``families`` when given (evaluated at
    ``state``), else from the objective's last linearisation at ``state``, else evaluated."""
    t0 = time.perf_counter()
    if families is not None:
        fams = families
    elif obj.last is not None and obj.last[0] is state:
        fams = obj.last[1]
    else:
        fams = obj.families(state, jacobians=False)
    ws, _ = obj.weights_and_cost(fams)
    obs = prob.observations
    k = obs.size
    rows = obs.family_rows()
    res_w = np.zeros((k, 2))
    w_obs = np.zeros(k)
    valid = np.ones(k, dtype=bool)
    for (_model, sel), f, w in zip(rows.items(), fams, ws, strict=False):
        res_w[sel] = f.residual
        w_obs[sel] = w
        if f.valid is not None:
            valid[sel] = f.valid
    res_px = np.where(valid[:, None], res_w * obs.sigma_px[:, None], np.nan)
    outliers = opts.robust.outliers(np.sqrt(np.sum(res_w * res_w, axis=1)))
    post = posterior(prob, opts, obj, state, neq, stages, fams, ws, len(rows), (t_start, t_lin, t_sol, t0))  # fmt: skip
    off = obj.layout.offsets
    bias = tuple(
        BiasEstimate(
            g.name,
            g.model,
            g.model.param_names,
            state.theta[off[q] : off[q + 1]].copy(),
            post.sigmas[off[q] : off[q + 1]].copy(),
        )
        for q, g in enumerate(prob.groups)
    )
    return AdjustmentResult(
        **post.fields,
        residuals_px=res_px,
        residuals_whitened=res_w,
        weights=w_obs,
        outliers=outliers,
        bias=bias,
        image_names=tuple(im.name for im in obs.images),
        image_group=np.array([im.group for im in obs.images], dtype=np.int64),
        bias_covariance=post.covariance.bias,
        weak_parameters=weak,
    )

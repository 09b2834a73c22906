"""Incremental re-adjustment of an RPC block with ``gtsam.ISAM2`` (issue 6): an adjustment session.

Solve once (:func:`blockgraph.solvers.adjust.adjust`, the batch L2 → Huber → Tukey schedule), then
:meth:`AdjustmentSession.add_gcps` / :meth:`~AdjustmentSession.add_observations` /
:meth:`~AdjustmentSession.remove_gcps` move the solution to the optimum of the changed problem
without re-solving; :meth:`~AdjustmentSession.result` gives a full
:class:`~blockgraph.solvers.result.AdjustmentResult` after every update;
:meth:`~AdjustmentSession.save` / :meth:`AdjustmentSession.open` keep everything on disk.

Design (no Python callback ever runs inside GTSAM — see DEVELOPERS.md on the ``Values`` copy):

* Ground points are eliminated in numpy (Schur, as the batch solver). iSAM2 holds only the
  **reduced camera system** over the bias keys ``b<g>``: one ``LinearContainerFactor``-wrapped
  ``HessianFactor`` per bias block and per coupled block pair, each replaced (``removeFactorIndices``)
  when its block of the frozen model changes, plus one linear-term factor per block (re-sent only
  when that block's term changed). iSAM2 itself never relinearises (all its factors are linear).
* **Every observation is predicted, not re-evaluated** (:meth:`AdjustmentSession._set_cache`): per
  row the RPC stage (image coordinates without bias), its Jacobian and its Hessian w.r.t. the ENU
  point (central differences of the analytic Jacobian) are cached, and the bias model is applied
  exactly on the second-order prediction, so a row is exact to ~1e-8 px after metre-scale moves
  (the bias's cross terms with the point included); rows are re-evaluated only past ``RELIN_M``.
* The frozen Hessian is the robust cost's Newton Hessian: per factor ``Jᵀ M J`` with
  ``M = w (I - r̂r̂ᵀ) + ρ''(s) r̂r̂ᵀ`` (``w = ρ'(s)/s``), the curvature floored at
  ``CURV_FLOOR·w``; frozen per track, refreshed for the tracks an update touches.
* **L2 from a stationary estimate** (:meth:`AdjustmentSession._l2_fast_step`): the gradient is the
  new factors' alone, so the first step costs the touched tracks plus one back-substitution of all
  points. It is the exact minimiser when every point stayed within ``EXACT_M`` and every bias
  within ``EXACT_PX`` of where its frozen block was built; otherwise the tracks that moved
  further are refreshed and the general iteration takes one more step.
* **The general iteration** (robust losses, or after a large move) is a Newton (chord) method
  towards the stationary point of the robust cost: the exact robust gradient of every factor,
  reduced with the frozen point blocks, is handed to iSAM2 as the linear term;
  ``calculateBestEstimate`` gives the biases; all points are back-substituted; the tracks with a
  factor whose Newton weight moved more than ``RELIN_WEIGHT`` are refreshed. New factors follow
  the batch schedule's intermediate robust stages (Huber) before the final loss, so a new GCP lands
  in the basin a batch run finds (a blundered survey is rejected, not its rays); a step that
  raises the robust cost is halved (Huber: cut back to the minimiser of the quadratic through the
  cost and its slope at the step's start and the cost at its end).
* **Huber** (``ρ'' >= 0``: the Newton model stays positive semi-definite): the frozen blocks take
  Newton's exact curvature on the old factors (zero along a residual in the linear zone) where a
  point's block stays conditioned; only the touched tracks keep the clamped one, and a damped
  step raises the floor on them alone (raising it everywhere made every linear-zone track stale:
  ~13k rows refreshed per iteration). An update that adds tracks starts with
  :meth:`AdjustmentSession._robust_first_step`: the new tracks' small robust problem against the
  old block's frozen model marginalised onto the biases they see, solved by Newton with a line
  search, then the old block's response to their pull (a single frozen-model step overshoots: a
  new survey starts in Huber's linear zone). The iteration stops when the steps of both the
  biases and the points contract to below the tolerances. The session's polish ends by solving
  each point the chord still moves by more than ``POLISH_POINT_M`` with a ray at Huber's kink on
  its own (:meth:`AdjustmentSession._point_newton`: biases fixed, Newton with a line search),
  then polishes again: the start is stationary (the chord left such a point creeping ~60 mm per
  iteration), so an update's steps contract fast enough to stop after its second or third
  iteration (the first robust step counts as the previous step of the contraction test).
* :class:`FrameSession` (``blockgraph/solvers/frame_session.py``) does the job for UAV frame
  blocks: tie points eliminated once into pose-pair ``HessianFactor`` blocks, frozen second-order
  models of the robust factors, only the new priors and observations re-expanded.

Measured (``benchmarks/README.md``, 60-image, 32k-observation ZY-3-like block, 2 shared cores):
L2 +1 GCP one exact step (19–23× the batch solve, 0.21 mm); +5/+20 exact in two (0.05 mm,
2–4×); Huber +1 GCP in 2 iterations (the first robust step + 1; 0.04–0.06 s, 18–21× the batch
solve), +5/+20 (and a 30 m blunder) in 3 (0.09–0.17 s, 6–10×), ≤ 0.6 mm / 1e-4 px from the reference
(the chord with the clamped curvature everywhere took 7–10 iterations, 1.1–1.6×). With Tukey the grown problem's cost has a soft, block-wide
mode: the batch engine's LM warm-started from the previous optimum needs 70–160 iterations to its
minimum and the batch from scratch stops up to 0.28 px / 1.6 m from it, so Tukey updates are
compared with a reference that is itself defined only to that level.
"""

from __future__ import annotations

import logging
import pickle
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, TypedDict, cast, overload

import gtsam
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError, closest_key_hint
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.robust import RobustLoss, RobustStage
from blockgraph.factors.rpc_reprojection import RpcReprojection
from blockgraph.graphs.keys import BIAS, bias_key, indeterminate_symbol, is_indeterminate
from blockgraph.graphs.observations import check_sigmas
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.solvers.adjust import (
    BlockState,
    RpcObjective,
    SolverOptions,
    adjust,
    assemble_result,
    with_weak_prior,
)
from blockgraph.solvers.lm import Termination
from blockgraph.solvers.result import AdjustmentResult, StageReport
from blockgraph.solvers.schur import BlockLayout
from blockgraph.solvers.session_report import UNCONVERGED_NOTICE, UpdateReport

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = [
    "AdjustmentSession",
    "FrameSession",
    "ImplausibleObservationError",
    "UpdateReport",
    "SESSION_FILE",
    "save_session",
    "open_session",
]

#: File name of a saved session inside an output folder.
SESSION_FILE = "session.pkl"
_FORMAT = "blockgraph-session/1"
CURV_FLOOR = 0.1  # smallest curvature along a residual in the frozen Hessian, times its weight
RELIN_M = 50.0  # a row is re-evaluated exactly when its point moved more than this (m) ...
EXACT_M = 2.0  # an L2 step is exact when no point moved more than this from its frozen block ...
EXACT_PX = 5.0  # ... nor a bias parameter more than this (px) (measured: 0.2 mm at 1.6 m / 0.5 px)
HESS_STEP_M = 5.0  # central-difference step (m) of the RPC stage's second derivatives
RELIN_WEIGHT = (
    0.02  # a track's frozen Hessian is refreshed when a factor's Newton weight moved more
)
PHASE_TOL_PX = 1e-2  # bias step ending an intermediate phase of the new factors' schedule
PHASE_ITERATIONS = 4  # at most this many iterations per intermediate phase
EXACT_CURVATURE = False  # Newton's exact ρ'' where a point stays conditioned (measured: no faster
# convergence on the 60-image block, and the reduced system can turn indefinite: iSAM2 then raises)
EXACT_MIN_RATIO = 0.5
FRESH_FLOOR = (
    0.1  # Huber: curvature floor on the touched tracks' factors (the old ones take the exact one)
)
RATE_TOL_M = (
    1e-3  # rate exit (Huber, L2): the points' remaining error bound (m); the biases' is tol_px
)
SUB_ITERATIONS = 30  # Huber: Newton iterations of the added tracks' first robust step, at most
SUB_TOL_PX = 1e-4  # ... ended by a step below these (px, m): far below what the next step corrects
SUB_TOL_M = 1e-4
SUB_FLOOR = CURV_FLOOR  # curvature floor (times the weight) in the small problem
COST_RTOL = (
    1e-9  # a step raising the robust cost by more than this (relative) is halved (below: noise
)
# of the predicted residuals)
POLISH_POINT_M = 1e-2  # Huber: the polish ends by solving the points the chord still moves more
# than this (m) per iteration (flat-valley points creep less) ...
POINT_KINK = 0.1  # ... with a ray within this fraction of the threshold of Huber's kink
POLISH_POINT_ROUNDS = 3  # ... at most this many rounds (each followed by a polish)
POINT_ITERATIONS = 20  # Newton iterations of a point's own problem (biases fixed), at most
POINT_FLOOR = CURV_FLOOR  # ... its curvature floor (times the weight)
POINT_TOL_M = 1e-6  # ... ended by a step below this (m)
POLISH_ITERATIONS = 50  # iterations converging a session's start (the batch stops at stage_ftol)
LOCAL_PAIRS = 64  # a frozen-model change on at most this many block pairs is added block by block
LIN_TOL = 1e-10  # a block's linear term (whitened px) is re-sent to iSAM2 when it moved more
_FLOOR = 1e-6  # smallest weight / curvature in the frozen Hessian (as the batch weight floor)
IMPOSSIBLE_SURVEY_M = 1000.0  # a survey of a point the session holds this far (m) from its
IMPOSSIBLE_SURVEY_SIGMAS = 100.0  # estimate and this many of its sigmas is refused (another frame)
IMPOSSIBLE_PX = 500.0  # a new mark this far (px) from its point through the adjusted biases is
# refused as an input error (after an adjustment a good mark is within a few px; a blunder a robust
# loss can reject is tens of px; this is a point in the wrong frame, a swapped col/row, another image)


class ImplausibleObservationError(InvalidInputError):
    """New marks an update refuses: more than ``IMPOSSIBLE_PX`` from their point through the
    adjusted biases. ``detail``: what is wrong, without the API advice (the CLI re-solves in
    batch instead, whose robust loss judges them); ``rows``: their indices in the given rows."""

    def __init__(self, message: str, *, detail: str, rows: list[int]) -> None:
        super().__init__(message)
        self.detail = detail
        self.rows = rows


def _curvature(stage: RobustStage, s: F64) -> F64:
    """``ρ''(s)`` of the stage's loss (``ρ'(s) = s·w(s)``)."""
    c = stage.threshold
    if stage.loss is RobustLoss.L2:
        return np.ones_like(s)
    if stage.loss is RobustLoss.HUBER:
        return (s <= c).astype(float)
    u = (s / c) ** 2
    return np.where(s < c, (1.0 - u) * (1.0 - 5.0 * u), 0.0)


def _descriptors(
    f: LinearizedFamily,
    w: F64,
    stage: RobustStage,
    mix: tuple[RobustStage, NDArray[np.bool_]] | None,
    floor: float | F64 = 0.1,
    exact: bool = EXACT_CURVATURE,
    keep: NDArray[np.bool_] | None = None,
) -> tuple[F64, F64, F64, F64]:
    """The robust cost's Hessian in residual space per factor, ``M = wf I + (c - wf) r̂r̂ᵀ``.

    Returns ``wf (K,)`` (the IRLS weight ``ρ'(s)/s``, floored), the curvature ``ρ''(s)`` along
    the residual clamped at ``floor·wf`` (every factor positive definite) and exact
    (negative on a Tukey factor beyond ``0.447 c``), each ``(K,)``, and ``r̂ (K, m)``. ``mix``:
    another stage on the masked rows (the new factors' graduated schedule). L2 factors (and
    non-robust families) get ``wf I``.
    """
    s = f.norms()
    wf = np.maximum(w, _FLOOR)
    rh = f.residual / np.maximum(s, 1e-300)[:, None]
    if not f.robust:
        return wf, wf.copy(), wf.copy(), rh
    cu = _curvature(stage, s)
    if mix is not None and mix[1].any():
        cu = np.where(mix[1], _curvature(mix[0], s), cu)
    plain = (s < 1e-12) | (w <= _FLOOR)
    cc = np.where(plain, wf, np.maximum(cu, floor * wf))
    if not exact:
        return wf, cc, cc, rh
    cx = np.where(plain, wf, np.maximum(cu, -1e6 * wf))
    if keep is not None:
        cx = np.where(keep, cc, cx)
    return wf, cc, cx, rh


@overload
def _pieces(jp: F64, jb: F64, wf: F64, cc: F64, rh: F64) -> tuple[F64, F64, F64]: ...
@overload
def _pieces(jp: F64, jb: None, wf: F64, cc: F64, rh: F64) -> tuple[F64, None, None]: ...
def _pieces(
    jp: F64, jb: F64 | None, wf: F64, cc: F64, rh: F64
) -> tuple[F64, F64 | None, F64 | None]:
    """``Jpᵀ M Jp (K, 3, 3)``, ``Jbᵀ M Jp (K, p, 3)``, ``Jbᵀ M Jb (K, p, p)`` for ``M`` as above."""
    w3 = wf[:, None, None]
    jpt = jp.transpose(0, 2, 1)
    hpp = w3 * np.matmul(jpt, jp)
    e = hbb = None
    if jb is not None:
        jbt = jb.transpose(0, 2, 1)
        e, hbb = w3 * np.matmul(jbt, jp), w3 * np.matmul(jbt, jb)
    if np.any(cc != wf):  # the rank-one robust term (none in L2, nor inside Huber's kink)
        d = (cc - wf)[:, None, None]
        up = np.einsum("kma,km->ka", jp, rh)
        hpp += d * (up[:, :, None] * up[:, None, :])
        if jb is not None:
            assert e is not None and hbb is not None
            ub = np.einsum("kmp,km->kp", jb, rh)
            e += d * (ub[:, :, None] * up[:, None, :])
            hbb += d * (ub[:, :, None] * ub[:, None, :])
    return hpp, e, hbb


def _point_sum(x: F64, index: I64, n: int) -> F64:
    """``Σ_k x_k`` per point: ``x (K, ...)``, ``index (K,)`` → ``(n, ...)``."""
    xk = x.reshape(x.shape[0], int(np.prod(x.shape[1:])))
    out = np.empty((n, xk.shape[1]))
    for c in range(xk.shape[1]):
        out[:, c] = np.bincount(index, xk[:, c], n)
    return out.reshape((n,) + x.shape[1:])


def _schur_sum(bi: I64, lp: NDArray[np.intp], n: int, t: F64, e: F64, hbb: F64, nblk: int, p: int) -> F64:  # fmt: skip
    """``Σ_k hbb_k - Σ_(k,l on one point) t_k e_lᵀ`` into bias block pairs ``(bi_k, bi_l)``,
    ``(nblk, nblk, p, p)``, for rows on local points ``lp`` (``n`` of them). With ``t_k = E_k
    H⁻¹`` this is the tracks' Schur complement; ``t``, ``e`` may stack several terms along
    their last axis (e.g. ``[t_new, -t_old]``, ``[e_new, e_old]``: the change of it).

    One-sided: each unordered pair ``k < l`` is summed once, twice over, into ``(bi_k, bi_l)``
    only, so the result is the symmetric sum once symmetrised (``(S + Sᵀ) / 2`` in dense form,
    as :meth:`AdjustmentSession._add_model` does) — half the products of all ordered pairs."""
    pp = np.arange(p * p)
    size = nblk * nblk * p * p
    # the diagonal pairs with the rows' own terms: hbb_k - t_k e_kᵀ into (bi_k, bi_k)
    own = hbb - np.matmul(t, e.transpose(0, 2, 1))
    # float64 weights: bincount returns float64 (its stub says intp whatever the weights)
    out = cast(F64, np.bincount((((bi * nblk + bi) * p * p)[:, None] + pp).ravel(), own.reshape(-1), size))  # fmt: skip
    # the pairs k < l of rows on one point, at once
    order = np.argsort(lp, kind="stable")
    counts = np.bincount(lp, minlength=n)
    start = np.concatenate([[0], np.cumsum(counts)])[:-1]
    ck = counts[lp[order]]
    rank = np.arange(order.size) - start[lp[order]]  # a sorted row's place on its point
    reps = ck - rank - 1  # the later rows on its point
    pk = np.repeat(order, reps)
    first = np.repeat(np.cumsum(reps) - reps, reps)
    pl = order[np.repeat(np.arange(order.size) + 1, reps) + (np.arange(pk.size) - first)]
    if pk.size:
        blk = np.matmul(t[pk], e[pl].transpose(0, 2, 1))
        out -= 2.0 * np.bincount(
            (((bi[pk] * nblk + bi[pl]) * p * p)[:, None] + pp).ravel(), blk.reshape(-1), size
        )
    return out.reshape(nblk, nblk, p, p)


def _extend(a: Any, extra: int, fill: Any = 0) -> Any:
    """``a`` with ``extra`` rows of ``fill`` appended, amortised O(extra): the rows live in a buffer
    with spare capacity (``a`` is a prefix view of it), so a session growing by a few observations
    per update does not copy its K-row arrays every time."""
    n = a.shape[0]
    b = a.base
    if (
        extra >= 0
        and isinstance(b, np.ndarray)
        and b.dtype == a.dtype
        and b.shape[1:] == a.shape[1:]
        and b.shape[0] >= n + extra
        and a.flags.c_contiguous
        and b.flags.c_contiguous
        and b.ctypes.data == a.ctypes.data
    ):
        out = b[: n + extra]
        out[n:] = fill
        return out
    buf = np.empty((max(n + extra, int(1.25 * n) + 64),) + a.shape[1:], dtype=a.dtype)
    buf[:n] = a
    buf[n : n + extra] = fill
    return buf[: n + extra]


@dataclass(frozen=True)
class _Rows:
    """Frozen per-factor Hessian pieces: RPC ``hbb (K, p, p)``, ``e (K, p, 3)``, ``hpp (K, 3, 3)``;
    GCP ``ghpp (Q, 3, 3)``; and the descriptors they were built from (``wf``, ``cc``, ``r̂`` per
    RPC row and per GCP row, see :func:`_descriptors`)."""

    hbb: F64
    e: F64
    hpp: F64
    ghpp: F64
    wf: F64
    cc: F64
    rh: F64
    gwf: F64
    gcc: F64
    grh: F64

    def take(self, keep_k: NDArray[np.bool_] | slice, keep_q: NDArray[np.bool_] | slice) -> _Rows:
        return _Rows(self.hbb[keep_k], self.e[keep_k], self.hpp[keep_k], self.ghpp[keep_q],
                     self.wf[keep_k], self.cc[keep_k], self.rh[keep_k],
                     self.gwf[keep_q], self.gcc[keep_q], self.grh[keep_q])  # fmt: skip

    def grow(self, new_k: int, new_q: int) -> _Rows:
        z = _extend
        return _Rows(z(self.hbb, new_k), z(self.e, new_k), z(self.hpp, new_k), z(self.ghpp, new_q),
                     z(self.wf, new_k), z(self.cc, new_k), z(self.rh, new_k),
                     z(self.gwf, new_q), z(self.gcc, new_q), z(self.grh, new_q))  # fmt: skip


class _Grown(TypedDict):
    """What :meth:`AdjustmentSession._grow` returns besides the touched points."""

    names: list[str]  # the new points' names
    points: F64  # all points (current estimate, then the new starts)
    new_points: F64
    obs: RpcReprojection
    n_obs: int
    n_pts: int


@dataclass(frozen=True)
class _RowPredictor:
    """The session's second-order prediction of some RPC rows (and GCP priors) from its cache.

    ``obs``: those rows (points in a local index ``lp``), ``c_*``: their cached RPC stage (image
    coordinates, Jacobian, Hessian w.r.t. the ENU point, the point it was evaluated at, validity);
    ``gcp``: the GCP priors on the same local points (or None). :meth:`families` gives the
    whitened families at local points ``x``: ``J = J0 + H dp``, ``c = c0 + (J0 + H dp / 2) dp``,
    then the bias model applied exactly.
    """

    obs: RpcReprojection
    lp: I64
    c_p: F64
    c_cr: F64
    c_jr: F64
    c_hr: F64
    c_ok: NDArray[np.bool_]
    gcp: GroundPrior | None

    def families(self, x: F64, thetas: Sequence[F64], *, jacobians: bool = True) -> list[LinearizedFamily]:  # fmt: skip
        dp = x[self.lp] - self.c_p
        hd = np.einsum("kmab,kb->kma", self.c_hr, dp)
        cr = self.c_cr + np.einsum("kma,ka->km", self.c_jr + 0.5 * hd, dp)
        pred = self.obs.apply_bias(cr, self.c_ok, self.c_jr + hd, thetas, jacobians=jacobians, reuse=True)  # fmt: skip
        fams = [self.obs.families_from(pred)[0]]
        if self.gcp is not None:
            fams.append(self.gcp.linearize(x, jacobians=jacobians))
        return fams


class AdjustmentSession:
    """A solved RPC block that can take new GCPs and observations (see the module docstring).

    Build with :meth:`start` (runs the batch adjustment) or :meth:`from_result` (an existing
    batch result of the same problem and options).

    Like the batch engine, an update minimises the schedule's final loss from where it starts; a
    redescending loss (Tukey) on data far noisier than its declared sigma can slide to a lower
    minimum that rejects every ray of an image (measured on the real SPOT-6 GCP2 table at 1 px).
    Check ``result().redundancy`` and the bias sigmas as
    :func:`blockgraph.analysis.satellite.check_practically_determined` does;
    ``blockgraph update`` does, and then re-solves the grown block in batch.
    """

    # cached exact RPC stage per observation row (set by :meth:`_set_cache`)
    _c_cr: F64
    _c_jr: F64
    _c_hr: F64
    _c_ok: NDArray[np.bool_]
    _c_p: F64
    # the grown problem's name index, its base names and the added ones (see _grow)
    _grown_index: tuple[dict[str, int], Sequence[str], list[str]] | None = None

    def __init__(
        self,
        problem: RpcBlockProblem,
        options: SolverOptions,
        theta: F64,
        points_enu: F64,
        stages: Sequence[StageReport],
        *,
        tol_px: float = 2e-4,
        tol_m: float = 1e-4,
        max_iterations: int = 10,
        polish: bool = True,
    ) -> None:
        self.options = options
        self.problem = with_weak_prior(problem, options.bias_prior_sigma_px)
        self.stage = options.robust.final
        self.theta = np.asarray(theta, dtype=float).copy()
        self.points = np.asarray(points_enu, dtype=float).copy()
        self.stages = list(stages)
        self.history: list[UpdateReport] = []
        self.tol_px, self.tol_m, self.max_iterations = tol_px, tol_m, max_iterations
        self._mix: tuple[RobustStage, NDArray[np.bool_], NDArray[np.bool_]] | None = None
        self._curv_floor = CURV_FLOOR
        self._fresh: tuple[NDArray[np.bool_], NDArray[np.bool_]] | None = None
        self._stationary = False  # the estimate is a stationary point of the cost (L2, converged)
        self._point_index()  # built once here, then extended by every update that adds points
        self._rebuild()
        if polish:
            # converge the start to the session's tolerance (the batch stops at stage_ftol), so
            # that an update's first step carries only the new factors' gradient
            self._iterate([], "polish", time.perf_counter(), POLISH_ITERATIONS)
            if self._exact_on():
                # points the chord still moves (a ray at Huber's kink creeps): their own
                # problems solved, then the biases rebalanced, so the start is stationary
                for _ in range(POLISH_POINT_ROUNDS):
                    moved = getattr(self, "_last_moved", np.zeros(0, np.int64))
                    if moved.size:
                        fams0 = self._cached_families(np.inf)[0]
                        c = self.stage.threshold
                        near = np.abs(fams0[0].norms() - c) < POINT_KINK * c
                        kink = np.zeros(self.problem.n_points, dtype=bool)
                        kink[self.problem.observations.point_index[near]] = True
                        moved = moved[kink[moved]]
                    if not moved.size:
                        break
                    logger.debug("polish: point Newton on %d points", moved.size)
                    self._point_newton(moved)
                    self._iterate([], "polish", time.perf_counter(), POLISH_ITERATIONS)
            self._rebuild()

    # ------------------------------------------------------------------ construction
    @classmethod
    def start(
        cls, problem: RpcBlockProblem, options: SolverOptions | None = None
    ) -> AdjustmentSession:
        """Batch-adjust ``problem`` and open a session on its solution."""
        _check_session_args("AdjustmentSession.start", problem, options)
        opts = options or SolverOptions()
        res = adjust(problem, replace(opts, compute_covariance=False))
        return cls.from_result(problem, opts, res)

    @classmethod
    def from_result(
        cls, problem: RpcBlockProblem, options: SolverOptions, result: AdjustmentResult
    ) -> AdjustmentSession:
        """A session on an existing batch result (no re-solve)."""
        _check_session_args("AdjustmentSession.from_result", problem, options)
        if not isinstance(result, AdjustmentResult):
            raise InvalidInputError(
                f"AdjustmentSession.from_result(result=...): expected the AdjustmentResult adjust(problem) "
                f"returns, got {type(result).__name__}"
            )
        theta = np.concatenate(result.thetas) if result.thetas else np.zeros(0)
        if tuple(result.point_names) != tuple(problem.point_names) or theta.size != sum(
            problem.block_dims
        ):
            raise InvalidInputError(
                "AdjustmentSession.from_result: the result is not of this problem (its "
                f"{len(result.point_names)} points and {theta.size} bias parameters, the problem's "
                f"{problem.n_points} and {sum(problem.block_dims)}): give the result adjust(problem) returned"
            )
        return cls(problem, options, theta, result.points_enu, result.stages)

    # ------------------------------------------------------------------ layout helpers
    @property
    def layout(self) -> BlockLayout:
        """The problem's block layout (cached per problem object: ``block_dims`` walks every
        group)."""
        prob = self.problem
        if getattr(self, "_layout_of", None) is not prob:
            self._layout = BlockLayout(prob.block_dims, prob.n_points)
            self._layout_off = self._layout.offsets
            self._layout_of = prob
        return self._layout

    def _offsets(self) -> I64:
        """``layout.offsets``, cached with it."""
        self.layout  # noqa: B018 (refreshes the cache)
        return self._layout_off

    def _rows_b(self) -> I64:
        """``(K, p)`` index of each observation row's bias parameters in the stacked ``theta``
        (cached; rebuilt when the observations change)."""
        o = self.problem.observations
        key = (id(o), o.size)
        if getattr(self, "_rows_b_key", None) != key:
            off = self._offsets()
            p = int(max(self.problem.block_dims)) if self.problem.block_dims else 0
            self._rows_b_cache = off[o.group_index][:, None] + np.arange(p)[None, :]
            self._rows_b_key = key
        return self._rows_b_cache

    def _thetas(self, theta: F64) -> list[F64]:
        off = self._offsets().tolist()
        return [theta[off[g] : off[g + 1]] for g in range(len(off) - 1)]

    # ------------------------------------------------------------------ cached RPC linearisation
    def _set_cache(self, ks: I64) -> None:
        """Evaluate the RPC stage of rows ``ks`` exactly at the current points and cache it: image
        coordinates through the RPC (no bias), d(col, row)/dX_enu, the point and validity."""
        o = self.problem.observations
        k_all = o.size
        if not hasattr(self, "_c_cr") or self._c_cr.shape[0] != k_all:
            grow = k_all - (self._c_cr.shape[0] if hasattr(self, "_c_cr") else 0)
            if hasattr(self, "_c_cr") and grow > 0:
                self._c_cr = _extend(self._c_cr, grow)
                self._c_jr = _extend(self._c_jr, grow)
                self._c_hr = _extend(self._c_hr, grow)
                self._c_ok = _extend(self._c_ok, grow, True)
                self._c_p = _extend(self._c_p, grow)
            else:
                self._c_cr, self._c_jr = np.zeros((k_all, 2)), np.zeros((k_all, 2, 3))
                self._c_hr = np.zeros((k_all, 2, 3, 3))
                self._c_ok = np.ones(k_all, dtype=bool)
                self._c_p = np.zeros((k_all, 3))
        if not len(ks):
            return
        # only the rows' own points go through the geodetic conversion; the point and its six
        # central-difference neighbours in one call (one RPC evaluation per image)
        pts, local = np.unique(o.point_index[ks], return_inverse=True)
        local = local.ravel()
        n, m = pts.size, len(ks)
        x = self.points[pts]
        steps = np.zeros((7, 3))
        steps[1:4] = HESS_STEP_M * np.eye(3)
        steps[4:7] = -HESS_STEP_M * np.eye(3)
        xs = (x[None, :, :] + steps[:, None, :]).reshape(-1, 3)
        sub = RpcReprojection(o.frame, o.images, o.groups, np.tile(o.image_index[ks], 7),
                              (local[None, :] + n * np.arange(7)[:, None]).ravel(),
                              np.tile(o.uv_px[ks], (7, 1)), np.tile(o.sigma_px[ks], 7))  # fmt: skip
        cr_all, ok_all, jr_all = sub.project_rpc(xs)
        assert jr_all is not None  # asked for Jacobians
        cr, jr = cr_all[:m], jr_all[:m]
        ok = ok_all.reshape(7, m).all(axis=0)
        # second derivatives of the RPC stage by central differences of its analytic Jacobian
        # (the RPC's curvature is ~1e-5 px/m^2 on ZY-3-like scenes: a first-order prediction is
        # 4e-4 px off after a 9 m move, a second-order one ~1e-8 px)
        jr7 = jr_all.reshape(7, m, 2, 3)
        hr = np.stack([(jr7[1 + a] - jr7[4 + a]) / (2.0 * HESS_STEP_M) for a in range(3)], axis=-1)
        hr = 0.5 * (hr + hr.transpose(0, 1, 3, 2))
        ok = ok & np.isfinite(cr).all(axis=1) & np.isfinite(jr).all(axis=(1, 2))
        ok = ok & np.isfinite(hr).all(axis=(1, 2, 3))
        self._c_cr[ks] = np.where(ok[:, None], cr, 0.0)
        self._c_jr[ks] = np.where(ok[:, None, None], jr, 0.0)
        self._c_hr[ks] = np.where(ok[:, None, None, None], hr, 0.0)
        self._c_ok[ks] = ok
        self._c_p[ks] = self.points[o.point_index[ks]]

    def _row_predictor(self, pts: I64, ks: I64, qs: I64) -> _RowPredictor:
        """:class:`_RowPredictor` of RPC rows ``ks`` and GCP rows ``qs`` of the sorted points
        ``pts`` (local index = position in ``pts``)."""
        o = self.problem.observations
        lp = np.searchsorted(pts, o.point_index[ks])
        sub = RpcReprojection(o.frame, o.images, o.groups, o.image_index[ks], lp,
                              o.uv_px[ks], o.sigma_px[ks])  # fmt: skip
        gsub = None
        g = self.problem.gcp
        if qs.size and g is not None:
            gsub = GroundPrior(np.searchsorted(pts, g.point_index[qs]), g.points_enu[qs],
                               g.sigma_xy_m[qs], g.sigma_h_m[qs])  # fmt: skip
        return _RowPredictor(sub, lp, self._c_p[ks], self._c_cr[ks], self._c_jr[ks],
                             self._c_hr[ks], self._c_ok[ks], gsub)  # fmt: skip

    def _cached_families(self, relin_m: float = RELIN_M) -> tuple[list[LinearizedFamily], int]:
        """All families at the current estimate. The RPC rows: the RPC stage (image coordinates
        without bias) predicted to second order from its cached evaluation — re-evaluated exactly
        where a row's point moved more than ``relin_m`` from it — then the bias model applied
        exactly, so the prediction's only error is the RPC's third-order term over the move (the
        bias's cross terms with the point, e.g. an affine's scale times the image motion, are
        exact). GCP and bias priors (linear) exactly. Returns the families and the number of RPC
        rows re-evaluated."""
        o = self.problem.observations
        dp = self.points[o.point_index] - self._c_p
        dp2 = np.einsum("ka,ka->k", dp, dp)
        moved = np.flatnonzero(dp2 > relin_m * relin_m)
        self._moved_rows = moved
        if moved.size:
            self._set_cache(moved)
        prob = self.problem
        gcp = prob.gcp if prob.gcp is not None and prob.gcp.size else None
        every = _RowPredictor(o, o.point_index, self._c_p, self._c_cr, self._c_jr, self._c_hr,
                              self._c_ok, gcp)  # fmt: skip
        fams = every.families(self.points, self._thetas(self.theta))
        if prob.bias_prior is not None:
            fams.extend(prob.bias_prior.linearize(self._thetas(self.theta)))
        return fams, int(moved.size)

    def _row_masks(self, t: int) -> NDArray[np.bool_] | None:
        """Rows of family ``t`` (0: RPC, 1: GCP) that follow the graduated phase stage."""
        mix = self._mix
        if mix is None or t > 1:
            return None
        return mix[1] if t == 0 else mix[2]

    def _per_row(self, t: int, s: F64, fn: str) -> F64:
        """``weight``/``rho`` of family ``t``'s rows: the phase stage on the touched tracks'
        factors while an update runs its graduated schedule, the final stage elsewhere."""
        out = getattr(self.stage, fn)(s)
        mask = self._row_masks(t)
        if mask is not None and mask.any():
            assert self._mix is not None  # a row mask exists only while a phase mix is set
            out = np.where(mask, getattr(self._mix[0], fn)(s), out)
        return out

    def _weights(self, fams: Sequence[LinearizedFamily]) -> list[F64]:
        ws = []
        for t, f in enumerate(fams):
            s = f.norms()
            w = self._per_row(t, s, "weight") if f.robust else np.ones_like(s)
            if f.valid is not None:
                w = np.where(f.valid, w, 0.0)
            ws.append(w)
        return ws

    def _split(self, fams: Sequence[LinearizedFamily]) -> tuple[LinearizedFamily, LinearizedFamily | None, list[LinearizedFamily]]:  # fmt: skip
        rpc = fams[0]
        gcp = fams[1] if self.problem.gcp is not None and self.problem.gcp.size else None
        rest = list(fams[2:] if gcp is not None else fams[1:])
        return rpc, gcp, rest

    # ------------------------------------------------------------------ frozen model
    def _descs(self, fams: Sequence[LinearizedFamily], ws: Sequence[F64], fresh: bool = True) -> tuple[tuple[F64, F64, F64, F64], tuple[F64, F64, F64, F64] | None]:  # fmt: skip
        """:func:`_descriptors` of the RPC and GCP families at the current estimate."""
        rpc, gcp, _ = self._split(fams)
        mix = self._mix
        fl: Any = self._curv_floor
        gfl: Any = fl
        ex = self._exact_on()
        fr = self._fresh if fresh else None
        keep: NDArray[np.bool_] | None = None
        gkeep: NDArray[np.bool_] | None = None
        if ex and fr is not None:
            # the touched tracks' factors start far from their optimum: a curvature floor there
            # (Huber's exact ρ'' = 0 past the kink would overshoot), the exact one elsewhere
            fl = np.where(fr[0], max(fl, FRESH_FLOOR), fl)
            gfl = np.where(fr[1], max(gfl, FRESH_FLOOR), gfl)
            keep, gkeep = fr
        d = _descriptors(rpc, ws[0], self.stage, None if mix is None else (mix[0], mix[1]), fl,
                         ex, keep)  # fmt: skip
        gd = None
        if gcp is not None:
            gd = _descriptors(gcp, ws[1], self.stage, None if mix is None else (mix[0], mix[2]),
                              gfl, ex, gkeep)  # fmt: skip
        return d, gd

    def _exact_on(self) -> bool:
        """Whether the frozen model takes Newton's exact curvature where a point stays
        conditioned: Huber (``ρ'' >= 0``, the model stays positive semi-definite) while no step was
        damped, or always with :data:`EXACT_CURVATURE`."""
        if EXACT_CURVATURE:
            return True
        return self.stage.loss is RobustLoss.HUBER

    def _set_rows(self, ks: I64, qs: I64, fams: Sequence[LinearizedFamily],
                  d: tuple[F64, F64, F64, F64], gd: tuple[F64, F64, F64, F64] | None,
                  local: bool = False) -> None:  # fmt: skip
        """Freeze the Hessian pieces of RPC rows ``ks`` and GCP rows ``qs`` (whole tracks) at ``fams``
        (``local``: ``fams``, ``d`` and ``gd`` hold exactly those rows, in that order).

        Newton's exact curvature on a point's factors where its 3×3 block stays well conditioned
        with it (smallest eigenvalue at least ``EXACT_MIN_RATIO`` of the clamped block's), the
        clamped one elsewhere (a point whose rays all sit in Tukey's concave zone).
        """
        rpc, gcp, _ = self._split(fams)
        prob = self.problem
        r = self._r
        fk = np.arange(ks.size) if local else ks
        fq = np.arange(qs.size) if local else qs
        wf, cc, cx, rh = (x[fk] for x in d)
        # the RPC family always carries both Jacobians and its point index
        assert rpc.jac_point is not None and rpc.jac_block is not None
        assert rpc.point_index is not None
        jp, jb = rpc.jac_point[fk], rpc.jac_block[fk]
        hpp, e, hbb = _pieces(jp, jb, wf, cc, rh)
        use = cc
        # (gcp is not None only when prob.gcp is, see _split)
        gq = (
            prob.gcp.point_index[qs]
            if (gcp is not None and prob.gcp is not None and qs.size)
            else np.zeros(0, np.int64)
        )
        if qs.size and gcp is not None and gd is not None:
            gwf, gcc, gcx, grh = (x[fq] for x in gd)
            assert gcp.jac_point is not None  # a GCP family always has its point Jacobian
            ghpp = _pieces(gcp.jac_point[fq], None, gwf, gcc, grh)[0]
            guse = gcc
        if np.any(cx != cc) or (qs.size and np.any(gcx != gcc)):
            pts, inv = np.unique(
                np.concatenate([prob.observations.point_index[ks], gq]), return_inverse=True
            )
            lp, lq = inv[: ks.size], inv[ks.size :]
            hpp_x, e_x, hbb_x = _pieces(jp, jb, wf, cx, rh)
            h_c = _point_sum(hpp, lp, pts.size)
            h_x = _point_sum(hpp_x, lp, pts.size)
            if qs.size:
                # qs is non-empty only when the problem has GCPs, i.e. gcp is set (see _split)
                assert gcp is not None and gcp.jac_point is not None
                ghpp_x = _pieces(gcp.jac_point[fq], None, gwf, gcx, grh)[0]
                np.add.at(h_c, lq, ghpp)
                np.add.at(h_x, lq, ghpp_x)
            ok = np.linalg.eigvalsh(h_x)[:, 0] >= EXACT_MIN_RATIO * np.linalg.eigvalsh(h_c)[:, 0]
            self._exact_pt[pts] = ok
            sel = ok[lp]
            s3 = sel[:, None, None]
            hpp, e, hbb = np.where(s3, hpp_x, hpp), np.where(s3, e_x, e), np.where(s3, hbb_x, hbb)
            use = np.where(sel, cx, cc)
            if qs.size:
                ghpp = np.where(ok[lq][:, None, None], ghpp_x, ghpp)
                guse = np.where(ok[lq], gcx, gcc)
        r.hpp[ks], r.e[ks], r.hbb[ks] = hpp, e, hbb
        r.wf[ks], r.cc[ks], r.rh[ks] = wf, use, rh
        if qs.size and gcp is not None and gd is not None:
            r.ghpp[qs] = ghpp
            r.gwf[qs], r.gcc[qs], r.grh[qs] = gwf, guse, grh

    def _track_blocks(self, ks: I64, qs: I64) -> tuple[I64, NDArray[np.intp], F64, F64]:
        """The points ``P`` of whole tracks (RPC rows ``ks``, GCP rows ``qs``), each RPC row's
        index into ``P``, and ``H_P`` / ``H_P⁻¹`` from the frozen pieces."""
        prob = self.problem
        o = prob.observations
        r = self._r
        gq = (
            prob.gcp.point_index[qs]
            if (prob.gcp is not None and qs.size)
            else np.zeros(0, np.int64)
        )
        pts, inv = np.unique(np.concatenate([o.point_index[ks], gq]), return_inverse=True)
        lp, lq = inv[: ks.size], inv[ks.size :]
        h = _point_sum(r.hpp[ks], lp, pts.size)
        if qs.size:
            np.add.at(h, lq, r.ghpp[qs])
        hinv = cast(F64, np.linalg.inv(h + 1e-12 * np.eye(3)[None]))  # float64 in, float64 out
        return pts, lp, h, hinv

    def _schur_rows(self, ks: I64, qs: I64) -> tuple[F64, I64, NDArray[np.intp], F64, F64]:
        """Reduced-system contribution of whole tracks (RPC rows ``ks``, GCP rows ``qs``) from
        their frozen pieces: ``Σ_k Jbᵀ M Jb - Σ_j Σ_(k,l on j) E_k H_j⁻¹ E_lᵀ`` as ``(nblk, nblk,
        p, p)`` in :func:`_schur_sum`'s one-sided form; their points ``P``, each row's index into
        ``P``, ``H_P`` and ``H_P⁻¹``."""
        pts, lp, h, hinv = self._track_blocks(ks, qs)
        e = self._r.e[ks]
        out = _schur_sum(self.problem.observations.group_index[ks], lp, pts.size,
                         np.matmul(e, hinv[lp]), e, self._r.hbb[ks], len(self._offsets()) - 1, self._pmax)  # fmt: skip
        return out, pts, lp, h, hinv

    def _dense(self, g4: F64) -> F64:
        nblk, p = g4.shape[0], g4.shape[2]
        return g4.transpose(0, 2, 1, 3).reshape(nblk * p, nblk * p)

    def _rebuild(self) -> None:
        """Frozen Hessian at the current estimate, a fresh iSAM2 holding its reduced system."""
        prob = self.problem
        rows = prob.observations.family_rows()
        k_all = prob.observations.size
        if len(rows) != 1 or not np.array_equal(next(iter(rows.values())), np.arange(k_all)):
            raise InvalidInputError("AdjustmentSession needs one bias model for all groups")
        self._set_cache(np.arange(k_all))
        fams = self._cached_families(np.inf)[0]  # exact: every row cached at the estimate
        self._mix = None
        ws = self._weights(fams)
        rpc, gcp, rest = self._split(fams)
        self._pmax = p = int(max(prob.block_dims)) if prob.block_dims else 0
        nblk = len(prob.block_dims)
        n_q = gcp.size if gcp is not None else 0
        z = np.zeros
        self._r = _Rows(z((k_all, p, p)), z((k_all, p, 3)), z((k_all, 3, 3)), z((n_q, 3, 3)),
                        z(k_all), z(k_all), z((k_all, 2)), z(n_q), z(n_q), z((n_q, 3)))  # fmt: skip
        d, gd = self._descs(fams, ws)
        ks, qs = np.arange(k_all), np.arange(n_q)
        self._exact_pt = np.zeros(prob.n_points, dtype=bool)
        self._set_rows(ks, qs, fams, d, gd)
        g4, pts, lp, h, hinv = self._schur_rows(ks, qs)
        self._h = np.zeros((prob.n_points, 3, 3))
        self._hinv = np.zeros((prob.n_points, 3, 3))
        self._h[pts], self._hinv[pts] = h, hinv
        self._bk = -np.matmul(hinv[lp], self._r.e.transpose(0, 2, 1))
        for f in rest:  # bias priors (L2, no points)
            if f.jac_block is not None and f.block_index is not None:
                np.add.at(
                    g4,
                    (f.block_index, f.block_index),
                    np.matmul(f.jac_block.transpose(0, 2, 1), f.jac_block),
                )
        g = self._dense(g4)
        self._g = 0.5 * (g + g.T)  # the frozen model: Σ of the frozen tracks (+ bias priors)
        self._gi = np.zeros_like(self._g)  # what iSAM2 holds (pushed block pairs of _g)
        self._theta0 = self.theta.copy()
        # where the frozen blocks were built: per point, and the envelope of the biases
        self._frozen_p = self.points.copy()
        self._frozen_th = (self.theta.copy(), self.theta.copy())
        params = gtsam.ISAM2Params()
        params.enableRelinearization = False
        self._isam = gtsam.ISAM2(params)
        values = gtsam.Values()
        for q, t in enumerate(self._thetas(self._theta0)):
            values.insert(bias_key(q), np.asarray(t, dtype=float))
        self._lin_values = values
        self._fidx: dict[tuple[int, int], int] = {}
        self._corr_idx: dict[int, int] = {}  # bias block -> iSAM2 index of its linear term
        self._lin_last = None
        nz = np.abs(g4).reshape(nblk, nblk, -1).max(axis=2) > 0.0
        nz = nz | nz.T  # g4 is one-sided (see _schur_sum)
        nz[np.arange(nblk), np.arange(nblk)] = True
        self._pending = {(int(a), int(c)) for a, c in zip(*np.nonzero(np.triu(nz)), strict=True)}
        self._isam_update(None, values)
        self._reserve()

    def _reserve(self) -> None:
        """Give the per-row and per-point arrays spare capacity (see :func:`_extend`), so that
        the first updates of a session append rows without copying the block."""
        r = self._r
        self._r = _Rows(*(_extend(getattr(r, f.name), 0) for f in fields(_Rows)))
        for name in ("_bk", "_h", "_hinv", "_exact_pt", "_frozen_p", "_c_cr", "_c_jr", "_c_hr", "_c_ok", "_c_p"):  # fmt: skip
            setattr(self, name, _extend(getattr(self, name), 0))

    def _refresh(self, pts: I64, fams: Sequence[LinearizedFamily],
                 d: tuple[F64, F64, F64, F64], gd: tuple[F64, F64, F64, F64] | None) -> int:  # fmt: skip
        """Relinearise the frozen Hessian of tracks ``pts`` at ``fams`` (their rows' pieces, point
        blocks and Schur complements); the changed block pairs are pushed to iSAM2 with the next
        update. Returns the number of RPC rows refreshed."""
        if not pts.size:
            return 0
        ks, qs = self._track_rows(pts)
        return self._refresh_rows(pts, ks, qs, fams, d, gd)

    def _track_masks(self, pts: I64) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Masks of the RPC rows and GCP rows of points ``pts``."""
        prob = self.problem
        gq = prob.gcp.point_index if prob.gcp is not None else np.zeros(0, np.int64)
        return np.isin(prob.observations.point_index, pts), np.isin(gq, pts)

    def _track_rows(self, pts: I64) -> tuple[I64, I64]:
        """The RPC rows and GCP rows of points ``pts``."""
        prob = self.problem
        ks = np.flatnonzero(np.isin(prob.observations.point_index, pts))
        qs = (
            np.flatnonzero(np.isin(prob.gcp.point_index, pts))
            if prob.gcp is not None
            else np.zeros(0, np.int64)
        )
        return ks, qs

    def _refresh_rows(self, pts: I64, ks: I64, qs: I64, fams: Sequence[LinearizedFamily],
                      d: tuple[F64, F64, F64, F64], gd: tuple[F64, F64, F64, F64] | None,
                      local: bool = False) -> int:  # fmt: skip
        """:meth:`_refresh` of the tracks of ``pts`` given their rows ``ks`` / ``qs`` (``local``:
        the families hold exactly those rows, see :meth:`_set_rows`)."""
        r = self._r
        # the tracks' frozen terms before: t_k = E_k H⁻¹ is -B_kᵀ (kept in _bk)
        t_old, e_old, hbb_old = -self._bk[ks].transpose(0, 2, 1), r.e[ks], r.hbb[ks]
        self._set_rows(ks, qs, fams, d, gd, local)
        pp, lp, h, hinv = self._track_blocks(ks, qs)
        e_new = r.e[ks]
        t_new = np.matmul(e_new, hinv[lp])
        self._h[pp], self._hinv[pp] = h, hinv
        self._bk[ks] = -t_new.transpose(0, 2, 1)
        # their change in one pass over the pairs: new minus old Schur complement
        delta = _schur_sum(self.problem.observations.group_index[ks], lp, pp.size,
                           np.concatenate([t_new, -t_old], axis=2), np.concatenate([e_new, e_old], axis=2),
                           r.hbb[ks] - hbb_old, len(self._offsets()) - 1, self._pmax)  # fmt: skip
        self._add_model(delta)
        self._frozen_p[pts] = self.points[pts]
        lo, hi = self._frozen_th
        self._frozen_th = (np.minimum(lo, self.theta), np.maximum(hi, self.theta))
        return int(ks.size)

    def _add_model(self, delta4: F64) -> None:
        """``_g += delta`` (``(nblk, nblk, p, p)``); its non-zero block pairs become pending."""
        nblk, p = delta4.shape[0], delta4.shape[2]
        nz = np.abs(delta4).reshape(nblk, nblk, -1).max(axis=2) > 0.0
        a, c = np.nonzero(nz)
        if a.size <= LOCAL_PAIRS:
            # a local change (a few tracks' images): its blocks only, symmetrised into _g
            g = self._g.reshape(nblk, p, nblk, p)
            for aq, cq in zip(a.tolist(), c.tolist(), strict=True):
                blk = 0.5 * delta4[aq, cq]
                g[aq, :, cq, :] += blk
                g[cq, :, aq, :] += blk.T
        else:
            dd = self._dense(delta4)
            self._g += 0.5 * (dd + dd.T)
        nz = np.triu(nz | nz.T)
        self._pending |= {(int(a), int(c)) for a, c in zip(*np.nonzero(nz), strict=True)}

    def _stale_points(self, d: tuple[F64, F64, F64, F64], gd: tuple[F64, F64, F64, F64] | None) -> I64:  # fmt: skip
        """Points with a factor whose Newton weight ``M`` moved more than ``RELIN_WEIGHT`` (in
        units of a fully weighted factor) from its frozen one."""
        r = self._r
        prob = self.problem

        def stale(desc: tuple[F64, F64, F64, F64], exact: NDArray[np.bool_], wf0: F64, c0: F64, rh0: F64) -> NDArray[np.bool_]:  # fmt: skip
            wf, cc, cx, rh = desc
            c = np.where(exact, cx, cc)
            cos = np.einsum("km,km->k", rh, rh0)
            rot = np.abs(c - wf) * np.sqrt(np.maximum(2.0 * (1.0 - cos * cos), 0.0))
            return (np.abs(wf - wf0) > RELIN_WEIGHT) | (np.abs(c - c0) > RELIN_WEIGHT) | (rot > RELIN_WEIGHT)  # fmt: skip

        pj = prob.observations.point_index
        bad = pj[stale(d, self._exact_pt[pj], r.wf, r.cc, r.rh)]
        if gd is not None and prob.gcp is not None:
            gq = prob.gcp.point_index
            bad = np.concatenate([bad, gq[stale(gd, self._exact_pt[gq], r.gwf, r.gcc, r.grh)]])
        return np.unique(bad)

    def _isam_update(
        self, rhs: F64 | None, values: gtsam.Values | None = None
    ) -> gtsam.Values | None:
        """One ``ISAM2.update``: the pending block pairs of the frozen model replace their old
        factors, and (``rhs`` given) the linear term ``G_isam (θ - θ0) + rhs`` replaces the last
        one (so the update's minimiser is the chord step ``θ + G_isam⁻¹ rhs``). Returns the
        estimate when ``rhs`` was given."""
        off = self._offsets().tolist()
        graph = gtsam.NonlinearFactorGraph()
        remove: list[int] = []
        keys: list[tuple[int, int]] = []
        zeros = {p: (np.zeros((p, p)), np.zeros(p)) for p in set(np.diff(off).tolist())}
        lin_values = self._lin_values
        for a, c in sorted(self._pending):
            sa, sc = slice(off[a], off[a + 1]), slice(off[c], off[c + 1])
            blk = self._g[sa, sc]  # gtsam copies what it is given
            self._gi[sa, sc] = blk
            self._gi[sc, sa] = blk.T
            old = self._fidx.pop((a, c), None)
            if old is not None:
                remove.append(old)
            za, zc = zeros[off[a + 1] - off[a]], zeros[off[c + 1] - off[c]]
            if a == c:
                fac = gtsam.HessianFactor(bias_key(a), blk, za[1], 0.0)
            elif blk.any():
                fac = gtsam.HessianFactor(bias_key(a), bias_key(c), za[0], blk, za[1], zc[0], zc[1], 0.0)  # fmt: skip
            else:
                continue
            graph.add(gtsam.LinearContainerFactor(fac, lin_values))
            keys.append((a, c))
        self._pending = set()
        lin_blocks: list[int] = []
        if rhs is not None:
            # the linear term, per bias block; only the blocks whose term changed are replaced
            # (after a local change, e.g. one new GCP, that is a few blocks, not the whole block)
            lin = self._gi @ (self.theta - self._theta0) + rhs
            last = getattr(self, "_lin_last", None)
            if last is None or last.shape != lin.shape:
                last = np.full_like(lin, np.nan)
            # per block: did any of its terms move more than LIN_TOL (NaN: never sent)?
            moved = ~(np.abs(lin - last) <= LIN_TOL)
            sized = np.diff(off) > 0  # (reduceat needs each block's start inside and distinct)
            changed = np.zeros(len(off) - 1, dtype=bool)
            if sized.any():
                changed[sized] = np.maximum.reduceat(moved, np.asarray(off[:-1])[sized])
            needed = np.zeros(len(off) - 1, dtype=bool)
            if sized.any():
                needed[sized] = np.maximum.reduceat(
                    np.abs(lin) > LIN_TOL, np.asarray(off[:-1])[sized]
                )
            for a in range(len(off) - 1):
                if a in self._corr_idx and not changed[a]:
                    continue
                sl = slice(off[a], off[a + 1])
                if a not in self._corr_idx and not needed[a]:
                    # no term in iSAM2 yet and none needed (a session's first update: only the
                    # touched blocks' terms are non-zero)
                    last[sl] = lin[sl]
                    continue
                f = gtsam.HessianFactor(bias_key(a), zeros[off[a + 1] - off[a]][0], lin[sl], 0.0)
                graph.add(gtsam.LinearContainerFactor(f, lin_values))
                lin_blocks.append(a)
                old_lin = self._corr_idx.pop(a, None)
                if old_lin is not None:
                    remove.append(old_lin)
                last[sl] = lin[sl]
            self._lin_last = last
        res = self._isam_call(self._isam.update, graph, values if values is not None else gtsam.Values(), remove)  # fmt: skip
        idx = list(res.getNewFactorsIndices())
        for q, key in enumerate(keys):
            self._fidx[key] = idx[q]
        for q, a in enumerate(lin_blocks):
            self._corr_idx[a] = idx[len(keys) + q]
        if rhs is None:
            return None
        return cast(gtsam.Values, self._isam_call(self._isam.calculateBestEstimate))

    def _isam_call(self, fn: Any, *args: Any) -> Any:
        """``fn(*args)`` (iSAM2); GTSAM's indeterminate-system exception becomes an
        :class:`UnderconstrainedError` naming the bias group (its parameters in ``free``)."""
        try:
            return fn(*args)
        except RuntimeError as exc:
            if not is_indeterminate(exc):
                raise
            sym = indeterminate_symbol(exc)
            groups = self.problem.groups
            g = sym[1] if sym is not None and sym[0] == BIAS else -1
            off = self._offsets()
            if 0 <= g < len(groups):
                what = f"the bias of {groups[g].name!r}"
                free = list(self.problem.param_names[off[g] : off[g + 1]])
            else:
                what, free = "a bias group", []
            raise UnderconstrainedError(
                f"iSAM2 finds the reduced system indeterminate at {what}: its parameters are not "
                "determined by the session's observations and priors (e.g. a GCP removed or "
                "corrected was the only control of its images); add GCPs or weak bias priors "
                "(`blockgraph adjust satellite --bias-prior-sigma`, SatelliteOptions / SolverOptions "
                "bias_prior_sigma_px), or re-solve in batch",
                free=free,
            ) from None

    # ------------------------------------------------------------------ the chord iteration
    def _gradient(self, fams: Sequence[LinearizedFamily], ws: Sequence[F64]) -> tuple[F64, F64]:
        nb, jn = self.layout.n_params, self.problem.n_points
        off = self._offsets()
        g_b = np.zeros(nb)
        g_p = np.zeros((jn, 3))
        for f, w in zip(fams, ws, strict=True):
            r = f.residual * w[:, None]
            if f.jac_block is not None and f.block_index is not None:
                rows = off[f.block_index][:, None] + np.arange(f.block_dim)[None, :]
                g_b += np.bincount(
                    rows.ravel(), np.einsum("kma,km->ka", f.jac_block, r).ravel(), nb
                )
            if f.jac_point is not None and f.point_index is not None:
                gp = np.einsum("kma,km->ka", f.jac_point, r)
                g_p += _point_sum(gp, f.point_index, jn)
        return g_b, g_p

    def _cost(self, fams: Sequence[LinearizedFamily]) -> float:
        """Robust cost ``Σ ρ`` (inf when a factor left the model's domain)."""
        c = 0.0
        for t, f in enumerate(fams):
            if f.valid is not None and not f.valid.all():
                return float("inf")
            s = f.norms()
            c += float(np.sum(self._per_row(t, s, "rho") if f.robust else 0.5 * s * s))
        return c

    def _frozen_near(self, prev_points: F64, prev_theta: F64) -> bool:
        """Whether the frozen Hessian is the exact one to the tolerances over the last step: every
        point within ``EXACT_M`` of where its track was frozen, at the step's start and end, and
        every bias parameter within ``EXACT_PX`` of every value it was frozen at."""
        fp = self._frozen_p
        for x in (self.points, prev_points):
            d = x - fp
            if d.size and np.einsum("ja,ja->j", d, d).max() > EXACT_M * EXACT_M:
                return False
        lo, hi = self._frozen_th
        for t in (self.theta, prev_theta):
            if t.size and max(np.abs(t - lo).max(), np.abs(t - hi).max()) > EXACT_PX:
                return False
        return True

    def _l2_fast_step(self, touched: I64, new_rows: I64, new_q: I64) -> tuple[F64, F64] | None:
        """The first step of an L2 update from a stationary estimate, in work proportional to the
        touched tracks plus one back-substitution: before the new factors the gradient was zero
        (every point optimal, the biases' sum balanced), the new factors leave every other
        factor where it was, so the gradient is theirs alone. Refreshes the touched tracks'
        frozen blocks, hands the reduced step to iSAM2; returns ``(d_theta, d_points)``, or None
        when a touched row needs re-evaluating first (then the general iteration runs)."""
        prob = self.problem
        o = prob.observations
        ks, qs = self._track_rows(touched)
        dp = self.points[o.point_index[ks]] - self._c_p[ks]
        if ks.size and np.einsum("ka,ka->k", dp, dp).max() > RELIN_M * RELIN_M:
            return None
        # the touched tracks' families (local points; with a GCP family, empty or not, when the
        # problem has priors, as _split expects)
        pred_t = self._row_predictor(touched, ks, qs)
        fams = pred_t.families(self.points[touched], self._thetas(self.theta))
        if len(fams) == 1 and prob.gcp is not None and prob.gcp.size:
            fams.append(prob.gcp.subset(qs).linearize(self.points))
        ws = self._weights(fams)
        d, gd = self._descs(fams, ws, fresh=False)
        self._refresh_rows(touched, ks, qs, fams, d, gd, local=True)
        nb, jn = self.layout.n_params, prob.n_points
        rows_b = self._rows_b()
        new_k = np.isin(ks, new_rows)
        rpc = fams[0]
        assert rpc.jac_block is not None and rpc.jac_point is not None
        r = rpc.residual[new_k] * ws[0][new_k, None]
        g_b = np.bincount(rows_b[ks[new_k]].ravel(),
                          np.einsum("kma,km->ka", rpc.jac_block[new_k], r).ravel(), nb)  # fmt: skip
        g_p = np.zeros((jn, 3))
        gp = np.einsum("kma,km->ka", rpc.jac_point[new_k], r)
        pj = o.point_index[ks[new_k]]
        g_p += _point_sum(gp, pj, jn)
        if len(fams) > 1 and prob.gcp is not None:
            gf = fams[1]
            assert gf.jac_point is not None
            new_g = np.isin(qs, new_q)
            rq = gf.residual[new_g] * ws[1][new_g, None]
            gq = np.einsum("kma,km->ka", gf.jac_point[new_g], rq)
            g_p += _point_sum(gq, prob.gcp.point_index[qs[new_g]], jn)
        # reduced gradient: only the touched tracks' rows carry a point gradient
        tg = np.einsum("kap,ka->kp", self._bk[ks], g_p[o.point_index[ks]])
        rhs = -g_b - np.bincount(rows_b[ks].ravel(), tg.ravel(), nb)
        est = self._isam_update(cast(F64, rhs))
        assert est is not None
        theta_new = np.concatenate(
            [np.asarray(est.atVector(bias_key(g))) for g in range(len(prob.groups))]
        ) if prob.groups else np.zeros(0)  # fmt: skip
        d_b = theta_new - self.theta
        d_p = np.zeros((jn, 3))
        d_p[touched] = -np.einsum("jab,jb->ja", self._hinv[touched], g_p[touched])
        bk_db = np.einsum("kap,kp->ka", self._bk, d_b[rows_b])
        d_p += _point_sum(bk_db, o.point_index, jn)
        return d_b, d_p

    def _point_newton(self, pts: I64, iterations: int = POINT_ITERATIONS) -> None:
        """Minimise the robust cost over points ``pts`` with the biases fixed (each point's own
        small problem): Newton with Huber's exact curvature (floored at ``POINT_FLOOR``·w) and a
        per-point backtracking line search on its exact (predicted) cost. For the points the
        frozen model describes badly — a ray at Huber's kink, or a block that needs the clamped
        curvature — where the chord would creep or cycle."""
        prob = self.problem
        o = prob.observations
        ks = np.flatnonzero(np.isin(o.point_index, pts))
        if not ks.size:
            return
        n = pts.size
        qs = (
            np.flatnonzero(np.isin(prob.gcp.point_index, pts))
            if prob.gcp is not None
            else np.zeros(0, np.int64)
        )
        rows = self._row_predictor(pts, ks, qs)
        lp = rows.lp
        lq = rows.gcp.point_index if rows.gcp is not None else np.zeros(0, np.int64)
        thetas = self._thetas(self.theta)
        stage = self.stage

        def families(x: F64) -> list[LinearizedFamily]:
            return rows.families(x, thetas)

        def costs(fams: list[LinearizedFamily]) -> F64:
            c = np.zeros(n)
            for f, idx in zip(fams, (lp, lq), strict=False):
                rho = stage.rho(f.norms())
                if f.valid is not None:
                    rho = np.where(f.valid, rho, np.inf)
                c += np.bincount(idx, rho, n)
            return c

        x = self.points[pts].copy()
        fams = families(x)
        c0 = costs(fams)
        active = np.isfinite(c0)
        for _ in range(iterations):
            h = np.zeros((n, 3, 3))
            grad = np.zeros((n, 3))
            for f, idx in zip(fams, (lp, lq), strict=False):
                assert f.jac_point is not None
                w = stage.weight(f.norms())
                if f.valid is not None:
                    w = np.where(f.valid, w, 0.0)
                wf, cc, _, rh = _descriptors(f, w, stage, None, POINT_FLOOR)
                h += _point_sum(_pieces(f.jac_point, None, wf, cc, rh)[0], idx, n)
                gk = np.einsum("kma,km->ka", f.jac_point, f.residual * w[:, None])
                grad += _point_sum(gk, idx, n)
            ok = active & (np.linalg.eigvalsh(h)[:, 0] > 1e-12)
            if not ok.any():
                break
            dx = np.zeros((n, 3))
            dx[ok] = -np.linalg.solve(h[ok], grad[ok][..., None])[..., 0]
            slope = np.einsum("ja,ja->j", grad, dx)
            a = np.ones(n)
            todo = ok & (slope < 0.0)
            x_new = x.copy()
            for _ls in range(12):
                x_try = np.where(todo[:, None], x + a[:, None] * dx, x_new)
                f_try = families(x_try)
                c_try = costs(f_try)
                good = todo & (c_try <= c0 + 1e-4 * a * slope)
                x_new[good] = x_try[good]
                c0 = np.where(good, c_try, c0)
                todo = todo & ~good
                if not todo.any():
                    break
                a = np.where(todo, 0.5 * a, a)
            moved = np.max(np.abs(x_new - x), axis=1)
            x = x_new
            fams = families(x)
            c0 = costs(fams)
            active = active & (moved > POINT_TOL_M)
            if not active.any():
                break
        self.points[pts] = x

    def _robust_first_step(self, touched: I64, new_rows: I64, new_q: I64) -> bool:
        """The first step of a robust update that only adds tracks (new points with their rays and
        priors), from a stationary estimate: the old block enters as its frozen quadratic model
        (zero gradient), marginalised onto the biases the new rays see (``Λ_S = ((G⁻¹)_SS)⁻¹``),
        and the small problem "``½ uᵀ Λ_S u`` + the new factors' robust cost" over those biases
        ``u`` and the new points is solved by Newton with a backtracking line search on its exact
        cost. Its optimum moves all biases by ``G⁻¹`` times the new factors' pull there and every
        old point by its back-substitution. (One frozen-model step instead overshoots: a new
        survey starts in Huber's linear zone, whose curvature along the residual is zero.)
        Returns False, changing nothing, when the touched tracks have old rows or the model fails.
        """
        prob = self.problem
        o = prob.observations
        ks, qs = self._track_rows(touched)
        if not ks.size or not np.isin(ks, new_rows).all() or not np.isin(qs, new_q).all():
            return False
        dp0 = self.points[o.point_index[ks]] - self._c_p[ks]
        if np.einsum("ka,ka->k", dp0, dp0).max() > RELIN_M * RELIN_M:
            return False
        rows_b = self._rows_b()[ks]
        sel, inv_b = np.unique(rows_b, return_inverse=True)
        inv_b = inv_b.reshape(rows_b.shape)
        n_s, n_t = sel.size, touched.size
        rows = self._row_predictor(touched, ks, qs)
        lp = rows.lp
        try:
            fac = scipy.linalg.cho_factor(self._g, lower=True, check_finite=False)
            eye = np.zeros((self._g.shape[0], n_s))
            eye[sel, np.arange(n_s)] = 1.0
            c_all = scipy.linalg.cho_solve(fac, eye, check_finite=False)
            c_sel = c_all[sel]
            lam = scipy.linalg.cho_solve(scipy.linalg.cho_factor(c_sel, lower=True, check_finite=False),
                                         np.eye(n_s), check_finite=False)  # fmt: skip
        except (np.linalg.LinAlgError, ValueError):
            return False
        lam = 0.5 * (lam + lam.T)
        theta0 = self.theta
        stage = self.stage

        def families(u: F64, x: F64, jac: bool) -> list[LinearizedFamily]:
            th = theta0.copy()
            th[sel] += u
            return rows.families(x, self._thetas(th), jacobians=jac)

        def cost(u: F64, fams: list[LinearizedFamily]) -> float:
            c = 0.5 * float(u @ lam @ u)
            for f in fams:
                if f.valid is not None and not f.valid.all():
                    return float("inf")
                c += float(np.sum(stage.rho(f.norms())))
            return c

        u = np.zeros(n_s)
        x = self.points[touched].copy()
        # the small system (the new points, then the biases u) solved with the points eliminated
        # per point (3×3 blocks; each couples only to its rays' biases): O(points + biases³)
        p = self._pmax
        lg = inv_b[:, 0] // max(p, 1)  # a row's touched bias block, locally (n_s = blocks · p)
        if p == 0 or not np.array_equal(inv_b, lg[:, None] * p + np.arange(p)[None, :]):
            return False  # (one bias model, whole blocks: always, see _rebuild)
        n_lg = n_s // p
        fams = families(u, x, True)
        c0 = cost(u, fams)
        n_it = 0
        for n_it in range(1, SUB_ITERATIONS + 1):  # noqa: B007 (logged)
            f = fams[0]
            assert f.jac_point is not None and f.jac_block is not None
            w = stage.weight(f.norms())
            if f.valid is not None:
                w = np.where(f.valid, w, 0.0)
            wf, cc, _, rh = _descriptors(f, w, stage, None, SUB_FLOOR)
            hpp, e, hbb = _pieces(f.jac_point, f.jac_block, wf, cc, rh)
            r = f.residual * w[:, None]
            g_u = lam @ u + np.bincount(inv_b.ravel(), np.einsum("kmp,km->kp", f.jac_block, r).ravel(), n_s)  # fmt: skip
            g_x = _point_sum(np.einsum("kma,km->ka", f.jac_point, r), lp, n_t)
            h_x = _point_sum(hpp, lp, n_t)
            if len(fams) > 1:
                fg = fams[1]
                assert fg.jac_point is not None and fg.point_index is not None
                wg = stage.weight(fg.norms())
                gwf, gcc, _, grh = _descriptors(fg, wg, stage, None, SUB_FLOOR)
                gh = _pieces(fg.jac_point, None, gwf, gcc, grh)[0]
                g_x += _point_sum(np.einsum("kma,km->ka", fg.jac_point, fg.residual * wg[:, None]), fg.point_index, n_t)  # fmt: skip
                h_x += _point_sum(gh, fg.point_index, n_t)
            try:  # positive definite (curvature floor SUB_FLOOR): Cholesky
                hinv = np.linalg.inv(h_x + 1e-12 * np.eye(3)[None])
                t = np.matmul(e, hinv[lp])  # (k, p, 3): E_k H_x⁻¹
                s4 = self._dense(_schur_sum(lg, lp, n_t, t, e, hbb, n_lg, p))
                s_u = lam + 0.5 * (s4 + s4.T)
                rhs = g_u - np.bincount(inv_b.ravel(), np.einsum("kpa,ka->kp", t, g_x[lp]).ravel(), n_s)  # fmt: skip
                hf = scipy.linalg.cho_factor(s_u + 1e-12 * np.eye(n_s), lower=True, check_finite=False)  # fmt: skip
                step_u = -scipy.linalg.cho_solve(hf, rhs, check_finite=False)
            except (np.linalg.LinAlgError, ValueError):
                return False
            coupling = _point_sum(np.einsum("kpa,kp->ka", e, step_u[inv_b]), lp, n_t)
            step_x = -np.einsum("jab,jb->ja", hinv, g_x + coupling)
            grad = np.concatenate([g_x.ravel(), g_u])
            step = np.concatenate([step_x.ravel(), step_u])
            slope = float(grad @ step)
            if not slope < 0.0:
                break
            a = 1.0
            for _ls in range(12):
                xn = x + a * step[: 3 * n_t].reshape(-1, 3)
                un = u + a * step[3 * n_t :]
                fn = families(un, xn, True)
                cn = cost(un, fn)
                if cn <= c0 + 1e-4 * a * slope:
                    break
                a *= 0.5
            else:
                break
            x, u, fams, c0 = xn, un, fn, cn
            if a * np.max(np.abs(step[3 * n_t :]), initial=0.0) <= SUB_TOL_PX and (
                a * np.max(np.abs(step[: 3 * n_t])) <= SUB_TOL_M
            ):
                break
        if not np.isfinite(c0):
            return False
        logger.debug(
            "first robust step: %d Newton iterations on %d biases, %d points", n_it, n_s, n_t
        )
        d_b = c_all @ (lam @ u)  # the old block's response to the new factors' pull G⁻¹ P g
        rows_all = self._rows_b()
        bk_db = np.einsum("kap,kp->ka", self._bk, d_b[rows_all])
        dp = _point_sum(bk_db, o.point_index, prob.n_points)
        self.theta = self.theta + d_b
        self.points = self.points + dp
        self.points[touched] = x
        return True

    def _iterate(self, touched: Sequence[int], kind: str, t_start: float, max_iterations: int | None = None,
                 new_rows: I64 | None = None, new_q: I64 | None = None) -> UpdateReport:  # fmt: skip
        prob = self.problem
        nb = self.layout.n_params
        obs = prob.observations
        rows_b = self._rows_b()
        max_it = self.max_iterations if max_iterations is None else max_iterations
        last_step: float | None = None
        last_step_m = float("inf")
        quadratic = self.stage.loss is RobustLoss.L2 and all(
            st.loss is RobustLoss.L2 for st in self.options.robust.stages
        )
        blocks: set[int] = set()
        t_isam = 0.0
        converged = False
        step_px = step_m = float("nan")
        it = 0
        touched_a = np.asarray(sorted(set(int(j) for j in touched)), dtype=np.int64)
        relinearized = refreshed = 0
        prev: tuple[F64, F64, float] | None = None
        slope: float | None = None
        halvings = 0
        # graduated robustness for the touched tracks' factors, as the batch schedule reaches
        # them: its intermediate robust stages (Huber) first, then the final loss; the rest of
        # the block stays final. Not L2: an unbounded blunder would drag the biases while the
        # old factors already run the redescending loss (they would reject good observations)
        phases = [st for st in self.options.robust.stages[:-1] if st.loss is not RobustLoss.L2]
        phases = phases + [self.stage] if touched_a.size else [self.stage]
        phase = 0
        in_phase = 0
        self._set_phase(phases[0], touched_a.tolist())
        self._fresh = self._track_masks(touched_a) if touched_a.size else None
        first = 1
        if (
            quadratic
            and self._stationary
            and new_rows is not None
            and new_q is not None
            and touched_a.size
        ):
            t0 = time.perf_counter()
            prev_state = (self.theta.copy(), self.points.copy())
            fast = self._l2_fast_step(touched_a, new_rows, new_q)
            t_isam += time.perf_counter() - t0
            if fast is not None:
                d_b, dp = fast
                blocks |= {int(g) for g in np.unique(prob.observations.group_index[np.isin(obs.point_index, touched_a)])}  # fmt: skip
                self.theta = self.theta + d_b
                self.points = self.points + dp
                step_px = float(np.max(np.abs(d_b))) if d_b.size else 0.0
                step_m = float(np.max(np.abs(dp))) if dp.size else 0.0
                it = first
                first = 2
                if self._frozen_near(prev_points=prev_state[1], prev_theta=prev_state[0]):
                    converged = True
                    logger.debug("%s: L2 step from the stationary estimate, exact", kind)
        if (
            not converged
            and first == 1
            and self._exact_on()
            and touched_a.size
            and new_rows is not None
            and new_q is not None
        ):
            t0 = time.perf_counter()
            th0, p0 = self.theta.copy(), self.points.copy()
            if self._robust_first_step(touched_a, new_rows, new_q):
                it, first = 1, 2
                self._fresh = None
                # the first step counts for the contraction test of the next one
                last_step = float(np.max(np.abs(self.theta - th0), initial=0.0))
                last_step_m = float(np.max(np.abs(self.points - p0), initial=0.0))
            t_isam += time.perf_counter() - t0
        last_it = max_it + PHASE_ITERATIONS * (len(phases) - 1) + 1
        for it in range(first, first if converged else last_it + 1):
            in_phase += 1
            relin_m = RELIN_M
            fams, n_exact = self._cached_families(relin_m)
            relinearized += n_exact
            # rows re-evaluated exactly get their tracks' frozen blocks refreshed with them (so
            # the frozen model is the exact Gauss-Newton one again)
            moved_pts = np.unique(obs.point_index[self._moved_rows]) if n_exact else None
            ws = self._weights(fams)
            cost = self._cost(fams)
            if prev is not None and not cost <= prev[2] * (1.0 + COST_RTOL) and halvings < 8:
                # safeguard: the step raised the robust cost (or left the RPC domain) — go back
                # half-way (a frozen Hessian can under-estimate a weak point's curvature)
                halvings += 1
                # and damp: a larger curvature floor (towards the IRLS majoriser, which never
                # overshoots) on the factors in Huber's linear / Tukey's concave zone
                self._curv_floor = min(1.0, 3.0 * self._curv_floor)
                a = 0.5
                if slope is not None and slope < 0.0 and np.isfinite(cost) and self._exact_on():
                    # the minimiser of the quadratic through the cost and its slope at the step's
                    # start and the cost at its end (the step is the unit one), kept in [0.1, 0.5]
                    curv = cost - prev[2] - slope
                    a = float(np.clip(-slope / (2.0 * curv), 0.1, 0.5)) if curv > 0.0 else 0.5
                    slope *= a  # the next trial's unit step is this one's a
                self.theta = prev[0] + a * (self.theta - prev[0])
                self.points = prev[1] + a * (self.points - prev[1])
                continue
            if prev is not None and halvings == 0:
                self._curv_floor = max(CURV_FLOOR, 0.5 * self._curv_floor)  # relax after success
            halvings = 0
            prev = (self.theta.copy(), self.points.copy(), cost)
            # relinearise the touched tracks, and every track whose robust weights moved
            t0 = time.perf_counter()
            d, gd = self._descs(fams, ws)
            stale = np.union1d(touched_a, self._stale_points(d, gd))
            if moved_pts is not None:
                stale = np.union1d(stale, moved_pts)
            if it > 1 and quadratic:
                # tracks whose point moved far from where its block was frozen: refreshed (the
                # frozen Hessian's error there would make the chord iteration crawl along the
                # block's weak, datum-like mode)
                d_fp = self.points - self._frozen_p
                far = np.flatnonzero(np.einsum("ja,ja->j", d_fp, d_fp) > EXACT_M * EXACT_M)
                if far.size:
                    stale = np.union1d(stale, far)
            refreshed += self._refresh(stale, fams, d, gd)
            blocks |= {int(a) for pair in self._pending for a in pair}
            t_isam += time.perf_counter() - t0
            g_b, g_p = self._gradient(fams, ws)
            # reduced gradient: rhs = -g_b + E H⁻¹ g_p = -g_b - Σ_k B_kᵀ g_p[j_k]
            tg = np.einsum("kap,ka->kp", self._bk, g_p[obs.point_index])
            rhs = -g_b - np.bincount(rows_b.ravel(), tg.ravel(), nb)
            t0 = time.perf_counter()
            est = self._isam_update(rhs)
            assert est is not None
            theta_new = np.concatenate(
                [np.asarray(est.atVector(bias_key(g))) for g in range(len(prob.groups))]
            ) if prob.groups else np.zeros(0)  # fmt: skip
            t_isam += time.perf_counter() - t0
            d_b = theta_new - self.theta
            dp = -np.einsum("jab,jb->ja", self._hinv, g_p)
            bk_db = np.einsum("kap,kp->ka", self._bk, d_b[rows_b])
            dp += _point_sum(bk_db, obs.point_index, prob.n_points)
            step_px = float(np.max(np.abs(d_b))) if d_b.size else 0.0
            step_m = float(np.max(np.abs(dp))) if dp.size else 0.0
            slope = float(g_b @ d_b + np.einsum("ja,ja->", g_p, dp))  # the cost's along the step
            self.theta = theta_new
            self.points = self.points + dp
            self._last_moved = np.flatnonzero(np.max(np.abs(dp), axis=1) > POLISH_POINT_M)
            assert prev is not None  # set before every step
            if quadratic and self._frozen_near(prev_points=prev[1], prev_theta=prev[0]):
                # L2: the step is Newton's on the cost expanded at its start (the prediction is
                # second order, every touched track's frozen block was refreshed before it), with
                # a Hessian frozen where every point and bias stayed within EXACT_M / EXACT_PX of
                # the step's start and end: the minimiser to well below the tolerances
                converged = True
                logger.debug("%s: L2 step exact (frozen model within its validity)", kind)
                break
            if last_step is not None and step_px > 0.0 and (quadratic or self._exact_on()):
                # a chord iteration contracts linearly: its remaining error is about
                # rho / (1 - rho) times its last step (rho: ratio of successive steps)
                rho = step_px / last_step
                ok = rho < 0.5 and rho / (1.0 - rho) * step_px <= self.tol_px
                if ok and not quadratic:
                    # robust: the points too (a ray at Huber's kink converges more slowly)
                    rho_m = step_m / max(last_step_m, 1e-300)
                    ok = rho_m < 0.5 and rho_m / (1.0 - rho_m) * step_m <= RATE_TOL_M
                if ok:
                    converged = True
                    logger.debug("%s: chord converged (rate %.2g)", kind, rho)
                    break
            last_step, last_step_m = step_px, step_m
            logger.debug("%s iteration %d: max step %.3g px, %.3g m, %d rows refreshed",
                         kind, it, step_px, step_m, refreshed)  # fmt: skip
            last = phase == len(phases) - 1
            if not last and (step_px <= PHASE_TOL_PX or in_phase >= PHASE_ITERATIONS):
                phase, in_phase, prev = phase + 1, 0, None
                self._set_phase(phases[phase], touched_a.tolist())
                continue
            if last and step_px <= self.tol_px:
                converged = True
                break
            if last and in_phase >= max_it:
                break
        self._mix = None
        self._fresh = None
        self._stationary = bool(quadratic and converged)
        rep = UpdateReport(kind, it, len(touched_a), len(blocks), converged, step_px, step_m,
                           time.perf_counter() - t_start, t_isam)  # fmt: skip
        self.history.append(rep)
        if not converged:  # (the CLI warns too; an API user would not see it otherwise)
            logger.warning(
                "AdjustmentSession.%s: not converged after %d iterations (last step %.3g px, "
                "%.3g m; tol %.3g px): the estimate is that of its last iteration. A larger budget: "
                "set session.max_iterations before the next update; the batch optimum: "
                "solvers.adjust.adjust on session.problem", kind, it, step_px, step_m, self.tol_px,
                extra={UNCONVERGED_NOTICE: True},
            )  # fmt: skip
        self.stages.append(
            StageReport(self.stage.loss, self.stage.threshold,
                        Termination.STEP_CONVERGED if converged else Termination.MAX_ITERATIONS,
                        it, float("nan"), float("nan"))
        )  # fmt: skip
        return rep

    def _set_phase(self, stage: RobustStage, touched: Sequence[int]) -> None:
        """Use ``stage`` on the factors of points ``touched`` (None when it is the final one)."""
        if stage == self.stage or not len(touched):
            self._mix = None
            return
        prob = self.problem
        t = np.asarray(sorted(set(int(j) for j in touched)), dtype=np.int64)
        rpc_mask = np.isin(prob.observations.point_index, t)
        gcp_mask = np.isin(prob.gcp.point_index, t) if prob.gcp is not None else np.zeros(0, bool)
        self._mix = (stage, rpc_mask, gcp_mask)

    # ------------------------------------------------------------------ structural changes
    def _with_problem(self, problem: RpcBlockProblem, points: F64, new_obs: int, new_points: int, *, cache: bool = True) -> None:  # fmt: skip
        """Swap in a grown problem; new rows/points get zero frozen blocks until relinearised
        (and, unless ``cache`` is False, their exact linearisation at the current estimate)."""
        grown = getattr(self, "_grown_index", None)
        old_names = self.problem.point_names
        old_dims, old_obs = self.problem.block_dims, self.problem.observations
        self.problem = problem
        self.points = points
        if grown is not None:
            index, base, added = grown
            names = problem.point_names
            n0 = len(base)
            if (
                base is old_names
                and len(index) == len(names) == n0 + len(added)
                and list(names[n0:]) == list(added)
            ):
                # the name index of the grown problem, as _grow extended it (not rebuilt)
                self._index, self._index_key = index, (id(names), len(names))
        self._grown_index = None
        rb = getattr(self, "_rows_b_cache", None)
        o = problem.observations
        if (
            rb is not None
            and new_obs
            and getattr(self, "_rows_b_key", None) == (id(old_obs), old_obs.size)
            and old_obs.size == o.size - new_obs
            and problem.block_dims == old_dims
        ):
            # the appended rows' bias indices only (the groups are unchanged)
            off = self._offsets()
            tail = off[o.group_index[-new_obs:]][:, None] + np.arange(rb.shape[1])[None, :]
            self._rows_b_cache = np.concatenate([rb, tail])
            self._rows_b_key = (id(o), o.size)
        self._r = self._r.grow(new_obs, 0)
        self._bk = _extend(self._bk, new_obs)
        self._hinv = _extend(self._hinv, new_points)
        self._h = _extend(self._h, new_points)
        self._exact_pt = _extend(self._exact_pt, new_points, False)
        self._frozen_p = _extend(self._frozen_p, new_points)
        if new_points:
            self._frozen_p[-new_points:] = points[-new_points:]
        k_all = problem.observations.size
        ks = np.arange(k_all - new_obs, k_all)
        if ks.size and cache:
            self._set_cache(ks)

    def _point_index(self) -> dict[str, int]:
        """Point name → index (cached; rebuilt when the point list changes)."""
        names = self.problem.point_names
        if getattr(self, "_index_key", None) != (id(names), len(names)):
            self._index = {n: j for j, n in enumerate(names)}
            self._index_key = (id(names), len(names))
        return self._index

    def _grow(
        self,
        point_names: Sequence[str],
        points_enu0: F64 | None,
        image_index: ArrayLike | None,
        obs_point_names: Sequence[str] | None,
        uv_px: ArrayLike | None,
        sigma_px: ArrayLike | None,
    ) -> tuple[list[int], _Grown]:
        prob = self.problem
        index = dict(self._point_index()) if point_names else self._point_index()
        n0 = prob.n_points
        new_names: list[str] = []
        added = []
        for q, n in enumerate(point_names):
            if n not in index:
                if points_enu0 is None or not np.isfinite(points_enu0[q]).all():
                    raise InvalidInputError(f"new point {n!r} needs initial coordinates")
                index[n] = n0 + len(new_names)
                new_names.append(n)
                added.append(points_enu0[q])
        pts = (
            np.concatenate([self.points, np.asarray(added).reshape(-1, 3)])
            if added
            else self.points
        )
        o = prob.observations
        n_new = 0
        if obs_point_names is not None and len(obs_point_names):
            ii = np.asarray(image_index, dtype=np.int64)
            unknown = [n for n in obs_point_names if n not in index]
            if unknown:
                raise InvalidInputError(f"observation of unknown point {unknown[0]!r}")
            pj = np.array([index[n] for n in obs_point_names], dtype=np.int64)
            uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
            sg = np.broadcast_to(np.asarray(sigma_px, dtype=float), (pj.size,))
            o = o.appended(ii, pj, uv, sg)
            n_new = pj.size
        touched = [index[n] for n in point_names]
        if obs_point_names is not None:
            touched += [index[n] for n in obs_point_names]
        # the grown problem's name index (installed by _with_problem)
        self._grown_index = (index, prob.point_names, new_names)
        return sorted(set(touched)), {
            "names": new_names,
            "points": pts,
            "new_points": np.asarray(added).reshape(-1, 3),
            "obs": o,
            "n_obs": n_new,
            "n_pts": len(added),
        }

    # ------------------------------------------------------------------ updates (atomic)
    def add_gcps(
        self,
        names: Sequence[str],
        points_enu: ArrayLike,
        sigma_xy_m: ArrayLike,
        sigma_h_m: ArrayLike,
        *,
        image_index: ArrayLike | None = None,
        obs_point_names: Sequence[str] | None = None,
        uv_px: ArrayLike | None = None,
        sigma_px: ArrayLike | float = 1.0,
    ) -> UpdateReport:
        """Add ground priors (surveyed ENU, sigmas: scalars or one per name) on new or existing
        points, with their image observations. A new point starts at its surveyed coordinates
        (as in the batch problem), then at its rays' intersection.

        Atomic: an update that raises (bad input, or :class:`~blockgraph.errors.UnderconstrainedError`
        when iSAM2 cannot factor the changed block) leaves the session as it was."""
        names = _point_names_arg("add_gcps", names, "names")
        n = len(names)
        if not n:
            raise InvalidInputError("add_gcps: no GCP names given")
        for arg, v in (("sigma_xy_m", sigma_xy_m), ("sigma_h_m", sigma_h_m)):
            a = _float_arg("add_gcps", arg, v, "a positive number (m) or one per name")
            if a.ndim > 1 or (a.ndim == 1 and a.size not in (1, n)):
                raise InvalidInputError(f"add_gcps: {arg} must be a scalar or one value per name ({n}), got shape {a.shape}")  # fmt: skip
            if not (np.isfinite(a).all() and (a > 0).all()):
                raise InvalidInputError(f"add_gcps: {arg} must be positive and finite, got {a.tolist()}")  # fmt: skip
            if a.ndim == 0 or a.size == 1:
                check_sigmas(a, "m", f"add_gcps: {arg}")
            else:
                for q in range(n):
                    check_sigmas(a[q], "m", f"add_gcps: {arg}[{q}] ({names[q]!r})")
        if len(set(names)) != n:
            dup = sorted({x for x in names if list(names).count(x) > 1})
            raise InvalidInputError(f"add_gcps: names given twice: {dup[:5]}")
        xyz = _float_arg("add_gcps", "points_enu", points_enu, f"({n}, 3) ENU coordinates (m)")
        if xyz.shape == (3,) and n == 1:
            xyz = xyz.reshape(1, 3)
        if xyz.shape != (n, 3):
            raise InvalidInputError(
                f"add_gcps: points_enu must have shape ({n}, 3) (one ENU row per name, metres in the "
                f"session's frame), got shape {xyz.shape}"
            )
        if not np.isfinite(xyz).all():
            raise InvalidInputError("add_gcps: points_enu must be finite")
        rows = None
        if obs_point_names is not None or image_index is not None or uv_px is not None:
            rows = self._new_rows("add_gcps", image_index, obs_point_names, uv_px, sigma_px)
            image_index, obs_point_names, uv_px, sigma_px = rows
            self._check_marks_near("add_gcps", rows, dict(zip(names, xyz, strict=True)))
        index = self._point_index()
        marked = set(rows[1]) if rows is not None else set()
        unseen = [nm for nm in names if nm not in index and nm not in marked]
        if unseen:
            # (before: an IndexError inside the L2 step, or a dangling prior the robust runs kept)
            raise InvalidInputError(
                f"add_gcps: {unseen[:5]} are neither points of the session nor given image marks "
                "(image_index / obs_point_names / uv_px): a GCP controls the block through its marks"
            )
        self._check_survey_near("add_gcps", names, xyz, sigma_xy_m, sigma_h_m)
        return self._atomic(lambda: self._add_gcps_op(
            names, xyz, sigma_xy_m, sigma_h_m, image_index=image_index,
            obs_point_names=obs_point_names, uv_px=uv_px, sigma_px=sigma_px))  # fmt: skip

    def _new_rows(self, op: str, image_index: Any, point_names: Any, uv_px: Any, sigma_px: Any) -> tuple[I64, list[str], F64, F64]:  # fmt: skip
        """New observation rows checked and normalised: image indices (image names accepted),
        point names, ``uv_px (M, 2)`` (col, row: 0-based pixel centres), ``sigma_px (M,)``."""
        if image_index is None or point_names is None or uv_px is None:
            raise InvalidInputError(f"{op}: image observations need image_index, the point names and uv_px together")  # fmt: skip
        if isinstance(point_names, str):
            raise InvalidInputError(f"{op}: the observations' point names must be a sequence of names, got the string {point_names!r}")  # fmt: skip
        pn = _point_names_arg(op, point_names, "the observations' point names")
        m = len(pn)
        names = [im.name for im in self.problem.observations.images]
        # (one image name or index for one observation; before: 0 was "'int' object is not iterable")
        # (a scalar is a str or an integer; anything else iterable, a generator too, is a list)
        scalar = isinstance(image_index, (str, int, np.integer)) or (isinstance(image_index, np.ndarray) and image_index.ndim == 0)  # fmt: skip
        try:
            raw = [image_index] if scalar else list(image_index)
        except TypeError:
            raise InvalidInputError(f"{op}: image_index must be image names or indices (one per observation), got {type(image_index).__name__}") from None  # fmt: skip
        if len(raw) != m:
            raise InvalidInputError(f"{op}: {len(raw)} image indices for {m} observations")
        ii = np.zeros(m, dtype=np.int64)
        for q, v in enumerate(raw):
            if isinstance(v, str):
                if v not in names:
                    raise InvalidInputError(f"{op}: observation {q}: image {v!r} is not in the session{closest_key_hint(v, names)}")  # fmt: skip
                ii[q] = names.index(v)
            elif isinstance(v, (int, np.integer)) and 0 <= int(v) < len(names):
                ii[q] = int(v)
            else:
                raise InvalidInputError(f"{op}: observation {q}: image_index must be an image name or an index in [0, {len(names)}), got {v!r}")  # fmt: skip
        uv = _float_arg(op, "uv_px", uv_px, f"({m}, 2) image coordinates (col, row, px)")
        if uv.shape != (m, 2):
            raise InvalidInputError(f"{op}: uv_px must have shape ({m}, 2) (col, row per observation), got shape {uv.shape}")  # fmt: skip
        if not np.isfinite(uv).all():
            raise InvalidInputError(f"{op}: uv_px must be finite")
        sg = _float_arg(op, "sigma_px", sigma_px, "a positive number (px) or one per observation")
        if sg.ndim > 1 or (sg.ndim == 1 and sg.size != m):
            raise InvalidInputError(f"{op}: sigma_px must be a scalar or one value per observation ({m}), got shape {sg.shape}")  # fmt: skip
        sg = np.broadcast_to(sg, (m,)).copy()
        if not (np.isfinite(sg).all() and (sg > 0).all()):
            raise InvalidInputError(f"{op}: sigma_px must be positive and finite")
        # (before: 1e-300 "converged" with the new point NaN)
        check_sigmas(sg, "px", lambda q: f"{op}: sigma_px of observation {q} ({pn[q]!r} in {names[int(ii[q])]!r})")  # fmt: skip
        return ii, pn, uv, sg

    def _check_marks_near(self, op: str, rows: tuple[I64, list[str], F64, F64], surveyed: dict[str, F64]) -> None:  # fmt: skip
        """Refuse new marks more than ``IMPOSSIBLE_PX`` from their point (its survey for a new GCP,
        else its current estimate) through the session's biases: the point is in another frame
        (lon/lat given as ENU), col/row swapped or the image is wrong — no robust loss can be
        expected to sort that out, and the session would be moved far from its solution."""
        ii, pn, uv, sg = rows
        index = self._point_index()
        pos: list[F64 | None] = []
        for nm in pn:
            if nm in surveyed:
                pos.append(surveyed[nm])
            elif nm in index:
                pos.append(self.points[index[nm]])
            else:
                pos.append(None)
        o = self.problem.observations
        # (a mark far outside its image's RPC box is refused by RpcBlockProblem.extended, with
        # its own words)
        far = np.zeros(len(pn), dtype=bool)
        for i in np.unique(ii).tolist():
            sel = np.flatnonzero(ii == i)
            far[sel] = o.images[i].model.far_outside_box(uv[sel, 0], uv[sel, 1])
        known = [q for q, x in enumerate(pos) if x is not None and not far[q]]
        if not known:
            return
        ks = np.asarray(known, dtype=np.int64)
        sub = RpcReprojection(o.frame, o.images, o.groups, ii[ks], np.arange(ks.size), uv[ks], sg[ks])  # fmt: skip
        pred = sub.predict(np.array([pos[q] for q in known], dtype=float), self._thetas(self.theta), jacobians=False)  # fmt: skip
        off = np.where(pred.valid, np.hypot(*(pred.predicted_px - uv[ks]).T), np.inf)
        bad = np.flatnonzero(~(off <= IMPOSSIBLE_PX))
        if not bad.size:
            return
        q = int(ks[bad[0]])
        img = o.images[int(ii[q])].name
        what = "its surveyed position" if pn[q] in surveyed else "its current estimate"
        dist = (
            f"{off[bad[0]]:.0f} px from"
            if np.isfinite(off[bad[0]])
            else "outside the RPC domain of"
        )
        detail = (
            f"the observation of {pn[q]!r} in {img!r} (col {uv[q, 0]:.1f}, row {uv[q, 1]:.1f}) lies "
            f"{dist} {what} through the adjusted biases ({bad.size} such observation(s); a session "
            f"follows at most {IMPOSSIBLE_PX:.0f} px)"
        )
        raise ImplausibleObservationError(
            f"{op}: observation {q}: {detail}: points_enu are ENU metres in the session's frame "
            "(not lon/lat: LocalFrame.enu_from_geodetic), uv_px is (col, row), or the image is wrong",
            detail=detail,
            rows=ks[bad].tolist(),
        )

    def _check_survey_near(self, op: str, names: Sequence[str], xyz: F64, sigma_xy_m: ArrayLike, sigma_h_m: ArrayLike) -> None:  # fmt: skip
        """Refuse a survey of a point the session holds that lies further than
        ``IMPOSSIBLE_SURVEY_SIGMAS`` of its sigmas and ``IMPOSSIBLE_SURVEY_M`` from the point's
        current estimate (marks given with it are checked by :meth:`_check_marks_near`; without
        marks, lon/lat given as ENU moved a session's biases by 6681 px — review 9)."""
        index = self._point_index()
        sxy = np.broadcast_to(np.asarray(sigma_xy_m, dtype=float), (len(names),))
        sh = np.broadcast_to(np.asarray(sigma_h_m, dtype=float), (len(names),))
        for q, nm in enumerate(names):
            j = index.get(nm)
            if j is None:
                continue
            d = xyz[q] - self.points[j]
            dist = float(np.linalg.norm(d))
            norm = float(np.hypot(np.hypot(d[0], d[1]) / sxy[q], d[2] / sh[q]))
            if dist > IMPOSSIBLE_SURVEY_M and norm > IMPOSSIBLE_SURVEY_SIGMAS:
                detail = (
                    f"the survey of {nm!r} lies {dist:.4g} m from where the session puts the point "
                    f"({norm:.3g} of its sigmas)"
                )
                raise ImplausibleObservationError(
                    f"{op}: {detail}: points_enu are ENU metres in the session's frame (not lon/lat: "
                    "LocalFrame.enu_from_geodetic), or the point name is wrong",
                    detail=detail,
                    rows=[],
                )

    def add_observations(
        self,
        image_index: ArrayLike,
        point_names: Sequence[str],
        uv_px: ArrayLike,
        sigma_px: ArrayLike | float = 1.0,
        *,
        new_points_enu0: dict[str, ArrayLike] | None = None,
    ) -> UpdateReport:
        """Add image observations of existing points, or of new tie points (give their start).
        Atomic, as :meth:`add_gcps`."""
        rows = self._new_rows("add_observations", image_index, point_names, uv_px, sigma_px)
        if new_points_enu0 is not None and not isinstance(new_points_enu0, Mapping):
            raise InvalidInputError(f"add_observations: new_points_enu0 must map new point names to their ENU starts (3,), got {type(new_points_enu0).__name__}")  # fmt: skip
        starts: dict[str, F64] = {}
        for nm, x in (new_points_enu0 or {}).items():
            a = _float_arg(
                "add_observations", f"new_points_enu0[{nm!r}]", x, "a finite ENU point (3,)"
            )
            if a.shape != (3,) or not np.isfinite(a).all():
                raise InvalidInputError(f"add_observations: new_points_enu0[{nm!r}] must be a finite ENU point (3,), got {a.tolist()}")  # fmt: skip
            starts[str(nm)] = a
        known = self._point_index()
        missing = sorted({n for n in rows[1] if n not in known and n not in starts})
        if missing:
            raise InvalidInputError(
                f"add_observations: new tie point(s) {missing[:5]} need a start in new_points_enu0 "
                "(ENU metres, e.g. the intersection of their rays)"
            )
        rays = Counter(rows[1])
        one_ray = [nm for nm, c in rays.items() if nm not in known and c < 2]
        if one_ray:
            # (a batch run drops such points; before, the session took one and every result()
            # after it raised "point 608 is not determined")
            raise InvalidInputError(
                f"add_observations: new tie point(s) {one_ray[:5]} have one observation: a tie point "
                "needs at least two rays (marks in two images)"
            )
        # (a new tie point's start may be rough: only the marks of points the session holds)
        self._check_marks_near("add_observations", rows, {})
        image_index, point_names, uv_px, sigma_px = rows
        return self._atomic(lambda: self._add_observations_op(
            image_index, point_names, uv_px, sigma_px, new_points_enu0=starts))  # fmt: skip

    def remove_gcps(self, names: Sequence[str], *, keep_observations: bool = False) -> UpdateReport:
        """Remove the ground priors of ``names``; their points and observations leave the solve too
        (they become check points, as in a batch run without them) unless ``keep_observations``
        (then they stay as tie points). Atomic, as :meth:`add_gcps`: removing the control a
        block needs raises :class:`~blockgraph.errors.UnderconstrainedError` naming the free
        parameters, the session unchanged."""
        names = _point_names_arg("remove_gcps", names, "names")
        if not isinstance(keep_observations, (bool, np.bool_)):
            raise InvalidInputError(f"remove_gcps: keep_observations must be True or False, got {keep_observations!r}")  # fmt: skip
        if not len(names):
            raise InvalidInputError("remove_gcps: no GCP names given")
        if len(set(names)) != len(names):
            dup = sorted({x for x in names if list(names).count(x) > 1})
            raise InvalidInputError(f"remove_gcps: names given twice: {dup[:5]}")
        prob = self.problem
        have = (
            {prob.point_names[j] for j in prob.gcp.point_index} if prob.gcp is not None else set()
        )
        missing = [n for n in names if n not in have]
        if missing:  # (checked here: a failure inside the update costs a rebuild of the session)
            known = set(self._point_index())
            what = [
                f"{n!r} ({'not a GCP' if n in known else 'unknown point'})" for n in missing[:5]
            ]
            raise InvalidInputError(f"remove_gcps: {', '.join(what)}")
        self._check_removable(names, keep_observations)
        return self._atomic(lambda: self._remove_gcps_op(names, keep_observations=keep_observations))  # fmt: skip

    def _check_removable(self, names: Sequence[str], keep_observations: bool) -> None:
        """Refuse a removal whose rest cannot be solved, before anything changes: images left
        without any observation (their points were all these GCPs) whose bias has no prior, no
        observation left at all, or (``keep_observations``) a GCP left a tie point of one ray.
        (Before: removing every GCP of a GCP-only block was an IndexError deep in the update, and
        one kept with a single ray "converged", then every ``result()`` raised.)"""
        prob = self.problem
        o = prob.observations
        index = self._point_index()
        pj = np.array([index[n] for n in names], dtype=np.int64)
        shown = ", ".join(repr(n) for n in names[:5]) + (" ..." if len(names) > 5 else "")
        if keep_observations:
            rays = np.bincount(o.point_index, minlength=prob.n_points)[pj]
            few = np.flatnonzero(rays < 2).tolist()
            lone = [f"{names[q]!r} ({int(rays[q])} ray{'' if rays[q] == 1 else 's'})" for q in few]
            if lone:
                raise UnderconstrainedError(
                    f"remove_gcps: kept as tie points (keep_observations=True), {', '.join(lone[:5])} "
                    "would not be determined: a tie point needs rays in two images. Remove them with "
                    "their observations (keep_observations=False)",
                    free=[f"{names[q]}.{c}" for q in few for c in "ENU"],
                )  # fmt: skip
            return
        left = ~np.isin(o.point_index, pj)
        group_of = np.array([im.group for im in o.images], dtype=np.int64)
        n_left = np.bincount(group_of[o.image_index[left]], minlength=len(prob.groups))
        priors = set(prob.bias_prior.groups) if prob.bias_prior is not None else set()
        empty = [g for g in np.flatnonzero(n_left == 0).tolist() if g not in priors]
        if empty:
            off = self._offsets()
            free = [n for g in empty for n in prob.param_names[off[g] : off[g + 1]]]
            imgs = [im.name for im in o.images if im.group in empty]
            raise UnderconstrainedError(
                f"remove_gcps: removing {shown} with their observations leaves image(s) "
                f"{', '.join(repr(i) for i in imgs[:8])} without any observation, so nothing "
                f"determines the bias parameters {', '.join(free[:8])}{' ...' if len(free) > 8 else ''}: "
                "keep some of these GCPs, add GCPs or tie points first, or give weak bias priors "
                "(SolverOptions.bias_prior_sigma_px; `blockgraph adjust satellite --bias-prior-sigma`)",
                free=free,
            )  # fmt: skip
        if not left.any():
            raise InvalidInputError(
                f"remove_gcps: removing {shown} with their observations leaves the session without "
                "any image observation: nothing is left to adjust"
            )

    def _atomic(self, op: Any) -> UpdateReport:
        """Run the update ``op``; if it raises, restore the session's problem and solution and
        rebuild its frozen model and iSAM2 there (the update may have changed both in part)."""
        saved = (self.problem, self.theta.copy(), self.points.copy(), list(self.stages),
                 list(self.history), self._stationary, self.max_iterations)  # fmt: skip
        try:
            return cast(UpdateReport, op())
        except Exception:
            (self.problem, self.theta, self.points, self.stages, self.history, stationary,
             self.max_iterations) = saved  # fmt: skip
            for cache in ("_index_key", "_rows_b_key", "_layout_of", "_lin_last"):
                setattr(self, cache, None)
            self._grown_index = None
            self._mix = self._fresh = None
            self._curv_floor = CURV_FLOOR
            self._rebuild()  # the model at the restored solution (built there before: it factors)
            self._stationary = stationary
            raise

    def _add_gcps_op(
        self,
        names: Sequence[str],
        points_enu: ArrayLike,
        sigma_xy_m: ArrayLike,
        sigma_h_m: ArrayLike,
        *,
        image_index: ArrayLike | None = None,
        obs_point_names: Sequence[str] | None = None,
        uv_px: ArrayLike | None = None,
        sigma_px: ArrayLike | float = 1.0,
    ) -> UpdateReport:
        """:meth:`add_gcps` (not atomic by itself)."""
        t0 = time.perf_counter()
        xyz = np.asarray(points_enu, dtype=float).reshape(-1, 3)
        if len(names) != xyz.shape[0]:
            raise InvalidInputError("add_gcps: one surveyed point per name")
        prob = self.problem
        if prob.gcp is not None:
            have = {prob.point_names[j] for j in prob.gcp.point_index}
            dup = [n for n in names if n in have]
            if dup:
                raise InvalidInputError(f"add_gcps: {dup} already have a ground prior")
        touched, g = self._grow(names, xyz, image_index, obs_point_names, uv_px, sigma_px)
        index = self._point_index()
        n0 = prob.n_points
        index = {**{n: index[n] for n in names if n in index},
                 **{n: n0 + q for q, n in enumerate(g["names"])}}  # fmt: skip
        # (GroundPrior converts its sigmas with the same np.asarray(..., dtype=float))
        new = GroundPrior(np.array([index[n] for n in names]), xyz,
                          np.asarray(sigma_xy_m, dtype=float), np.asarray(sigma_h_m, dtype=float))  # fmt: skip
        gcp = new if prob.gcp is None or not prob.gcp.size else GroundPrior(
            np.concatenate([prob.gcp.point_index, new.point_index]),
            np.concatenate([prob.gcp.points_enu, new.points_enu]),
            np.concatenate([prob.gcp.sigma_xy_m, new.sigma_xy_m]),
            np.concatenate([prob.gcp.sigma_h_m, new.sigma_h_m]),
        )  # fmt: skip
        n_old_gcp = 0 if prob.gcp is None else prob.gcp.size
        newprob = prob.extended(g["obs"], g["names"], g["new_points"], gcp)
        self._with_problem(newprob, g["points"], g["n_obs"], g["n_pts"], cache=False)
        self._r = self._r.grow(0, gcp.size - n_old_gcp)
        # a new point starts at the intersection of its rays (through the current biases), as a
        # batch run's schedule effectively does: Tukey then judges the survey against the images
        # (a blundered GCP's prior is rejected, not its rays)
        fresh = [index[n] for n in names if index[n] >= n0]
        self._intersect(fresh)
        k_all = newprob.observations.size
        ks = np.arange(k_all - g["n_obs"], k_all)
        if ks.size:  # the new rows' cached linearisation, at the intersected start
            self._set_cache(ks)
        return self._iterate(touched, "add_gcps", t0, new_rows=ks,
                             new_q=np.arange(n_old_gcp, gcp.size))  # fmt: skip

    def _intersect(self, pts: Sequence[int], iterations: int = 8) -> None:
        """Least-squares forward intersection (Gauss-Newton, biases fixed) of points ``pts`` with
        >= 2 rays, all at once (a point whose rays leave an RPC's domain keeps its last estimate)."""
        o = self.problem.observations
        want = np.asarray(sorted(set(int(j) for j in pts)), dtype=np.int64)
        if not want.size:
            return
        n_rays = np.bincount(o.point_index, minlength=self.problem.n_points)[want]
        want = want[n_rays >= 2]
        if not want.size:
            return
        ks = np.flatnonzero(np.isin(o.point_index, want))
        local = np.searchsorted(want, o.point_index[ks])
        sub = RpcReprojection(o.frame, o.images, o.groups, o.image_index[ks], local,
                              o.uv_px[ks], o.sigma_px[ks])  # fmt: skip
        x = self.points[want].copy()
        active = np.ones(want.size, dtype=bool)
        thetas = self._thetas(self.theta)
        n = want.size
        for _ in range(iterations):
            f = sub.linearize(x, thetas)[0]
            jp = f.jac_point
            assert jp is not None  # an RPC family always has its point Jacobian
            if f.valid is not None and not f.valid.all():
                bad = np.zeros(n, dtype=bool)
                bad[local[~f.valid]] = True
                active &= ~bad
            h = np.einsum("kma,kmb->kab", jp, jp).reshape(-1, 9)
            g = np.einsum("kma,km->ka", jp, f.residual)
            hs = np.stack([np.bincount(local, h[:, c], n) for c in range(9)], 1).reshape(n, 3, 3)
            gs = np.stack([np.bincount(local, g[:, c], n) for c in range(3)], 1)
            ok = active & (np.abs(np.linalg.det(hs)) > 0.0)
            if not ok.any():
                break
            dx = np.zeros((n, 3))
            dx[ok] = -np.linalg.solve(hs[ok], gs[ok][..., None])[..., 0]
            x = x + dx
            if np.max(np.abs(dx)) < 1e-6:
                break
        done = np.isfinite(x).all(axis=1)
        self.points[want[done]] = x[done]

    def _add_observations_op(
        self,
        image_index: ArrayLike,
        point_names: Sequence[str],
        uv_px: ArrayLike,
        sigma_px: ArrayLike | float = 1.0,
        *,
        new_points_enu0: Mapping[str, ArrayLike] | None = None,
    ) -> UpdateReport:
        """:meth:`add_observations` (not atomic by itself)."""
        t0 = time.perf_counter()
        known = set(self.problem.point_names)
        new_names = list(dict.fromkeys(n for n in point_names if n not in known))
        start = (
            np.array([np.asarray(new_points_enu0[n], dtype=float) for n in new_names]).reshape(
                -1, 3
            )
            if new_names and new_points_enu0 is not None
            else None
        )
        if new_names and start is None:
            raise InvalidInputError(f"new tie points {new_names[:5]} need new_points_enu0")
        touched, g = self._grow(new_names, start, image_index, point_names, uv_px, sigma_px)
        newprob = self.problem.extended(g["obs"], g["names"], g["new_points"], self.problem.gcp)
        self._with_problem(newprob, g["points"], g["n_obs"], g["n_pts"])
        k_all = newprob.observations.size
        return self._iterate(touched, "add_observations", t0,
                             new_rows=np.arange(k_all - g["n_obs"], k_all),
                             new_q=np.zeros(0, np.int64))  # fmt: skip

    def _remove_gcps_op(
        self, names: Sequence[str], *, keep_observations: bool = False
    ) -> UpdateReport:
        """:meth:`remove_gcps` (not atomic by itself)."""
        t0 = time.perf_counter()
        prob = self.problem
        index = {n: j for j, n in enumerate(prob.point_names)}
        missing = [n for n in names if n not in index]
        if missing or prob.gcp is None:
            raise InvalidInputError(f"remove_gcps: unknown GCPs {missing or list(names)}")
        pj = np.array([index[n] for n in names])
        keep_q = ~np.isin(prob.gcp.point_index, pj)
        if int((~keep_q).sum()) != pj.size:
            raise InvalidInputError("remove_gcps: some points have no ground prior")
        # take the tracks' old contributions out of the frozen model
        o = prob.observations
        ks = np.flatnonzero(np.isin(o.point_index, pj))
        self._add_model(-self._schur_rows(ks, np.flatnonzero(~keep_q))[0])
        gcp = prob.gcp.subset(keep_q)
        self._r = self._r.take(slice(None), keep_q)
        if keep_observations:
            self.problem = prob.replace(gcp=gcp if gcp.size else None)
            # re-add the tracks without their priors (relinearised by the update)
            new, pp, lp, h, hinv = self._schur_rows(ks, np.zeros(0, np.int64))
            self._h[pp], self._hinv[pp] = h, hinv
            self._frozen_p[pp] = np.inf  # pieces of an earlier linearisation: never "exact"
            self._bk[ks] = -np.matmul(hinv[lp], self._r.e[ks].transpose(0, 2, 1))
            self._add_model(new)
            return self._iterate(pj.tolist(), "remove_gcps", t0)
        keep_p = np.ones(prob.n_points, dtype=bool)
        keep_p[pj] = False
        remap = np.cumsum(keep_p) - 1
        keep_k = keep_p[o.point_index]
        obs = RpcReprojection(o.frame, o.images, o.groups, o.image_index[keep_k],
                              remap[o.point_index[keep_k]], o.uv_px[keep_k], o.sigma_px[keep_k])  # fmt: skip
        if gcp.size:
            gcp = GroundPrior(remap[gcp.point_index], gcp.points_enu, gcp.sigma_xy_m, gcp.sigma_h_m)
        self.problem = prob.replace(
            observations=obs,
            point_names=tuple(n for n, k in zip(prob.point_names, keep_p, strict=True) if k),
            points_enu0=prob.points_enu0[keep_p],
            gcp=gcp if gcp.size else None,
        )
        self.points = self.points[keep_p]
        self._r = self._r.take(keep_k, slice(None))
        self._bk = self._bk[keep_k]
        for name in ("_c_cr", "_c_jr", "_c_hr", "_c_ok", "_c_p"):
            setattr(self, name, getattr(self, name)[keep_k])
        self._hinv, self._h, self._exact_pt, self._frozen_p = (
            self._hinv[keep_p],
            self._h[keep_p],
            self._exact_pt[keep_p],
            self._frozen_p[keep_p],
        )
        return self._iterate([], "remove_gcps", t0)

    # ------------------------------------------------------------------ results and persistence
    def result(self, *, covariance: bool = True) -> AdjustmentResult:
        """The full typed result at the current solution (residuals, weights, outliers, sigmas)."""
        t0 = time.perf_counter()
        opts = replace(self.options, compute_covariance=covariance, bias_prior_sigma_px=None)
        obj = RpcObjective(self.problem, self.stage, opts.backend)
        state = BlockState(self.theta.copy(), self.points.copy())
        neq = obj.linearize(state) if covariance else None
        # the residuals once (before: evaluated for the cost, then again for the result)
        fams = obj.last[1] if obj.last is not None else obj.families(state, jacobians=False)
        if not covariance:
            obj.last = None
        stages = list(self.stages)
        if stages and not np.isfinite(stages[-1].final_cost):
            # an update's stage: the final loss's cost at the session's solution (report.json
            # final_cost; the updates do not track it while they iterate)
            cost = neq.cost if neq is not None else obj.weights_and_cost(fams)[1]
            stages[-1] = replace(stages[-1], final_cost=float(cost))
        return assemble_result(self.problem, opts, obj, state, neq, stages, t0, 0.0, 0.0, families=fams)  # type: ignore[arg-type]  # fmt: skip

    def state_dict(self) -> dict[str, Any]:
        return {
            "format": _FORMAT,
            "problem": self.problem,
            "options": self.options,
            "theta": self.theta,
            "points_enu": self.points,
            "stages": self.stages,
            "history": self.history,
            "tolerances": (self.tol_px, self.tol_m, self.max_iterations),
        }

    def save(self, path: str | Path) -> Path:
        """Pickle the session (problem, options, solution, history); iSAM2 is rebuilt on open."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        with tmp.open("wb") as fh:
            pickle.dump(self.state_dict(), fh, protocol=pickle.HIGHEST_PROTOCOL)
        tmp.replace(p)
        return p

    @classmethod
    def open(cls, path: str | Path) -> AdjustmentSession:
        """Reopen a saved session (only open files you wrote: this unpickles)."""
        d = _load_state(path)
        tol_px, tol_m, max_it = d["tolerances"]
        s = cls(d["problem"], d["options"], d["theta"], d["points_enu"], d["stages"], polish=False,
                tol_px=tol_px, tol_m=tol_m, max_iterations=max_it)  # fmt: skip
        s.history = list(d["history"])
        return s


def _point_names_arg(op: str, value: Any, arg: str) -> list[str]:
    """``value`` as a list of point names, or an :class:`~blockgraph.errors.InvalidInputError`
    naming ``op``'s argument ``arg`` (before: None or a generator was "object of type ... has no
    len()"). Any iterable of strings is taken (a list, a tuple, a numpy array, a generator)."""
    if isinstance(value, (str, bytes)):
        raise InvalidInputError(f"{op}: {arg} must be a sequence of point names, got the string {value!r}")  # fmt: skip
    try:
        out = list(value)
    except TypeError:
        raise InvalidInputError(f"{op}: {arg} must be a sequence of point names (strings), got {value!r}") from None  # fmt: skip
    for q, v in enumerate(out):
        if not isinstance(v, str):
            raise InvalidInputError(f"{op}: {arg}[{q}] must be a point name (a string), got {v!r}")
    return [str(v) for v in out]


def _float_arg(op: str, arg: str, value: Any, expected: str) -> F64:
    """``value`` as a float array, or an :class:`~blockgraph.errors.InvalidInputError` naming
    ``op``'s argument ``arg`` and what is ``expected`` (before: numpy's "could not convert string
    to float")."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{op}: {arg} must be {expected}, got {value!r}") from None


def _check_session_args(where: str, problem: Any, options: Any) -> None:
    """The types a session takes, named (before: a SatelliteBlock gave AttributeError 'gcp', the
    README's SatelliteOptions a TypeError on 'compute_covariance')."""
    if not isinstance(problem, RpcBlockProblem):
        hint = ": build it with block.problem(gcp_ids=...)" if hasattr(problem, "problem") else ""
        raise InvalidInputError(f"{where}(problem=...): expected an RpcBlockProblem, got {type(problem).__name__}{hint}")  # fmt: skip
    if options is not None and not isinstance(options, SolverOptions):
        hint = (
            ": a SatelliteOptions gives its solver options with .solver_options()"
            if hasattr(options, "solver_options")
            else ""
        )
        raise InvalidInputError(f"{where}(options=...): expected a SolverOptions, got {type(options).__name__}{hint}")  # fmt: skip


def save_session(adjustment_or_session: Any, out_dir: str | Path, **extra: Any) -> Path:
    """Write ``out_dir/session.pkl`` so ``blockgraph update out_dir ...`` can continue from it.

    Accepts an :class:`AdjustmentSession` or a satellite adjustment (anything with ``block``,
    ``options``, ``info`` and ``result``, i.e. :class:`blockgraph.analysis.satellite.SatelliteAdjustment`);
    for the latter the block, its options and the batch timing are stored beside the session.
    """
    obj = adjustment_or_session
    out = Path(out_dir)
    if isinstance(obj, AdjustmentSession):
        session, context = obj, dict(extra)
        missing = [k for k in ("block", "satellite_options", "info") if k not in context]
        if missing:
            # (before: blockgraph update on such a folder died with KeyError: 'block')
            logger.warning(
                "save_session: a bare session without %s: `AdjustmentSession.open` reopens it, but "
                "`blockgraph update %s` needs the folder of `blockgraph adjust satellite` (or "
                "save_session(satellite_adjustment, out_dir))", ", ".join(missing), out
            )  # fmt: skip
    else:
        opts = obj.options
        problem, _info = obj.block.problem(
            opts.bias, opts.scope, gcp_ids=opts.gcp_ids,
            default_sigma_xy_m=opts.gcp_sigma_xy_m, default_sigma_h_m=opts.gcp_sigma_h_m,
        )  # fmt: skip
        session = AdjustmentSession.from_result(problem, opts.solver_options(), obj.result)
        context = {"block": obj.block, "satellite_options": opts, "info": obj.info,
                   "batch_timing": dict(obj.timing)} | extra  # fmt: skip
    d = session.state_dict() | {"context": context}
    out.mkdir(parents=True, exist_ok=True)
    p = out / SESSION_FILE
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("wb") as fh:
        pickle.dump(d, fh, protocol=pickle.HIGHEST_PROTOCOL)
    tmp.replace(p)
    return p


def _load_state(path: str | Path) -> dict[str, Any]:
    """The state dict of a session file, or an :class:`InvalidInputError` naming the file (missing,
    damaged, another format or a field missing)."""
    from blockgraph.io.outputs import load_pickle

    remedy = "re-run `blockgraph adjust satellite ... --out DIR` to write a new session"
    d = load_pickle(path, f"a blockgraph satellite session ({_FORMAT})", remedy)
    if not isinstance(d, dict) or d.get("format") != _FORMAT:
        fmt = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise InvalidInputError(f"{path}: not a blockgraph satellite session file ({_FORMAT}; found {fmt!r}); {remedy}")  # fmt: skip
    missing = [k for k in ("problem", "options", "theta", "points_enu", "stages", "history", "tolerances") if k not in d]  # fmt: skip
    if missing:
        raise InvalidInputError(f"{path}: session file without {', '.join(missing)}; {remedy}")
    return cast(dict[str, Any], d)


def open_session(out_dir: str | Path) -> tuple[AdjustmentSession, dict[str, Any]]:
    """The session saved by :func:`save_session` in ``out_dir`` and its context."""
    p = Path(out_dir) / SESSION_FILE
    if not p.is_file():
        raise InvalidInputError(
            f"{out_dir}: no {SESSION_FILE} (run `blockgraph adjust satellite --out` first)"
        )
    d = _load_state(p)
    tol_px, tol_m, max_it = d["tolerances"]
    s = AdjustmentSession(d["problem"], d["options"], d["theta"], d["points_enu"], d["stages"], polish=False,
                          tol_px=tol_px, tol_m=tol_m, max_iterations=max_it)  # fmt: skip
    s.history = list(d["history"])
    return s, dict(d.get("context", {}))


# ---------------------------------------------------------------------------- UAV frame blocks


from blockgraph.solvers.frame_session import FrameSession  # noqa: E402  (re-exported)

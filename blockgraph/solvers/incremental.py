"""Incremental re-adjustment of an RPC block with ``gtsam.ISAM2`` (issue 6): an adjustment session.

Solve once (:func:`blockgraph.solvers.adjust.adjust`, the batch L2 → Huber → Tukey schedule), then
:meth:`AdjustmentSession.add_gcps` / :meth:`~AdjustmentSession.add_observations` /
:meth:`~AdjustmentSession.remove_gcps` move the solution to the optimum of the changed problem
without re-solving; :meth:`~AdjustmentSession.result` gives a full
:class:`~blockgraph.solvers.result.AdjustmentResult` after every update;
:meth:`~AdjustmentSession.save` / :meth:`AdjustmentSession.open` keep everything on disk.

Design (no Python callback ever runs inside GTSAM — see DEVELOPERS.md on the ``Values`` copy):

* Ground points are eliminated in numpy (Schur, as the batch solver). iSAM2 holds only the
  **reduced camera system** over the bias keys ``b<g>`` as ``LinearContainerFactor``-wrapped
  ``HessianFactor``\\ s: one per bias block and one per coupled block pair, built from every
  track's Schur complement at the batch optimum.
* The Hessian is the robust cost's Gauss–Newton Hessian, not the IRLS one: per factor
  ``Jᵀ M J`` with ``M = w (I - r̂r̂ᵀ) + max(ρ''(s), ε) r̂r̂ᵀ`` (``w = ρ'(s)/s``), so the change of
  the robust weights with the residual is part of the model (with IRLS weights one step from the
  old optimum under-shoots by ~20 % for Tukey).
* An update re-linearises the tracks it touches — the points of the new/removed GCPs and
  observations — in numpy and adds the change of their Schur complements to iSAM2 (only those
  bias blocks are touched). Then it iterates a frozen-Hessian Newton (chord) method towards the
  stationary point of the robust cost: every iteration takes the exact robust gradient of every
  factor (RPC rows predicted from their cached Jacobians, re-evaluated exactly where the estimate
  moved more than ``RELIN_M`` / ``RELIN_PX``; every robust weight recomputed), hands its reduced
  form to iSAM2 as one linear-term factor (replaced with ``removeFactorIndices``), reads the
  biases with ``calculateBestEstimate`` and back-substitutes all points with fresh per-point
  Newton blocks. The new factors follow the batch schedule's intermediate robust stages (Huber)
  before the final loss, so a new GCP lands in the basin a batch run finds (a blundered survey is
  rejected, not its rays); a step that raises the robust cost is halved.
* iSAM2 itself never relinearises (all its factors are linear); its linearisation point is fixed
  at the session's start and deltas are read off ``calculateBestEstimate``.
* :class:`FrameSession` does the same job for UAV frame blocks, where every factor is a GTSAM
  built-in: iSAM2 runs on the nonlinear graph itself.

Measured limits (``benchmarks/README.md``): exact for L2 updates; on a 60-image, 32k-observation
block with robust losses the chord iteration converges slowly when new GCPs move the biases by
several image sigmas (the frozen reduced Hessian then no longer matches the re-weighted one), so
the update is 1-8x faster than a batch re-solve there, not 20x, and with Tukey part of the tie
points can end in another local minimum than the batch path.
"""

from __future__ import annotations

import logging
import pickle
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.robust import RobustLoss, RobustStage
from blockgraph.factors.rpc_reprojection import RpcReprojection
from blockgraph.graphs.keys import bias_key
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

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = [
    "AdjustmentSession",
    "FrameSession",
    "UpdateReport",
    "SESSION_FILE",
    "save_session",
    "open_session",
]

#: File name of a saved session inside an output folder.
SESSION_FILE = "session.pkl"
_FORMAT = "blockgraph-session/1"
CURV_FLOOR = 0.1
EXACT_MIN_RATIO = 0.5
#: exact curvature (where it keeps points conditioned) in the frozen reduced system
EXACT_BASE = False  # measured: no gain on the 60-image block
EXACT_AFTER = 2  # iterations with the clamped curvature before the exact one (far from the optimum it may lead into another Tukey basin)
EXACT_POINTS = True  # exact curvature in the per-point Newton blocks (clamped where not PD)
RELIN_M = 0.5  # a row is re-evaluated exactly when its point moved more than this (m) ...
RELIN_PX = 0.5  # ... or its bias parameters more than this (px) since its linearisation
REFRESH_AFTER = 0  # final-phase iteration after which a still-moving solution is fully relinearised (0: never; measured: no faster convergence)
REFRESH_STEP_PX = 1e-2
PHASE_TOL_PX = 1e-2  # bias step ending an intermediate phase of the new factors' schedule
PHASE_ITERATIONS = 4  # at most this many iterations per intermediate phase
RELIN_STEP = np.inf  # whitened point step above which a track's frozen Hessian is refreshed
_FLOOR = 1e-6  # smallest weight / curvature in the frozen Hessian (as the batch weight floor)


@dataclass(frozen=True)
class UpdateReport:
    """What one update did: iterations, touched points and bias blocks, timing (s), convergence."""

    kind: str
    iterations: int
    touched_points: int
    touched_blocks: int
    converged: bool
    max_step_px: float
    max_step_m: float
    update_s: float
    isam2_s: float

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _curvature(stage: RobustStage, s: F64) -> F64:
    """``ρ''(s)`` of the stage's loss (``ρ'(s) = s·w(s)``)."""
    c = stage.threshold
    if stage.loss is RobustLoss.L2:
        return np.ones_like(s)
    if stage.loss is RobustLoss.HUBER:
        return (s <= c).astype(float)
    u = (s / c) ** 2
    return np.where(s < c, (1.0 - u) * (1.0 - 5.0 * u), 0.0)


def _newton_weight(f: LinearizedFamily, w: F64, stage: RobustStage | None, clamp: bool) -> F64:
    """``M (K, m, m) = w (I - r̂r̂ᵀ) + ρ''(s) r̂r̂ᵀ``: the robust cost's Hessian in residual space.

    ``clamp`` floors ``ρ''`` at ``CURV_FLOOR·w`` (positive definite per factor); L2 factors and
    priors get ``w I``.
    """
    k, m = f.residual.shape
    eye = np.broadcast_to(np.eye(m), (k, m, m))
    wf = np.maximum(w, _FLOOR)
    if stage is None or not f.robust:
        return wf[:, None, None] * eye
    s = f.norms()
    curv = _curvature(stage, s)
    curv = np.maximum(curv, CURV_FLOOR * wf) if clamp else np.maximum(curv, -wf * 1e6)
    small = s < 1e-12
    curv = np.where(small | (w <= _FLOOR), wf, curv)
    rhat = f.residual / np.maximum(s, 1e-300)[:, None]
    rr = np.einsum("ka,kb->kab", rhat, rhat)
    return wf[:, None, None] * (eye - rr) + curv[:, None, None] * rr


@dataclass(frozen=True)
class _Rows:
    """Per-factor Hessian pieces: RPC ``hbb (K, p, p)``, ``e (K, p, 3)``, ``hpp (K, 3, 3)``; GCP ``ghpp (Q, 3, 3)``."""

    hbb: F64
    e: F64
    hpp: F64
    ghpp: F64


def _rows(
    rpc: LinearizedFamily, w: F64, gcp: LinearizedFamily | None, wg: F64 | None,
    stage: RobustStage, n_points: int, exact: bool = False, bias_blocks: bool = True,
) -> tuple[_Rows, F64]:  # fmt: skip
    """Newton Hessian pieces per factor, and ``H_j (J, 3, 3)``.

    ``exact``: the exact curvature ``ρ''``, except for the factors of points whose block is then
    not positive definite (a concave Tukey factor on a weak point), which get the clamped one;
    otherwise the clamped curvature everywhere. ``bias_blocks=False`` skips ``hbb`` (zeros).
    """
    jp, jb = rpc.jac_point, rpc.jac_block
    pj = rpc.point_index

    def pieces(m: F64, sel: slice | I64) -> tuple[F64, F64, F64 | None]:
        mjp = np.matmul(m, jp[sel])
        hpp = np.matmul(jp[sel].transpose(0, 2, 1), mjp)
        e = np.matmul(jb[sel].transpose(0, 2, 1), mjp)
        hbb = np.matmul(jb[sel].transpose(0, 2, 1), np.matmul(m, jb[sel])) if bias_blocks else None
        return hpp, e, hbb

    def point_sum(hpp: F64, ghpp: F64) -> F64:
        h = np.zeros((n_points, 9))
        hk = hpp.reshape(-1, 9)
        for c in range(9):
            h[:, c] = np.bincount(pj, hk[:, c], n_points)
        h = h.reshape(n_points, 3, 3)
        if gcp is not None:
            np.add.at(h, gcp.point_index, ghpp)
        return h

    def gcp_pieces(clamp: bool, sel: slice | I64) -> F64:
        if gcp is None or wg is None:
            return np.zeros((0, 3, 3))
        sub = LinearizedFamily(gcp.name, gcp.residual[sel], robust=gcp.robust)
        mg = _newton_weight(sub, wg[sel], stage, clamp)
        return np.matmul(gcp.jac_point[sel].transpose(0, 2, 1), np.matmul(mg, gcp.jac_point[sel]))

    all_rows = slice(None)
    hpp, e, hbb = pieces(_newton_weight(rpc, w, stage, True), all_rows)
    ghpp = gcp_pieces(True, all_rows)
    h = point_sum(hpp, ghpp)
    if exact:
        # exact curvature where it keeps the point's block well conditioned: its smallest
        # eigenvalue at least EXACT_MIN_RATIO of the clamped block's (else a Huber/Tukey point
        # whose rays all sit in the flat/concave zone would take huge Newton steps)
        hpp_x, e_x, hbb_x = pieces(_newton_weight(rpc, w, stage, False), all_rows)
        ghpp_x = gcp_pieces(False, all_rows)
        h_x = point_sum(hpp_x, ghpp_x)
        ok = np.linalg.eigvalsh(h_x)[:, 0] >= EXACT_MIN_RATIO * np.linalg.eigvalsh(h)[:, 0]
        sel = ok[pj][:, None, None]
        hpp, e = np.where(sel, hpp_x, hpp), np.where(sel, e_x, e)
        if hbb is not None and hbb_x is not None:
            hbb = np.where(sel, hbb_x, hbb)
        if gcp is not None:
            ghpp = np.where(ok[gcp.point_index][:, None, None], ghpp_x, ghpp)
        h = np.where(ok[:, None, None], h_x, h)
    if hbb is None:
        hbb = np.zeros((0, 0, 0))
    return _Rows(hbb, e, hpp, ghpp), h


class AdjustmentSession:
    """A solved RPC block that can take new GCPs and observations (see the module docstring).

    Build with :meth:`start` (runs the batch adjustment) or :meth:`from_result` (an existing
    batch result of the same problem and options).
    """

    def __init__(
        self,
        problem: RpcBlockProblem,
        options: SolverOptions,
        theta: F64,
        points_enu: F64,
        stages: Sequence[StageReport],
        *,
        tol_px: float = 1e-3,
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
        self._rebuild()
        if polish:
            # converge the start to the session's tolerance (the batch stops at stage_ftol), so
            # that an update's first step carries only the new factors' gradient
            self._iterate([], "polish", time.perf_counter())
            self._rebuild()

    # ------------------------------------------------------------------ construction
    @classmethod
    def start(
        cls, problem: RpcBlockProblem, options: SolverOptions | None = None
    ) -> AdjustmentSession:
        """Batch-adjust ``problem`` and open a session on its solution."""
        opts = options or SolverOptions()
        res = adjust(problem, replace(opts, compute_covariance=False))
        return cls.from_result(problem, opts, res)

    @classmethod
    def from_result(
        cls, problem: RpcBlockProblem, options: SolverOptions, result: AdjustmentResult
    ) -> AdjustmentSession:
        """A session on an existing batch result (no re-solve)."""
        theta = np.concatenate(result.thetas) if result.thetas else np.zeros(0)
        return cls(problem, options, theta, result.points_enu, result.stages)

    # ------------------------------------------------------------------ layout helpers
    @property
    def layout(self) -> BlockLayout:
        return BlockLayout(self.problem.block_dims, self.problem.n_points)

    def _thetas(self, theta: F64) -> list[F64]:
        off = self.layout.offsets
        return [theta[off[g] : off[g + 1]] for g in range(len(off) - 1)]

    def _families(self, jacobians: bool = True) -> list[LinearizedFamily]:
        fams = self.problem.families(self.points, self._thetas(self.theta), jacobians=jacobians)
        if jacobians:
            rows = self.problem.observations.family_rows()
            if len(rows) != 1 or not np.array_equal(
                next(iter(rows.values())), np.arange(self.problem.observations.size)
            ):
                raise InvalidInputError("AdjustmentSession needs one bias model for all groups")
        return fams

    # ------------------------------------------------------------------ cached RPC linearisation
    def _set_cache(self, rpc: LinearizedFamily, ks: I64) -> None:
        """Store the exact RPC linearisation of rows ``ks`` (residual, Jacobians, linearisation point)."""
        o = self.problem.observations
        k_all = o.size
        off = self.layout.offsets
        p = int(max(self.problem.block_dims)) if self.problem.block_dims else 0
        if not hasattr(self, "_c_r") or self._c_r.shape[0] != k_all:
            grow = k_all - (self._c_r.shape[0] if hasattr(self, "_c_r") else 0)
            z = np.zeros
            if hasattr(self, "_c_r") and grow > 0:
                self._c_r = np.concatenate([self._c_r, z((grow, 2))])
                self._c_jb = np.concatenate([self._c_jb, z((grow, 2, p))])
                self._c_jp = np.concatenate([self._c_jp, z((grow, 2, 3))])
                self._c_ok = np.concatenate([self._c_ok, np.ones(grow, dtype=bool)])
                self._c_th = np.concatenate([self._c_th, z((grow, p))])
                self._c_p = np.concatenate([self._c_p, z((grow, 3))])
            else:
                self._c_r, self._c_jb, self._c_jp = (
                    z((k_all, 2)),
                    z((k_all, 2, p)),
                    z((k_all, 2, 3)),
                )
                self._c_ok = np.ones(k_all, dtype=bool)
                self._c_th, self._c_p = z((k_all, p)), z((k_all, 3))
        rows_b = off[o.group_index[ks]][:, None] + np.arange(p)[None, :]
        self._c_r[ks] = rpc.residual
        self._c_jb[ks] = rpc.jac_block
        self._c_jp[ks] = rpc.jac_point
        self._c_ok[ks] = True if rpc.valid is None else rpc.valid
        self._c_th[ks] = self.theta[rows_b]
        self._c_p[ks] = self.points[o.point_index[ks]]

    def _exact_rows(self, ks: I64) -> LinearizedFamily:
        """Exact RPC linearisation of observation rows ``ks`` at the current estimate."""
        o = self.problem.observations
        sub = RpcReprojection(o.frame, o.images, o.groups, o.image_index[ks], o.point_index[ks],
                              o.uv_px[ks], o.sigma_px[ks])  # fmt: skip
        return sub.linearize(self.points, self._thetas(self.theta))[0]

    def _cached_families(self) -> tuple[list[LinearizedFamily], int]:
        """All families at the current estimate: RPC rows predicted linearly from their cached
        linearisation (exact to the RPC's curvature), re-evaluated exactly where the estimate moved
        more than ``RELIN_M`` / ``RELIN_PX`` from it; GCP and bias priors (linear) exactly.
        Returns the families and the number of RPC rows re-evaluated."""
        o = self.problem.observations
        off = self.layout.offsets
        p = self._c_jb.shape[2]
        rows_b = off[o.group_index][:, None] + np.arange(p)[None, :]
        dth = self.theta[rows_b] - self._c_th
        dp = self.points[o.point_index] - self._c_p
        moved = np.flatnonzero(
            (np.abs(dp).max(axis=1) > RELIN_M) | (np.abs(dth).max(axis=1) > RELIN_PX)
        )
        if moved.size:
            self._set_cache(self._exact_rows(moved), moved)
            dth[moved] = 0.0
            dp[moved] = 0.0
        r = (
            self._c_r
            + np.einsum("kmp,kp->km", self._c_jb, dth)
            + np.einsum("kma,ka->km", self._c_jp, dp)
        )
        r = np.where(self._c_ok[:, None], r, 0.0)
        rpc = LinearizedFamily(
            "rpc", r, o.point_index, self._c_jp, o.group_index, self._c_jb, True, self._c_ok
        )
        fams = [rpc]
        prob = self.problem
        if prob.gcp is not None and prob.gcp.size:
            fams.append(prob.gcp.linearize(self.points))
        if prob.bias_prior is not None:
            fams.extend(prob.bias_prior.linearize(self._thetas(self.theta)))
        return fams, int(moved.size)

    def _row_masks(self, t: int) -> NDArray[np.bool_] | None:
        """Rows of family ``t`` (0: RPC, 1: GCP) that follow the graduated phase stage."""
        mix = getattr(self, "_mix", None)
        if mix is None or t > 1:
            return None
        return mix[1] if t == 0 else mix[2]

    def _per_row(self, t: int, s: F64, fn: str) -> F64:
        """``weight``/``rho`` of family ``t``'s rows: the phase stage on the touched tracks'
        factors while an update runs its graduated schedule, the final stage elsewhere."""
        out = getattr(self.stage, fn)(s)
        mask = self._row_masks(t)
        if mask is not None and mask.any():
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
    def _rebuild(self) -> None:
        """Frozen Hessian at the current estimate, a fresh iSAM2 holding its reduced system."""
        prob = self.problem
        fams = self._families()
        self._set_cache(fams[0], np.arange(prob.observations.size))
        ws = self._weights(fams)
        rpc, gcp, rest = self._split(fams)
        self._pmax = p = int(max(prob.block_dims)) if prob.block_dims else 0
        nblk = len(prob.block_dims)
        rows, h = _rows(
            rpc, ws[0], gcp, ws[1] if gcp is not None else None, self.stage, prob.n_points,
            exact=EXACT_BASE,
        )  # fmt: skip
        self._r = rows
        self._hinv = np.linalg.inv(h + 1e-12 * np.eye(3)[None])
        bi, pj = rpc.block_index, rpc.point_index
        g4 = np.zeros((nblk, nblk, p, p))
        diag = np.zeros((nblk, p, p))
        np.add.at(diag, bi, rows.hbb)
        g4[np.arange(nblk), np.arange(nblk)] += diag
        for f in rest:  # bias priors (L2, no points)
            if f.jac_block is not None and f.block_index is not None:
                np.add.at(
                    g4,
                    (f.block_index, f.block_index),
                    np.matmul(f.jac_block.transpose(0, 2, 1), f.jac_block),
                )
        # - Σ_j Σ_(k,l on j) E_k H_j⁻¹ E_lᵀ, all pairs of factors on one point at once
        t = np.matmul(rows.e, self._hinv[pj])  # (K, p, 3)
        order = np.argsort(pj, kind="stable")
        counts = np.bincount(pj, minlength=prob.n_points)
        start = np.concatenate([[0], np.cumsum(counts)])[:-1]
        ck = counts[pj[order]]
        pk = np.repeat(order, ck)
        within = np.arange(pk.size) - np.repeat(np.cumsum(ck) - ck, ck)
        pl = order[start[pj[pk]] + within]
        np.add.at(g4, (bi[pk], bi[pl]), -np.matmul(t[pk], rows.e[pl].transpose(0, 2, 1)))
        g = g4.transpose(0, 2, 1, 3).reshape(nblk * p, nblk * p)
        self._g = 0.5 * (g + g.T)
        self._bk = -np.matmul(self._hinv[pj], rows.e.transpose(0, 2, 1))
        self._theta0 = self.theta.copy()
        params = gtsam.ISAM2Params()
        params.enableRelinearization = False
        self._isam = gtsam.ISAM2(params)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        th = self._thetas(self._theta0)
        for g, t in enumerate(th):
            values.insert(bias_key(g), np.asarray(t, dtype=float))
        self._lin_values = values
        for fac in self._quadratic_pieces(self._g, range(len(th))):
            graph.add(fac)
        self._isam.update(graph, values)
        self._corr_idx: list[int] = []
        self._n_factors = graph.size()

    def _quadratic_pieces(self, g: F64, blocks: Sequence[int], linear: F64 | None = None) -> list:
        """LinearContainerFactors for ``½ eᵀ G e - eᵀ l`` restricted to ``blocks`` (dense ``G``)."""
        off = self.layout.offsets
        out = []
        blocks = list(blocks)
        for q, a in enumerate(blocks):
            sa = slice(off[a], off[a + 1])
            la = np.zeros(off[a + 1] - off[a]) if linear is None else linear[sa]
            out.append(gtsam.HessianFactor(bias_key(a), g[sa, sa], la, 0.0))
            for c in blocks[q + 1 :]:
                sc = slice(off[c], off[c + 1])
                blk = g[sa, sc]
                if not np.any(blk != 0.0):
                    continue
                pa, pc = blk.shape
                out.append(
                    gtsam.HessianFactor(bias_key(a), bias_key(c), np.zeros((pa, pa)), blk,
                                        np.zeros(pa), np.zeros((pc, pc)), np.zeros(pc), 0.0)
                )  # fmt: skip
        return [gtsam.LinearContainerFactor(f, self._lin_values) for f in out]

    def _track_schur(self, pts: Sequence[int]) -> tuple[F64, set[int]]:
        """Σ over points ``pts`` of their tracks' Schur complements (dense ``(nb, nb)``), their blocks."""
        prob = self.problem
        off = self.layout.offsets
        nb = self.layout.n_params
        s = np.zeros((nb, nb))
        obs_pj = prob.observations.point_index
        gi = prob.observations.group_index
        r = self._r
        gq = prob.gcp.point_index if prob.gcp is not None else np.zeros(0, np.int64)
        touched: set[int] = set()
        for j in pts:
            ks = np.flatnonzero(obs_pj == j)
            qs = np.flatnonzero(gq == j)
            if not ks.size and not qs.size:
                continue
            h = r.hpp[ks].sum(axis=0) + r.ghpp[qs].sum(axis=0)
            hinv = np.linalg.inv(h + 1e-12 * np.eye(3))
            e = {}
            for b in np.unique(gi[ks]):
                kb = ks[gi[ks] == b]
                sb = slice(off[b], off[b + 1])
                s[sb, sb] += r.hbb[kb].sum(axis=0)
                e[int(b)] = r.e[kb].sum(axis=0)  # (p, 3)
                touched.add(int(b))
            for b, eb in e.items():
                for c, ec in e.items():
                    s[off[b] : off[b + 1], off[c] : off[c + 1]] -= eb @ hinv @ ec.T
        return s, touched

    def _relinearize_tracks(self, pts: Sequence[int], fams: Sequence[LinearizedFamily], ws: Sequence[F64]) -> set[int]:  # fmt: skip
        """Replace the frozen Hessian of tracks ``pts`` by their linearisation in ``fams``."""
        if not len(pts):
            return set()
        prob = self.problem
        old, t_old = self._track_schur(pts)
        rpc, gcp, _ = self._split(fams)
        pa = np.asarray(pts)
        ks = np.flatnonzero(np.isin(prob.observations.point_index, pa))
        sub = LinearizedFamily(rpc.name, rpc.residual[ks], rpc.point_index[ks], rpc.jac_point[ks],
                               rpc.block_index[ks], rpc.jac_block[ks], True)  # fmt: skip
        gsub, wg, qs = None, None, np.zeros(0, np.int64)
        if gcp is not None:
            qs = np.flatnonzero(np.isin(prob.gcp.point_index, pa))
            gsub = LinearizedFamily(gcp.name, gcp.residual[qs], gcp.point_index[qs], gcp.jac_point[qs], robust=True)  # fmt: skip
            wg = ws[1][qs]
        stage = self._mix[0] if getattr(self, "_mix", None) is not None else self.stage
        rows, _ = _rows(sub, ws[0][ks], gsub, wg, stage, prob.n_points, exact=False)
        self._r.hbb[ks], self._r.e[ks], self._r.hpp[ks] = rows.hbb, rows.e, rows.hpp
        if qs.size:
            self._r.ghpp[qs] = rows.ghpp
        new, t_new = self._track_schur(pts)
        delta = new - old
        blocks = sorted(t_old | t_new)
        self._g += delta
        graph = gtsam.NonlinearFactorGraph()
        for fac in self._quadratic_pieces(delta, blocks):
            graph.add(fac)
        self._isam.update(graph, gtsam.Values())
        self._n_factors += graph.size()
        return set(blocks)

    # ------------------------------------------------------------------ the chord iteration
    def _gradient(self, fams: Sequence[LinearizedFamily], ws: Sequence[F64]) -> tuple[F64, F64]:
        nb, jn = self.layout.n_params, self.problem.n_points
        off = self.layout.offsets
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
                for c in range(3):
                    g_p[:, c] += np.bincount(f.point_index, gp[:, c], jn)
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

    def _point_blocks(
        self, fams: Sequence[LinearizedFamily], ws: Sequence[F64], exact: bool
    ) -> tuple[F64, F64]:
        """Fresh point blocks at the current estimate: ``H_j⁻¹ (J, 3, 3)`` and ``B_k (K, 3, p)``.

        Cheap (vectorised 3×3 work) and refreshed every iteration; only the reduced camera system
        in iSAM2 is frozen between relinearisations of its tracks.
        """
        rpc, gcp, _ = self._split(fams)
        jn = self.problem.n_points
        pj = rpc.point_index

        def curvatures(f: LinearizedFamily, w: F64, t: int) -> tuple[F64, F64, F64, F64]:
            """``w``, clamped and exact curvature along r̂, and r̂ — ``M = w I + (c - w) r̂r̂ᵀ``."""
            sn = f.norms()
            wf = np.maximum(w, _FLOOR)
            cu = _curvature(self.stage, sn)
            mask = self._row_masks(t)
            if mask is not None and mask.any():
                cu = np.where(mask, _curvature(self._mix[0], sn), cu)
            cx = np.maximum(cu, -1e6 * wf)
            plain = (sn < 1e-12) | (w <= _FLOOR)
            cx = np.where(plain, wf, cx)
            cc = np.where(plain, wf, np.maximum(cx, CURV_FLOOR * wf))
            return wf, cc, cx, f.residual / np.maximum(sn, 1e-300)[:, None]

        def psum(x: F64, index: I64) -> F64:
            out = np.zeros((jn, 9))
            xk = x.reshape(-1, 9)
            for c in range(9):
                out[:, c] = np.bincount(index, xk[:, c], jn)
            return out.reshape(jn, 3, 3)

        wf, cc, cx, rh = curvatures(rpc, ws[0], 0)
        up = np.einsum("kma,km->ka", rpc.jac_point, rh)
        ub = np.einsum("kmp,km->kp", rpc.jac_block, rh)
        uu = np.einsum("ka,kb->kab", up, up)
        app = np.matmul(rpc.jac_point.transpose(0, 2, 1), rpc.jac_point)
        h = psum(wf[:, None, None] * app + (cc - wf)[:, None, None] * uu, pj)
        gq = np.zeros(0, np.int64)
        if gcp is not None:
            gw, gc, gx, grh = curvatures(gcp, ws[1], 1)
            gu = np.einsum("kma,km->ka", gcp.jac_point, grh)
            guu = np.einsum("ka,kb->kab", gu, gu)
            ga = np.matmul(gcp.jac_point.transpose(0, 2, 1), gcp.jac_point)
            gq = gcp.point_index
            np.add.at(h, gq, gw[:, None, None] * ga + (gc - gw)[:, None, None] * guu)
        c = cc
        if exact:
            # exact curvature for points whose block stays well conditioned with it
            diff = cx < cc
            cand = np.zeros(jn, dtype=bool)
            cand[pj[diff]] = True
            if gcp is not None:
                cand[gq[gx < gc]] = True
            idx = np.flatnonzero(cand)
            if idx.size:
                dh = psum(((cx - cc) * diff)[:, None, None] * uu, pj)
                if gcp is not None:
                    np.add.at(dh, gq, ((gx - gc) * (gx < gc))[:, None, None] * guu)
                hx = h[idx] + dh[idx]
                ok = np.zeros(jn, dtype=bool)
                ok[idx] = (
                    np.linalg.eigvalsh(hx)[:, 0]
                    >= EXACT_MIN_RATIO * np.linalg.eigvalsh(h[idx])[:, 0]
                )
                h[ok] += dh[ok]
                c = np.where(ok[pj], cx, cc)
        hinv = np.linalg.inv(h + 1e-12 * np.eye(3)[None])
        abp = np.matmul(rpc.jac_block.transpose(0, 2, 1), rpc.jac_point)
        e = wf[:, None, None] * abp + (c - wf)[:, None, None] * np.einsum("kp,ka->kpa", ub, up)
        bk = -np.matmul(hinv[pj], e.transpose(0, 2, 1))
        return hinv, bk

    def _iterate(self, touched: Sequence[int], kind: str, t_start: float) -> UpdateReport:
        prob = self.problem
        off = self.layout.offsets
        nb = self.layout.n_params
        obs = prob.observations
        rows_b = off[obs.group_index][:, None] + np.arange(self._pmax)[None, :]
        blocks: set[int] = set()
        t_isam = 0.0
        converged = False
        step_px = step_m = float("nan")
        it = 0
        pts = sorted(set(int(j) for j in touched))
        relinearized = 0
        refreshes = 0
        prev: tuple[F64, F64, float] | None = None
        halvings = 0
        # graduated robustness for the touched tracks' factors, as the batch schedule reaches
        # them: its intermediate robust stages (Huber) first, then the final loss; the rest of
        # the block stays final. Not L2: an unbounded blunder would drag the biases while the
        # old factors already run the redescending loss (they would reject good observations)
        phases = [st for st in self.options.robust.stages[:-1] if st.loss is not RobustLoss.L2]
        phases = phases + [self.stage] if pts else [self.stage]
        phase = 0
        in_phase = 0
        self._set_phase(phases[0], pts)
        for it in range(1, self.max_iterations + 4 * (len(phases) - 1) + 1):
            in_phase += 1
            fams, n_exact = self._cached_families()
            relinearized += n_exact
            ws = self._weights(fams)
            cost = self._cost(fams)
            if prev is not None and not cost <= prev[2] * (1.0 + 1e-12) + 1e-12 and halvings < 8:
                # safeguard: the step raised the robust cost (or left the RPC domain) — go back
                # half-way (a frozen Hessian can under-estimate a weak point's curvature)
                halvings += 1
                self.theta = 0.5 * (self.theta + prev[0])
                self.points = 0.5 * (self.points + prev[1])
                continue
            halvings = 0
            prev = (self.theta.copy(), self.points.copy(), cost)
            if pts:
                t0 = time.perf_counter()
                blocks |= self._relinearize_tracks(pts, fams, ws)
                t_isam += time.perf_counter() - t0
            g_b, g_p = self._gradient(fams, ws)
            hinv, bk = self._point_blocks(fams, ws, exact=EXACT_POINTS and it > EXACT_AFTER)
            # reduced gradient: rhs = -g_b + E H⁻¹ g_p = -g_b - Σ_k B_kᵀ g_p[j_k]
            tg = np.einsum("kap,ka->kp", bk, g_p[obs.point_index])
            rhs = -g_b - np.bincount(rows_b.ravel(), tg.ravel(), nb)
            e_cur = self.theta - self._theta0
            lin = self._g @ e_cur + rhs
            t0 = time.perf_counter()
            graph = gtsam.NonlinearFactorGraph()
            for fac in self._linear_pieces(lin):
                graph.add(fac)
            res = self._isam.update(graph, gtsam.Values(), self._corr_idx)
            self._corr_idx = list(res.getNewFactorsIndices())
            est = self._isam.calculateBestEstimate()
            theta_new = np.concatenate(
                [np.asarray(est.atVector(bias_key(g))) for g in range(len(prob.groups))]
            ) if prob.groups else np.zeros(0)  # fmt: skip
            t_isam += time.perf_counter() - t0
            d_b = theta_new - self.theta
            db_rows = d_b[rows_b]  # (K, p)
            dp = -np.einsum("jab,jb->ja", hinv, g_p)
            bk_db = np.einsum("kap,kp->ka", bk, db_rows)
            for c in range(3):
                dp[:, c] += np.bincount(obs.point_index, bk_db[:, c], prob.n_points)
            self.theta = theta_new
            self.points = self.points + dp
            step_px = float(np.max(np.abs(d_b))) if d_b.size else 0.0
            # whitened point step sqrt(δpᵀ H δp): a point whose ray was rejected (weight floor)
            # may slide metres along its remaining ray without changing any residual
            wstep = (
                np.sqrt(np.einsum("ja,ja->j", dp, np.linalg.solve(hinv, dp[..., None])[..., 0]))
                if dp.size else np.zeros(0)
            )  # fmt: skip
            step_m = float(np.max(wstep)) if wstep.size else 0.0
            logger.debug(
                "%s iteration %d: max step %.3g px, whitened point step %.3g",
                kind,
                it,
                step_px,
                step_m,
            )
            # relinearise the touched tracks again, and every track that moved (whitened step)
            pts = sorted(set(touched) | set(np.flatnonzero(wstep > RELIN_STEP).tolist()))
            # The bias step decides: a few tracks with a ray at the Tukey threshold can keep
            # flipping (the batch solver has the same metres-wide freedom on them).
            last = phase == len(phases) - 1
            if not last and (step_px <= PHASE_TOL_PX or in_phase >= PHASE_ITERATIONS):
                phase, in_phase, prev = phase + 1, 0, None
                self._set_phase(phases[phase], touched)
                continue
            if last and step_px <= self.tol_px:
                converged = True
                break
            if last and REFRESH_AFTER and in_phase == REFRESH_AFTER and step_px > REFRESH_STEP_PX:
                # the biases still move: the frozen reduced system no longer matches the
                # re-weighted one — relinearise all of it once (one batch iteration's work)
                t0 = time.perf_counter()
                self._rebuild()
                refreshes += 1
                t_isam += time.perf_counter() - t0
                prev = None
            if last and in_phase >= self.max_iterations:
                break
        self._mix = None
        rep = UpdateReport(kind, it, len(touched), len(blocks), converged, step_px, step_m,
                           time.perf_counter() - t_start, t_isam)  # fmt: skip
        self.history.append(rep)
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

    def _linear_pieces(self, lin: F64) -> list:
        off = self.layout.offsets
        out = []
        for a in range(len(off) - 1):
            p = off[a + 1] - off[a]
            f = gtsam.HessianFactor(bias_key(a), np.zeros((p, p)), lin[off[a] : off[a + 1]], 0.0)
            out.append(gtsam.LinearContainerFactor(f, self._lin_values))
        return out

    # ------------------------------------------------------------------ structural changes
    def _with_problem(self, problem: RpcBlockProblem, points: F64, new_obs: int, new_points: int) -> None:  # fmt: skip
        """Swap in a grown problem; new rows/points get zero frozen blocks until relinearised."""
        self.problem = problem
        self.points = points
        r = self._r
        z = np.zeros
        self._r = _Rows(np.concatenate([r.hbb, z((new_obs,) + r.hbb.shape[1:])]),
                        np.concatenate([r.e, z((new_obs,) + r.e.shape[1:])]),
                        np.concatenate([r.hpp, z((new_obs, 3, 3))]), r.ghpp)  # fmt: skip
        self._bk = np.concatenate([self._bk, np.zeros((new_obs,) + self._bk.shape[1:])])
        self._hinv = np.concatenate([self._hinv, np.zeros((new_points, 3, 3))])
        k_all = problem.observations.size
        ks = np.arange(k_all - new_obs, k_all)
        if ks.size:
            self._set_cache(self._exact_rows(ks), ks)

    def _grow(
        self,
        point_names: Sequence[str],
        points_enu0: F64 | None,
        image_index: ArrayLike | None,
        obs_point_names: Sequence[str] | None,
        uv_px: ArrayLike | None,
        sigma_px: ArrayLike | None,
    ) -> tuple[list[int], dict[str, int]]:
        prob = self.problem
        index = {n: j for j, n in enumerate(prob.point_names)}
        names = list(prob.point_names)
        pts = self.points
        added = []
        for q, n in enumerate(point_names):
            if n not in index:
                if points_enu0 is None or not np.isfinite(points_enu0[q]).all():
                    raise InvalidInputError(f"new point {n!r} needs initial coordinates")
                index[n] = len(names)
                names.append(n)
                added.append(points_enu0[q])
        if added:
            pts = np.concatenate([pts, np.asarray(added)])
        o = prob.observations
        n_new = 0
        if obs_point_names is not None and len(obs_point_names):
            ii = np.asarray(image_index, dtype=np.int64)
            for n in obs_point_names:
                if n not in index:
                    raise InvalidInputError(f"observation of unknown point {n!r}")
            pj = np.array([index[n] for n in obs_point_names], dtype=np.int64)
            uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
            sg = np.broadcast_to(np.asarray(sigma_px, dtype=float), (pj.size,))
            o = RpcReprojection(o.frame, o.images, o.groups, np.concatenate([o.image_index, ii]),
                                np.concatenate([o.point_index, pj]), np.concatenate([o.uv_px, uv]),
                                np.concatenate([o.sigma_px, sg]))  # fmt: skip
            n_new = pj.size
        touched = [index[n] for n in point_names]
        if obs_point_names is not None:
            touched += [index[n] for n in obs_point_names]
        return sorted(set(touched)), {
            "names": names,
            "points": pts,
            "obs": o,
            "n_obs": n_new,
            "n_pts": len(added),
        }  # type: ignore[dict-item]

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
        """Add ground priors (surveyed ENU, sigmas) on new or existing points, with their image observations.

        A new point starts at its surveyed coordinates (as in the batch problem).
        """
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
        index = {n: j for j, n in enumerate(g["names"])}
        new = GroundPrior(np.array([index[n] for n in names]), xyz, sigma_xy_m, sigma_h_m)
        gcp = new if prob.gcp is None or not prob.gcp.size else GroundPrior(
            np.concatenate([prob.gcp.point_index, new.point_index]),
            np.concatenate([prob.gcp.points_enu, new.points_enu]),
            np.concatenate([prob.gcp.sigma_xy_m, new.sigma_xy_m]),
            np.concatenate([prob.gcp.sigma_h_m, new.sigma_h_m]),
        )  # fmt: skip
        n_old_gcp = 0 if prob.gcp is None else prob.gcp.size
        newprob = prob.replace(observations=g["obs"], point_names=tuple(g["names"]),
                               points_enu0=g["points"], gcp=gcp)  # fmt: skip
        self._with_problem(newprob, g["points"], g["n_obs"], g["n_pts"])
        self._r = replace(
            self._r, ghpp=np.concatenate([self._r.ghpp, np.zeros((gcp.size - n_old_gcp, 3, 3))])
        )
        # a new point starts at the intersection of its rays (through the current biases), as a
        # batch run's schedule effectively does: Tukey then judges the survey against the images
        # (a blundered GCP's prior is rejected, not its rays)
        fresh = [index[n] for n in names if index[n] >= prob.n_points]
        self._intersect(fresh)
        return self._iterate(touched, "add_gcps", t0)

    def _intersect(self, pts: Sequence[int], iterations: int = 8) -> None:
        """Least-squares forward intersection (Gauss-Newton, biases fixed) of points ``pts`` with >= 2 rays."""
        o = self.problem.observations
        for j in pts:
            ks = np.flatnonzero(o.point_index == j)
            if ks.size < 2:
                continue
            sub = RpcReprojection(o.frame, o.images, o.groups, o.image_index[ks],
                                  np.zeros(ks.size, np.int64), o.uv_px[ks], o.sigma_px[ks])  # fmt: skip
            x = self.points[j].copy()
            for _ in range(iterations):
                f = sub.linearize(x[None], self._thetas(self.theta))[0]
                if f.valid is not None and not f.valid.all():
                    break
                jp = f.jac_point
                h = np.einsum("kma,kmb->ab", jp, jp)
                g = np.einsum("kma,km->a", jp, f.residual)
                dx = -np.linalg.solve(h, g)
                x = x + dx
                if np.max(np.abs(dx)) < 1e-6:
                    break
            if np.isfinite(x).all():
                self.points[j] = x

    def add_observations(
        self,
        image_index: ArrayLike,
        point_names: Sequence[str],
        uv_px: ArrayLike,
        sigma_px: ArrayLike | float = 1.0,
        *,
        new_points_enu0: dict[str, ArrayLike] | None = None,
    ) -> UpdateReport:
        """Add image observations of existing points, or of new tie points (give their start)."""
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
        newprob = self.problem.replace(observations=g["obs"], point_names=tuple(g["names"]),
                                       points_enu0=g["points"])  # fmt: skip
        self._with_problem(newprob, g["points"], g["n_obs"], g["n_pts"])
        return self._iterate(touched, "add_observations", t0)

    def remove_gcps(self, names: Sequence[str], *, keep_observations: bool = False) -> UpdateReport:
        """Remove the ground priors of ``names``; their points and observations leave the solve too
        (they become check points, as in a batch run without them) unless ``keep_observations``
        (then they stay as tie points).
        """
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
        old, t_old = self._track_schur(pj.tolist())
        self._g -= old
        graph = gtsam.NonlinearFactorGraph()
        for fac in self._quadratic_pieces(-old, sorted(t_old)):
            graph.add(fac)
        self._isam.update(graph, gtsam.Values())
        gcp = prob.gcp.subset(keep_q)
        self._r = replace(self._r, ghpp=self._r.ghpp[keep_q])
        o = prob.observations
        if keep_observations:
            newprob = prob.replace(gcp=gcp if gcp.size else None)
            self.problem = newprob
            # re-add the tracks without their priors
            s_new, _ = self._track_schur(pj.tolist())
            self._g += s_new
            graph = gtsam.NonlinearFactorGraph()
            for fac in self._quadratic_pieces(s_new, sorted(t_old)):
                graph.add(fac)
            self._isam.update(graph, gtsam.Values())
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
        r = self._r
        self._r = _Rows(r.hbb[keep_k], r.e[keep_k], r.hpp[keep_k], r.ghpp)
        self._bk = self._bk[keep_k]
        for name in ("_c_r", "_c_jb", "_c_jp", "_c_ok", "_c_th", "_c_p"):
            setattr(self, name, getattr(self, name)[keep_k])
        self._hinv = self._hinv[keep_p]
        return self._iterate([], "remove_gcps", t0)

    # ------------------------------------------------------------------ results and persistence
    def result(self, *, covariance: bool = True) -> AdjustmentResult:
        """The full typed result at the current solution (residuals, weights, outliers, sigmas)."""
        t0 = time.perf_counter()
        opts = replace(self.options, compute_covariance=covariance, bias_prior_sigma_px=None)
        obj = RpcObjective(self.problem, self.stage, opts.backend)
        state = BlockState(self.theta.copy(), self.points.copy())
        neq = obj.linearize(state) if covariance else None
        if not covariance:
            obj.last = None
        return assemble_result(self.problem, opts, obj, state, neq, list(self.stages), t0, 0.0, 0.0)  # type: ignore[arg-type]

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
        with Path(path).open("rb") as fh:
            d = pickle.load(fh)
        if not isinstance(d, dict) or d.get("format") != _FORMAT:
            raise InvalidInputError(f"{path}: not a blockgraph session file ({_FORMAT})")
        tol_px, tol_m, max_it = d["tolerances"]
        s = cls(d["problem"], d["options"], d["theta"], d["points_enu"], d["stages"], polish=False,
                tol_px=tol_px, tol_m=tol_m, max_iterations=max_it)  # fmt: skip
        s.history = list(d["history"])
        return s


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


def open_session(out_dir: str | Path) -> tuple[AdjustmentSession, dict[str, Any]]:
    """The session saved by :func:`save_session` in ``out_dir`` and its context."""
    p = Path(out_dir) / SESSION_FILE
    if not p.is_file():
        raise InvalidInputError(
            f"{out_dir}: no {SESSION_FILE} (run `blockgraph adjust satellite --out` first)"
        )
    with p.open("rb") as fh:
        d = pickle.load(fh)
    if not isinstance(d, dict) or d.get("format") != _FORMAT:
        raise InvalidInputError(f"{p}: not a blockgraph session file ({_FORMAT})")
    tol_px, tol_m, max_it = d["tolerances"]
    s = AdjustmentSession(d["problem"], d["options"], d["theta"], d["points_enu"], d["stages"], polish=False,
                          tol_px=tol_px, tol_m=tol_m, max_iterations=max_it)  # fmt: skip
    s.history = list(d["history"])
    return s, dict(d.get("context", {}))


# ---------------------------------------------------------------------------- UAV frame blocks
class FrameSession:
    """Incremental GCPs on a UAV frame block: iSAM2 directly on its GTSAM built-in factors.

    The frame engine's factors are C++ built-ins (no Python callback, so none of the ``Values``
    copies that make ``CustomFactor``\\ s slow in iSAM2): the batch solution of
    :func:`~blockgraph.solvers.frame_adjust.adjust_frame_block` seeds an ``ISAM2`` with the
    final robust stage's graph (one full elimination at the start), and :meth:`add_gcps` adds
    the new ``PriorFactorPoint3``\\ s (and the projections of points that were check points) as
    new factors; iSAM2 relinearises the variables that moved (``relinearize_threshold``) — their
    robust noise models re-weight at each relinearisation — for ``extra_updates`` more updates.
    """

    def __init__(
        self,
        block: Any,
        options: Any = None,
        *,
        relinearize_threshold: float = 1e-3,
        extra_updates: int = 3,
    ) -> None:
        from blockgraph.graphs.frame_block import build_frame_graph, initial_values
        from blockgraph.solvers.frame_adjust import (
            FrameAdjustOptions,
            adjust_frame_block,
            stage_losses,
        )

        self.options = options or FrameAdjustOptions()
        t0 = time.perf_counter()
        self.batch = adjust_frame_block(block, self.options)
        self.batch_s = time.perf_counter() - t0
        self.block = block
        self.losses = stage_losses(self.options)[-1]
        fg = build_frame_graph(block, self.losses)
        self._used = fg.point_used.copy()
        adjusted = self.batch.adjusted_block()
        values = initial_values(adjusted, fg)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)
        self._isam.update(fg.graph, values)
        self.extra_updates = extra_updates
        self._cal = None
        from blockgraph.factors.frame import calibration_from_intrinsics

        self._cals = [calibration_from_intrinsics(c, m) for c, m in zip(block.cameras, fg.calibration_models, strict=True)]  # fmt: skip
        self.history: list[UpdateReport] = []

    def add_gcps(self, point_index: Sequence[int], control_enu: ArrayLike, sigma_h_m: ArrayLike, sigma_v_m: ArrayLike) -> UpdateReport:  # fmt: skip
        """Make block points ``point_index`` GCPs (surveyed ENU, sigmas); a check point's image
        observations join the graph with it."""
        from blockgraph.factors.frame import gcp_prior_factor, projection_factor, robust_noise
        from blockgraph.graphs.frame_block import PointRole, point_key, pose_key

        t0 = time.perf_counter()
        b = self.block
        pj = [int(j) for j in point_index]
        xyz = np.asarray(control_enu, dtype=float).reshape(-1, 3)
        sh = np.broadcast_to(np.asarray(sigma_h_m, dtype=float), (len(pj),))
        sv = np.broadcast_to(np.asarray(sigma_v_m, dtype=float), (len(pj),))
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        lo = self.losses
        for q, j in enumerate(pj):
            graph.add(
                gcp_prior_factor(
                    point_key(j), xyz[q], float(sh[q]), float(sv[q]), lo.gcp, lo.threshold
                )
            )
            if not self._used[j]:
                values.insert(point_key(j), xyz[q])
                self._used[j] = True
                for k in np.flatnonzero(b.obs_point == j).tolist():
                    i = int(b.obs_image[k])
                    noise = robust_noise(
                        gtsam.noiseModel.Isotropic.Sigma(2, float(b.obs_sigma_px[k])),
                        lo.image,
                        lo.threshold,
                    )
                    graph.add(projection_factor(b.obs_uv_px[k], noise, pose_key(i), point_key(j), self._cals[int(b.camera_index[i])]))  # fmt: skip
        roles = list(b.point_roles)
        ctrl = b.control_enu.copy()
        csh, csv = b.control_sigma_h_m.copy(), b.control_sigma_v_m.copy()
        for q, j in enumerate(pj):
            roles[j] = PointRole.GCP
            ctrl[j], csh[j], csv[j] = xyz[q], sh[q], sv[q]
        self.block = replace(
            b,
            point_roles=tuple(roles),
            control_enu=ctrl,
            control_sigma_h_m=csh,
            control_sigma_v_m=csv,
        )
        t1 = time.perf_counter()
        self._isam.update(graph, values)
        for _ in range(self.extra_updates):
            self._isam.update()
        self.estimate = self._isam.calculateBestEstimate()
        t_isam = time.perf_counter() - t1
        rep = UpdateReport("add_gcps", 1 + self.extra_updates, len(pj), 0, True, float("nan"), float("nan"),
                           time.perf_counter() - t0, t_isam)  # fmt: skip
        self.history.append(rep)
        return rep

    def poses_points(self) -> tuple[F64, F64, F64]:
        """Current ``world_from_cam_rotation (I, 3, 3)``, ``centre_enu (I, 3)``, ``points_enu (J, 3)`` (NaN unused)."""
        from blockgraph.graphs.frame_block import point_key, pose_key

        est = getattr(self, "estimate", None) or self._isam.calculateBestEstimate()
        n_i, n_j = self.block.n_images, self.block.n_points
        rot = np.array([est.atPose3(pose_key(i)).rotation().matrix() for i in range(n_i)])
        cen = np.array([est.atPose3(pose_key(i)).translation() for i in range(n_i)])
        pts = np.full((n_j, 3), np.nan)
        for j in np.flatnonzero(self._used).tolist():
            pts[j] = est.atPoint3(point_key(j))
        return rot, cen, pts

"""Normal equations of a block with the ground points eliminated (Schur complement), in numpy.

Variables: parameter blocks ``b`` (bias groups; stacked into one vector of length ``nb``) and
ground points ``X_j`` (3 each). From the whitened families (:class:`LinearizedFamily`) and IRLS
weights ``w_k`` the normal equations are::

    [ H_bb  E    ] [δb]     [g_b]        H = Σ w Jᵀ J,   g = Σ w Jᵀ r
    [ Eᵀ    H_pp ] [δp] = - [g_p]        H_pp block-diagonal (3×3 per point)

Each point is eliminated in numpy (3×3 inverses, the "smart factor" idea done for all tracks at
once), leaving the reduced camera system over the bias parameters only::

    S = H_bb - E H_pp⁻¹ Eᵀ,   S δb = -g_b + E H_pp⁻¹ g_p,   δp_j = -H_pp_j⁻¹ (g_p_j + E_jᵀ δb)

Assembly cost is linear in the number of observations: every accumulation is one ``np.bincount``
over index arrays computed once (:class:`SchurStructure`), and ``E`` is a CSR matrix whose
sparsity pattern is fixed. ``S`` is dense (nb × nb: a few hundred to a few thousand) and is solved
by Cholesky in numpy, or handed to GTSAM as ``HessianFactor``\\ s (``ReducedBackend.GTSAM``).

Levenberg–Marquardt damping is Marquardt's ``H + λ·diag(H)`` applied to every variable before the
elimination.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.linearized import LinearizedFamily

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["BlockLayout", "ReducedBackend", "SchurStructure", "NormalEquations", "SchurStep"]

_DIAG_FLOOR = 1e-12


class ReducedBackend(Enum):
    """Who factorises the reduced camera system."""

    NUMPY = "numpy"  # dense Cholesky (LAPACK via scipy)
    GTSAM = "gtsam"  # one HessianFactor per block and per coupled block pair, GaussianFactorGraph.optimize


@dataclass(frozen=True)
class BlockLayout:
    """Parameter-block dimensions (``block_dims[b]``) and the number of ground points."""

    block_dims: tuple[int, ...]
    n_points: int

    @property
    def offsets(self) -> I64:
        return np.concatenate([[0], np.cumsum(self.block_dims, dtype=np.int64)]).astype(np.int64)

    @property
    def n_params(self) -> int:
        return int(sum(self.block_dims))


@dataclass(frozen=True)
class NormalEquations:
    """Undamped normal equations at one linearisation point (see the module docstring).

    ``h_bb (nb, nb)``, ``g_b (nb,)``, ``h_pp (J, 3, 3)``, ``g_p (J, 3)``, ``e`` CSR ``(nb, 3J)``;
    ``cost`` is the robust cost ``Σ rho`` at the linearisation point.
    """

    layout: BlockLayout
    h_bb: F64
    g_b: F64
    h_pp: F64
    g_p: F64
    e: sp.csr_matrix
    cost: float

    @property
    def gradient(self) -> F64:
        """Stacked gradient ``[g_b, g_p.ravel()]``."""
        return np.concatenate([self.g_b, self.g_p.ravel()])

    def diag(self) -> tuple[F64, F64]:
        """Marquardt scaling ``(diag(H_bb), diag of each H_pp (J, 3))`` floored away from zero."""
        db = np.maximum(np.diag(self.h_bb), _DIAG_FLOOR)
        dp = np.maximum(np.einsum("jaa->ja", self.h_pp), _DIAG_FLOOR)
        return db, dp

    def quadratic(self, d_b: F64, d_p: F64) -> float:
        """``δᵀ H δ`` for a step."""
        v = float(d_b @ self.h_bb @ d_b)
        v += 2.0 * float(d_b @ (self.e @ d_p.ravel()))
        v += float(np.einsum("ja,jac,jc->", d_p, self.h_pp, d_p))
        return v


@dataclass(frozen=True)
class SchurStep:
    """A damped step: ``d_b (nb,)``, ``d_p (J, 3)`` and the model's predicted cost decrease."""

    d_b: F64
    d_p: F64
    predicted_decrease: float


class SchurStructure:
    """Index arrays of one block's factor families, computed once and reused every iteration.

    ``signature`` is the list of ``(point_index, block_index, m, p)`` per family; a linearisation
    with another signature is rejected (the structure of a problem does not change between
    iterations).
    """

    def __init__(self, layout: BlockLayout, families: Sequence[LinearizedFamily]) -> None:
        self.layout = layout
        self._fams = [
            (f.name, f.size, f.dim, f.block_dim, f.point_index is not None) for f in families
        ]
        off = layout.offsets
        nb, n3 = layout.n_params, 3 * layout.n_points
        self._bb_ids, self._gb_ids, self._pp_ids, self._gp_ids, e_ids = [], [], [], [], []
        for f in families:
            if f.block_index is not None:
                p = f.block_dim
                b = f.block_index
                if b.size and (b.min() < 0 or b.max() >= len(layout.block_dims)):
                    raise InvalidInputError(f"family {f.name!r}: block index out of range")
                if np.any(np.asarray(layout.block_dims)[b] != p):
                    raise InvalidInputError(
                        f"family {f.name!r}: jac_block width {p} does not match its blocks' dimensions"
                    )
                rows = off[b][:, None] + np.arange(p)[None, :]  # (K, p)
                self._bb_ids.append((rows[:, :, None] * nb + rows[:, None, :]).ravel())
                self._gb_ids.append(rows.ravel())
            else:
                self._bb_ids.append(None)
                self._gb_ids.append(None)
            if f.point_index is not None:
                j = f.point_index
                if j.size and (j.min() < 0 or j.max() >= layout.n_points):
                    raise InvalidInputError(f"family {f.name!r}: point index out of range")
                cols = 3 * j[:, None] + np.arange(3)[None, :]  # (K, 3)
                self._pp_ids.append((9 * j[:, None] + np.arange(9)[None, :]).ravel())
                self._gp_ids.append(cols.ravel())
            else:
                self._pp_ids.append(None)
                self._gp_ids.append(None)
            if f.block_index is not None and f.point_index is not None:
                e_ids.append((rows[:, :, None] * n3 + cols[:, None, :]).ravel())
            else:
                e_ids.append(None)
        present = [x for x in e_ids if x is not None]
        allids = np.concatenate(present) if present else np.zeros(0, np.int64)
        uniq, inverse = np.unique(allids, return_inverse=True)
        self._e_inverse = []
        start = 0
        for x in e_ids:
            if x is None:
                self._e_inverse.append(None)
            else:
                self._e_inverse.append(inverse[start : start + x.size])
                start += x.size
        self._e_nnz = uniq.size
        e_rows = uniq // max(n3, 1)
        self._e_indices = (uniq % max(n3, 1)).astype(np.int32)
        self._e_indptr = np.concatenate([[0], np.cumsum(np.bincount(e_rows, minlength=nb))]).astype(
            np.int32
        )

    def check(self, families: Sequence[LinearizedFamily]) -> None:
        sig = [(f.name, f.size, f.dim, f.block_dim, f.point_index is not None) for f in families]
        if sig != self._fams:
            raise InvalidInputError(f"linearisation structure changed: {sig} vs {self._fams}")

    def assemble(
        self, families: Sequence[LinearizedFamily], weights: Sequence[F64], cost: float
    ) -> NormalEquations:
        """Normal equations for families with per-factor weights (one ``(K,)`` array per family)."""
        self.check(families)
        lay = self.layout
        nb, jn = lay.n_params, lay.n_points
        h_bb = np.zeros(nb * nb)
        g_b = np.zeros(nb)
        h_pp = np.zeros(9 * jn)
        g_p = np.zeros(3 * jn)
        e_data = np.zeros(self._e_nnz)
        for t, (f, w) in enumerate(zip(families, weights, strict=False)):
            r = f.residual * w[:, None]  # weighted residual (K, m)
            if f.jac_block is not None:
                jb = f.jac_block
                wjb = jb * w[:, None, None]
                h_bb += np.bincount(
                    self._bb_ids[t],
                    weights=np.einsum("kma,kmc->kac", wjb, jb).ravel(),
                    minlength=nb * nb,
                )
                g_b += np.bincount(
                    self._gb_ids[t], weights=np.einsum("kma,km->ka", jb, r).ravel(), minlength=nb
                )
            if f.jac_point is not None:
                jp = f.jac_point
                wjp = jp * w[:, None, None]
                h_pp += np.bincount(
                    self._pp_ids[t],
                    weights=np.einsum("kma,kmc->kac", wjp, jp).ravel(),
                    minlength=9 * jn,
                )
                g_p += np.bincount(
                    self._gp_ids[t],
                    weights=np.einsum("kma,km->ka", jp, r).ravel(),
                    minlength=3 * jn,
                )
            if (
                self._e_inverse[t] is not None
                and f.jac_block is not None
                and f.jac_point is not None
            ):
                blk = np.einsum("kma,kmc->kac", f.jac_block * w[:, None, None], f.jac_point)
                e_data += np.bincount(
                    self._e_inverse[t], weights=blk.ravel(), minlength=self._e_nnz
                )
        e = sp.csr_matrix((e_data, self._e_indices, self._e_indptr), shape=(nb, 3 * jn))
        return NormalEquations(
            lay, h_bb.reshape(nb, nb), g_b, h_pp.reshape(jn, 3, 3), g_p.reshape(jn, 3), e, cost
        )


def invert_point_blocks(
    h_pp: F64, point_names: Sequence[str] | None = None, rtol: float = 1e-10
) -> F64:
    """Inverses of the 3×3 point blocks ``(J, 3, 3)``; raises :class:`UnderconstrainedError` for singular ones.

    A point is singular when its smallest eigenvalue is below ``rtol`` times its largest (e.g. a
    tie point seen in one image only: one ray fixes two of its three coordinates).
    """
    if h_pp.shape[0] == 0:
        return h_pp.copy()
    ev = np.linalg.eigvalsh(h_pp)
    bad = ~(ev[:, 0] > rtol * np.maximum(ev[:, 2], 1e-300))
    if bad.any():
        idx = np.flatnonzero(bad)
        names = [point_names[j] if point_names is not None else f"point {j}" for j in idx]
        shown = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
        raise UnderconstrainedError(
            f"{len(names)} ground point(s) are not determined by their observations and priors "
            f"(need two or more rays with different views, or a ground prior): {shown}",
            free=[f"{n}.{c}" for n in names for c in ("E", "N", "U")],
        )
    return np.linalg.inv(h_pp)


def reduce(
    neq: NormalEquations, lam: float, point_names: Sequence[str] | None = None
) -> tuple[F64, F64, F64, sp.csr_matrix, F64]:
    """Damped reduced system: returns ``(S, rhs, h_pp_inv, T = E·H_pp⁻¹, damped diag_b)``."""
    db, dp = neq.diag()
    h_pp = neq.h_pp.copy()
    if lam > 0:
        h_pp[:, [0, 1, 2], [0, 1, 2]] += lam * dp
    hinv = invert_point_blocks(h_pp, point_names)
    jn = neq.layout.n_points
    hinv_bsr = sp.bsr_matrix((hinv, np.arange(jn), np.arange(jn + 1)), shape=(3 * jn, 3 * jn))
    t = (neq.e @ hinv_bsr).tocsr()
    s = neq.h_bb - (t @ neq.e.T).toarray()
    if lam > 0:
        s[np.diag_indices_from(s)] += lam * db
    rhs = -neq.g_b + t @ neq.g_p.ravel()
    return s, rhs, hinv, t, db


def solve_reduced(
    s: F64, rhs: F64, backend: ReducedBackend, block_dims: Sequence[int]
) -> F64 | None:
    """Solve ``S x = rhs``; None when ``S`` is not positive definite."""
    if s.shape[0] == 0:
        return np.zeros(0)
    if backend is ReducedBackend.NUMPY:
        try:
            c = scipy.linalg.cho_factor(s, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return None
        x = scipy.linalg.cho_solve(c, rhs, check_finite=False)
        return x if np.isfinite(x).all() else None
    from blockgraph.graphs.linear import reduced_hessian_graph, solve_gaussian_graph

    try:
        return solve_gaussian_graph(reduced_hessian_graph(s, rhs, block_dims), block_dims)
    except RuntimeError:
        return None


def damped_step(
    neq: NormalEquations,
    lam: float,
    backend: ReducedBackend = ReducedBackend.NUMPY,
    point_names: Sequence[str] | None = None,
) -> SchurStep | None:
    """One damped Gauss–Newton step by Schur elimination of the points; None if ``S`` is not PD."""
    s, rhs, hinv, t, _ = reduce(neq, lam, point_names)
    d_b = solve_reduced(s, rhs, backend, neq.layout.block_dims)
    if d_b is None:
        return None
    rp = neq.g_p + (neq.e.T @ d_b).reshape(-1, 3)
    d_p = -np.einsum("jac,jc->ja", hinv, rp)
    pred = -(
        float(neq.g_b @ d_b) + float(np.einsum("ja,ja->", neq.g_p, d_p))
    ) - 0.5 * neq.quadratic(d_b, d_p)
    return SchurStep(d_b, d_p, pred)

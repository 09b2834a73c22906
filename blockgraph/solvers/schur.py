"""Normal equations of a block with the ground points eliminated (Schur complement), in numpy.

Variables: parameter blocks ``b`` (bias groups; stacked into one vector of length ``nb``) and
ground points ``X_j`` (3 each). From the whitened families (:class:`LinearizedFamily`) and IRLS
weights ``w_k`` the normal equations are::

    [ H_bb  E    ] [δb]     [g_b]        H = Σ w Jᵀ J,   g = Σ w Jᵀ r
    [ Eᵀ    H_pp ] [δp] = - [g_p]        H_pp block-diagonal (3×3 per point)

Each point is eliminated in numpy (3×3 inverses, the "smart factor" idea done for all tracks at
once), leaving the reduced camera system over the bias parameters only::

    S = H_bb - E H_pp⁻¹ Eᵀ,   S δb = -g_b + E H_pp⁻¹ g_p,   δp_j = -H_pp_j⁻¹ (g_p_j + E_jᵀ δb)

Everything is linear in the number of observations: point accumulations are ``np.bincount`` over
index arrays computed once (:class:`SchurStructure`), ``H_bb`` one BLAS product per block. ``E`` is
kept as one dense ``(p, 3)`` block per distinct (parameter block, point) pair ``u``; the
elimination forms ``T_u = E_u H_pp_j⁻¹`` and, for every pair ``u <= v`` of such blocks on the same
point, ``T_u E_vᵀ`` — about Σ_j m_j²/2 small products (m_j = blocks seeing point j, 2–5 for
satellite tie points) — as one ``tensordot`` per coupled block pair over its pre-sorted pairs
(mirrored for ``v < u``). ``S`` is dense (nb × nb: a few hundred to a few thousand) and is solved
by Cholesky in numpy, or handed to GTSAM as ``HessianFactor``\\ s (``ReducedBackend.GTSAM``).
Blocks of different dimensions are zero-padded to the largest.

Levenberg–Marquardt damping is Marquardt's ``H + λ·diag(H)`` applied to every variable before the
elimination.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.graphs.observations import MIN_SIGMA_M, MIN_SIGMA_PX

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = [
    "BlockLayout",
    "ReducedBackend",
    "SchurStructure",
    "NormalEquations",
    "SchurStep",
    "reuse_heap_pages",
]

_DIAG_FLOOR = 1e-12

# glibc mallopt parameters and defaults (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
_DEFAULT_TRIM_THRESHOLD, _DEFAULT_MMAP_MAX = 128 * 1024, 65536
_heap_lock = threading.Lock()
_heap_depth = 0


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    if any(k.startswith("MALLOC_") for k in os.environ) or "malloc" in os.environ.get(
        "GLIBC_TUNABLES", ""
    ):
        return None  # the user tunes the allocator: leave it alone
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        libc.malloc_trim.argtypes = [ctypes.c_size_t]
        return libc
    except (OSError, AttributeError):  # not glibc (musl, ...)
        return None


@contextlib.contextmanager
def reuse_heap_pages() -> Iterator[None]:
    """Serve large numpy temporaries from the recycled heap instead of fresh mmaps.

    glibc maps every allocation above its mmap threshold (at most 32 MiB) freshly and unmaps it on
    free, so each such temporary is page-faulted in again. From ~300k observations on, every
    per-observation Jacobian or product array of an iteration is above it: at 1.1M observations
    the solve spent a third of its time (18.7 s → 12.0 s measured, 2 cores in a VM whose page faults
    are expensive) faulting in the same few GiB of pages per iteration, which made the time grow
    faster than the observations. Inside this context (glibc only; skipped when the user set
    ``MALLOC_*`` / ``GLIBC_TUNABLES``) no allocation is mmapped and the heap is not trimmed; on
    exit the defaults are restored and the free heap is returned to the OS (``malloc_trim``).
    Peak memory is unchanged up to fragmentation. Nested and concurrent use is reference-counted.
    """
    global _heap_depth
    libc = _libc()
    if libc is None:
        yield
        return
    with _heap_lock:
        if _heap_depth == 0:
            libc.mallopt(_M_MMAP_MAX, 0)
            libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)
        _heap_depth += 1
    try:
        yield
    finally:
        with _heap_lock:
            _heap_depth -= 1
            if _heap_depth == 0:
                libc.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
                libc.mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM_THRESHOLD)
                libc.malloc_trim(0)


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

    ``h_bb (nb, nb)``, ``g_b (nb,)``, ``h_pp (J, 3, 3)``, ``g_p (J, 3)``; ``e_blocks (U, pmax, 3)``
    the coupling blocks of the structure's (block, point) pairs; ``cost`` is the robust cost
    ``Σ rho`` at the linearisation point.
    """

    structure: SchurStructure
    h_bb: F64
    g_b: F64
    h_pp: F64
    g_p: F64
    e_blocks: F64
    cost: float

    @property
    def layout(self) -> BlockLayout:
        return self.structure.layout

    @property
    def gradient(self) -> F64:
        """Stacked gradient ``[g_b, g_p.ravel()]``."""
        return np.concatenate([self.g_b, self.g_p.ravel()])

    def diag(self) -> tuple[F64, F64]:
        """Marquardt scaling ``(diag(H_bb), diag of each H_pp (J, 3))`` floored away from zero."""
        db = np.maximum(np.diag(self.h_bb), _DIAG_FLOOR)
        dp = np.maximum(np.einsum("jaa->ja", self.h_pp), _DIAG_FLOOR)
        return db, dp

    def e_matvec(self, d_p: F64) -> F64:
        """``E d_p`` as ``(nb,)``."""
        st = self.structure
        v = np.einsum("uac,uc->ua", self.e_blocks, d_p[st.u_point])
        return st.to_params(
            np.asarray(
                np.bincount(st.u_pad_ids.ravel(), weights=v.ravel(), minlength=st.n_pad),
                dtype=float,
            )
        )

    def et_matvec(self, d_b: F64) -> F64:
        """``Eᵀ d_b`` as ``(J, 3)``."""
        st = self.structure
        db_pad = st.from_params(d_b).reshape(-1, st.pmax)[st.u_block]
        v = np.einsum("uac,ua->uc", self.e_blocks, db_pad)
        out = np.zeros((st.layout.n_points, 3))
        for c in range(3):
            out[:, c] = np.bincount(st.u_point, weights=v[:, c], minlength=st.layout.n_points)
        return out

    def quadratic(self, d_b: F64, d_p: F64) -> float:
        """``δᵀ H δ`` for a step."""
        v = float(d_b @ self.h_bb @ d_b)
        v += 2.0 * float(d_b @ self.e_matvec(d_p))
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

    A linearisation whose families differ in name, size or shape from the first one is rejected
    (the structure of a problem does not change between iterations).

    Padded parameter layout: block ``b``'s parameter ``a`` sits at ``b·pmax + a``; ``pad_index``
    maps the real parameters into it.
    """

    def __init__(self, layout: BlockLayout, families: Sequence[LinearizedFamily]) -> None:
        self.layout = layout
        self._fams = [
            (f.name, f.size, f.dim, f.block_dim, f.point_index is not None) for f in families
        ]
        dims = np.asarray(layout.block_dims, dtype=np.int64)
        nblk = dims.size
        off = layout.offsets
        nb, jn = layout.n_params, layout.n_points
        self.pmax = pmax = int(dims.max()) if nblk else 0
        self.n_pad = nblk * pmax
        self.pad_index = (
            np.repeat(np.arange(nblk) * pmax, dims) + np.arange(nb) - np.repeat(off[:-1], dims)
        ).astype(np.int64)
        # per family: (observation order by block or None if already sorted, block bounds)
        self._bb_ids: list[tuple[I64 | None, I64] | None] = []
        self._gb_ids: list[I64 | None] = []
        self._pp_ids: list[I64 | None] = []
        self._gp_ids: list[I64 | None] = []
        keys: list[NDArray[np.signedinteger[Any]] | None] = []
        for f in families:
            if f.block_index is not None:
                p, b = f.block_dim, f.block_index
                if b.size and (b.min() < 0 or b.max() >= nblk):
                    raise InvalidInputError(f"family {f.name!r}: block index out of range")
                if np.any(dims[b] != p):
                    raise InvalidInputError(
                        f"family {f.name!r}: jac_block width {p} does not match its blocks' dimensions"
                    )
                rows = off[b][:, None] + np.arange(p)[None, :]  # (K, p)
                order = np.argsort(b, kind="stable")
                bounds = np.searchsorted(b[order], np.arange(nblk + 1))
                contiguous = bool(np.all(order == np.arange(order.size)))
                self._bb_ids.append((None if contiguous else order, bounds))
                self._gb_ids.append(rows.ravel())
            else:
                self._bb_ids.append(None)
                self._gb_ids.append(None)
            if f.point_index is not None:
                j = f.point_index
                if j.size and (j.min() < 0 or j.max() >= jn):
                    raise InvalidInputError(f"family {f.name!r}: point index out of range")
                self._pp_ids.append((9 * j[:, None] + np.arange(9)[None, :]).ravel())
                self._gp_ids.append((3 * j[:, None] + np.arange(3)[None, :]).ravel())
            else:
                self._pp_ids.append(None)
                self._gp_ids.append(None)
            if f.block_index is not None and f.point_index is not None:
                keys.append(f.point_index * max(nblk, 1) + f.block_index)
            else:
                keys.append(None)
        present = [k for k in keys if k is not None]
        allk = np.concatenate(present) if present else np.zeros(0, np.int64)
        uniq, inverse = np.unique(allk, return_inverse=True)  # sorted by point, then block
        self.u_point = (uniq // max(nblk, 1)).astype(np.int64)
        self.u_block = (uniq % max(nblk, 1)).astype(np.int64)
        n_u = uniq.size
        self._u_of: list[I64 | None] = []
        self._u_identity: list[bool] = []
        # per family whose factors each own a distinct (block, point) pair (one bias group per
        # image: every observation is its own pair): (factor order sorting u_of, the sorted u's
        # or None when they are exactly 0..U-1). The coupling blocks are then one gather into
        # pair order instead of a 18-weights-per-factor bincount (4× faster at 1M observations).
        self._u_perm: list[tuple[I64, I64 | None] | None] = []
        start = 0
        for k in keys:
            if k is None:
                self._u_of.append(None)
                self._u_identity.append(False)
                self._u_perm.append(None)
            else:
                inv = inverse[start : start + k.size]
                start += k.size
                self._u_of.append(inv)
                ident = k.size == n_u and bool(np.all(inv == np.arange(n_u)))
                self._u_identity.append(ident)
                perm = None
                if not ident and inv.size and np.bincount(inv, minlength=n_u).max() <= 1:
                    order_u = np.argsort(inv, kind="stable")
                    u_sorted = inv[order_u]
                    full = u_sorted.size == n_u  # injective and as many as pairs: 0..U-1
                    perm = (order_u, None if full else u_sorted)
                self._u_perm.append(perm)
        self.n_u = n_u
        self.u_pad_ids = self.u_block[:, None] * pmax + np.arange(pmax)[None, :]  # (U, pmax)
        # all (u, v) pairs on the same point, sorted by (block_u, block_v)
        counts = np.bincount(self.u_point, minlength=jn)
        first = np.concatenate([[0], np.cumsum(counts)])[:-1]
        cu = counts[self.u_point]
        pu = np.repeat(np.arange(n_u), cu)
        within = np.arange(pu.size) - np.repeat(np.cumsum(cu) - cu, cu)
        pv = first[self.u_point[pu]] + within
        # S is symmetric and T_v E_uᵀ = (T_u E_vᵀ)ᵀ: keep u <= v only (u < v on one point implies
        # block_u < block_v, since the pairs are sorted by point then block) and mirror.
        keep = pu <= pv
        pu, pv = pu[keep], pv[keep]
        pair_key = self.u_block[pu] * max(nblk, 1) + self.u_block[pv]
        order = np.argsort(pair_key, kind="stable")
        self.pair_u, self.pair_v = pu[order], pv[order]
        sk = pair_key[order]
        self._pair_starts = (
            np.flatnonzero(np.concatenate([[True], sk[1:] != sk[:-1]]))
            if sk.size
            else np.zeros(0, np.int64)
        )
        kk = sk[self._pair_starts]
        self._pair_bu = kk // max(nblk, 1)
        self._pair_bv = kk % max(nblk, 1)

    @property
    def n_pairs(self) -> int:
        return int(self.pair_u.size)

    def to_params(self, padded: F64) -> F64:
        """Padded vector ``(n_pad,)`` → real parameters ``(nb,)``."""
        return padded[self.pad_index]

    def from_params(self, x: F64) -> F64:
        out = np.zeros(self.n_pad)
        out[self.pad_index] = x
        return out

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
        nb, jn, pmax = lay.n_params, lay.n_points, self.pmax
        h_bb = np.zeros(nb * nb)
        g_b = np.zeros(nb)
        h_pp = np.zeros(9 * jn)
        g_p = np.zeros(3 * jn)
        e_blocks: F64 | None = None  # allocated by the first family that couples
        lay_off = lay.offsets
        for t, (f, w) in enumerate(zip(families, weights, strict=True)):
            r = f.residual * w[:, None]  # weighted residual (K, m)
            wjb = None
            if f.jac_block is not None:
                jb = f.jac_block
                wjb = jb * w[:, None, None]
                # one BLAS product per block over its observations (sequential memory access)
                bb, gb_ids = self._bb_ids[t], self._gb_ids[t]
                # set in __init__ from block_index, which always comes with jac_block
                assert bb is not None and gb_ids is not None
                order, bounds = bb
                jbs, wjbs = (jb, wjb) if order is None else (jb[order], wjb[order])
                p = jb.shape[2]
                h2 = h_bb.reshape(nb, nb)
                for q in np.flatnonzero(np.diff(bounds)):
                    a, c = bounds[q], bounds[q + 1]
                    o = lay_off[q]
                    h2[o : o + p, o : o + p] += wjbs[a:c].reshape(-1, p).T @ jbs[a:c].reshape(-1, p)
                g_b += np.bincount(
                    gb_ids, weights=np.einsum("kma,km->ka", jb, r).ravel(), minlength=nb
                )
            if f.jac_point is not None:
                jp = f.jac_point
                wjp = jp * w[:, None, None]
                pp_ids, gp_ids = self._pp_ids[t], self._gp_ids[t]
                # set in __init__ from point_index, which always comes with jac_point
                assert pp_ids is not None and gp_ids is not None
                h_pp += np.bincount(
                    pp_ids,
                    weights=np.matmul(wjp.transpose(0, 2, 1), jp).ravel(),
                    minlength=9 * jn,
                )
                g_p += np.bincount(
                    gp_ids,
                    weights=np.einsum("kma,km->ka", jp, r).ravel(),
                    minlength=3 * jn,
                )
            u_of = self._u_of[t]
            if u_of is not None and wjb is not None and f.jac_point is not None:
                blk = np.matmul(wjb.transpose(0, 2, 1), f.jac_point)  # (K, p, 3)
                p = blk.shape[1]
                perm = self._u_perm[t]
                whole = p == pmax and (
                    self._u_identity[t] or (perm is not None and perm[1] is None)
                )
                if e_blocks is None and whole:
                    # first coupling family covering every pair once: its blocks are E
                    if self._u_identity[t]:
                        e_blocks = blk
                    else:
                        assert perm is not None
                        e_blocks = np.take(blk, perm[0], axis=0)
                    continue
                if e_blocks is None:
                    e_blocks = np.zeros((self.n_u, pmax, 3))
                if self._u_identity[t] and p == pmax:
                    e_blocks += blk
                elif perm is not None:
                    order_u, u_sorted = perm
                    blk_u = np.take(blk, order_u, axis=0)
                    if u_sorted is None:
                        e_blocks[:, :p, :] += blk_u
                    else:
                        e_blocks[u_sorted, :p, :] += blk_u
                else:
                    ids = (
                        u_of[:, None] * (pmax * 3)
                        + (np.arange(p)[:, None] * 3 + np.arange(3)[None, :]).ravel()[None, :]
                    ).ravel()
                    e_blocks += np.bincount(
                        ids, weights=blk.ravel(), minlength=self.n_u * pmax * 3
                    ).reshape(self.n_u, pmax, 3)
        if e_blocks is None:
            e_blocks = np.zeros((self.n_u, pmax, 3))
        return NormalEquations(
            self,
            h_bb.reshape(nb, nb),
            g_b,
            h_pp.reshape(jn, 3, 3),
            g_p.reshape(jn, 3),
            e_blocks,
            cost,
        )

    def reduced_matrix(self, t_blocks: F64, e_blocks: F64) -> F64:
        """``Σ_(u,v) T_u E_vᵀ`` over all pairs on a point, in the ``(nb, nb)`` parameter layout.

        One BLAS contraction per coupled block pair over its (monotonically indexed) pairs:
        linear in the pairs and cache friendly (a gathered ``(P, p, p)`` product array followed
        by ``np.add.reduceat`` was 5× slower at 256k observations).
        """
        pmax, nblk = self.pmax, len(self.layout.block_dims)
        s4 = np.zeros((nblk, pmax, nblk, pmax))
        ends = np.concatenate([self._pair_starts[1:], [self.pair_u.size]]).astype(np.int64)
        for q in range(self._pair_starts.size):
            a, c = int(self._pair_starts[q]), int(ends[q])
            blk = np.tensordot(
                t_blocks[self.pair_u[a:c]], e_blocks[self.pair_v[a:c]], axes=([0, 2], [0, 2])
            )
            bu, bv = int(self._pair_bu[q]), int(self._pair_bv[q])
            s4[bu, :, bv, :] = blk
            if bu != bv:
                s4[bv, :, bu, :] = blk.T
        s = s4.reshape(nblk * pmax, nblk * pmax)
        return s[np.ix_(self.pad_index, self.pad_index)]

    def pair_blocks_slice(self, c_bb: F64, sl: slice) -> F64:
        """``C[b_u, b_v]`` for the pairs in ``sl``, padded ``(P_sl, pmax, pmax)`` (point covariances)."""
        pmax, nblk = self.pmax, len(self.layout.block_dims)
        c4 = np.zeros((nblk * pmax, nblk * pmax))
        c4[np.ix_(self.pad_index, self.pad_index)] = c_bb
        c4 = c4.reshape(nblk, pmax, nblk, pmax).transpose(0, 2, 1, 3)  # (B, B, pmax, pmax)
        return c4[self.u_block[self.pair_u[sl]], self.u_block[self.pair_v[sl]]]


#: a point block the eigenvalue-ratio test finds ill-conditioned is still determined when its
#: weakest direction has a sigma below this (m): the ratio then comes from a strong prior on the
#: other axes (a "fixed" GCP), not from a lack of information (nearly parallel rays: their
#: height sigma is kilometres). Large, so that how tight a prior is hardly decides it.
POINT_SIGMA_OK_M = 1000.0


def _point_list(idx: I64, point_names: Sequence[str] | None) -> tuple[list[str], str]:
    names = [point_names[int(j)] if point_names is not None else f"point {j}" for j in idx]
    shown = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
    return names, shown


def _check_finite_blocks(h_pp: F64, point_names: Sequence[str] | None, force: bool = False) -> None:
    """Raise :class:`~blockgraph.errors.InvalidInputError` naming the points whose normal block
    is not finite, or (``force``: numpy could not decompose finite blocks) whose entries are so
    large that its algorithms overflow — before: numpy's "Eigenvalues did not converge"
    traceback (``--image-sigma 1e-300``: weights of 1e600)."""
    big = np.sqrt(np.finfo(float).max) if force else np.inf
    bad = ~(np.abs(h_pp) < big).all(axis=(1, 2))
    if force and not bad.any():
        bad = np.ones(h_pp.shape[0], dtype=bool)
    if not bad.any():
        return
    idx = np.flatnonzero(bad)
    _, shown = _point_list(idx, point_names)
    raise InvalidInputError(
        f"the normal equations of {idx.size} ground point(s) are not finite"
        + (" or too large to decompose" if force else "")
        + f": {shown}. Their observations' or priors' weights 1/sigma² overflow (a sigma far "
        f"below {MIN_SIGMA_PX:g} px or {MIN_SIGMA_M:g} m: check sigma_px, sigma_xy_m / sigma_h_m "
        "and the bias prior sigma), or their residuals are not finite"
    )


def invert_point_blocks(
    h_pp: F64, point_names: Sequence[str] | None = None, rtol: float = 1e-10, check: bool = True
) -> F64:
    """Inverses of the 3×3 point blocks ``(J, 3, 3)``; raises :class:`UnderconstrainedError` for singular ones.

    A point is singular when its smallest eigenvalue is below ``rtol`` times its largest (e.g. a
    tie point seen in one image only: one ray fixes two of its three coordinates; nearly parallel
    rays) — unless its weakest direction is still known to ``POINT_SIGMA_OK_M``: a strong prior
    on one axis (a GCP with a 1e-12 m sigma, eigenvalues 1e24 : 1) is not "not determined" — and
    when its block scaled to a unit diagonal (``D^-1/2 H D^-1/2``) is (a rank deficiency). The
    inverse is then computed in the scaled form. ``check=False`` skips the test (damped blocks are
    positive definite by construction).
    """
    if h_pp.shape[0] == 0:
        return h_pp.copy()
    _check_finite_blocks(h_pp, point_names)
    if not check:  # (damped LM blocks: plain inverses, as fast as before)
        try:
            return np.asarray(np.linalg.inv(h_pp), dtype=float)
        except np.linalg.LinAlgError:  # (a damped block is positive definite: overflow only)
            _check_finite_blocks(h_pp, point_names, force=True)
            raise
    d = np.sqrt(np.maximum(np.einsum("jii->ji", h_pp), 1e-300))
    dd = d[:, :, None] * d[:, None, :]
    h_s = h_pp / dd
    try:
        ev_s = np.linalg.eigvalsh(h_s)
    except np.linalg.LinAlgError:  # ("Eigenvalues did not converge": values near overflow)
        _check_finite_blocks(h_pp, point_names, force=True)
        raise
    bad = ~(ev_s[:, 0] > rtol * np.maximum(ev_s[:, 2], 1e-300))  # rank deficient
    out = np.full_like(h_pp, np.nan)
    ok = np.flatnonzero(~bad)
    if ok.size:
        out[ok] = np.linalg.inv(h_s[ok]) / dd[ok]
        # the raw eigenvalue ratio from the accurate ends, the largest eigenvalues of H and of its
        # inverse (within 3x: their traces; H's smallest is lost in rounding next to a 1e24 one).
        # Ill-conditioned and weak (sigma above POINT_SIGMA_OK_M) is not determined: the raw test
        # alone flagged strong priors, the scaled one alone passed nearly parallel rays along an
        # axis (near-nadir stereo, weak in height), whose weakness the scaling removes.
        tr_h = np.einsum("jii->j", h_pp[ok])
        tr_c = np.einsum("jii->j", out[ok])
        weak = ~(tr_c * tr_h * rtol < 1.0) & ~(tr_c <= POINT_SIGMA_OK_M**2)
        bad[ok[weak]] = True
    if bad.any():
        _raise_singular_points(h_pp, np.flatnonzero(bad), point_names, rtol)
    return out


#: a raw point block's smallest eigenvalue above this times its largest is real information
#: (eigvalsh is accurate to about eps·λmax; a rank deficiency comes out at ~1e-16 of it)
_REAL_EIGENVALUE = 1e3 * float(np.finfo(float).eps)


def _raise_singular_points(
    h_pp: F64, idx: I64, point_names: Sequence[str] | None, rtol: float
) -> None:
    """:class:`UnderconstrainedError` for the points ``idx`` that :func:`invert_point_blocks`
    refused, in two kinds: not determined (a rank deficiency, or a weakest direction with a sigma
    above ``POINT_SIGMA_OK_M``), and determined in every direction but weighted so far apart
    that float64 cannot resolve the weak one (before, these were "not determined by their
    observations and priors" too, GCPs with priors at ``--image-sigma 1e-6``)."""
    ev = np.linalg.eigvalsh(h_pp[idx])
    top = np.maximum(ev[:, 2], 1e-300)
    real = ev[:, 0] > _REAL_EIGENVALUE * top
    weakest_m = np.where(real, 1.0 / np.sqrt(np.where(real, ev[:, 0], 1.0)), np.inf)
    apart = real & (weakest_m <= POINT_SIGMA_OK_M)
    parts: list[str] = []
    free: list[str] = []
    if (~apart).any():
        names, shown = _point_list(idx[~apart], point_names)
        parts.append(
            f"{len(names)} ground point(s) are not determined by their observations and priors "
            f"(need two or more rays with different views, or a ground prior): {shown}"
        )
        free += [f"{n}.{c}" for n in names for c in ("E", "N", "U")]
    if apart.any():
        names, shown = _point_list(idx[apart], point_names)
        ratio = float(np.min(ev[apart, 0] / top[apart]))
        parts.append(
            f"{len(names)} ground point(s) cannot be solved in float64: their observations and "
            f"priors are weighted so far apart (eigenvalue ratio of the point's normal block down "
            f"to {ratio:.1e}, below {rtol:g}) that its weakest direction is lost in rounding: "
            f"{shown}. Typically image sigmas many orders of magnitude tighter than the ground "
            "priors' (sigma_px / --image-sigma against sigma_xy_m / sigma_h_m / --gcp-sigma-*): "
            "give realistic sigmas"
        )
        free += [f"{n}.{c}" for n in names for c in ("E", "N", "U")]
    raise UnderconstrainedError("; ".join(parts), free=free)


@dataclass(frozen=True)
class Reduced:
    """The damped reduced system ``S δb = rhs`` and what back-substitution needs."""

    s: F64
    rhs: F64
    h_pp_inv: F64
    t_blocks: F64  # T_u = E_u H_pp_j⁻¹, (U, pmax, 3)


def reduce(neq: NormalEquations, lam: float, point_names: Sequence[str] | None = None) -> Reduced:
    """Eliminate all points from the (Marquardt-damped) normal equations."""
    st = neq.structure
    db, dp = neq.diag()
    h_pp = neq.h_pp.copy()
    if lam > 0:
        h_pp[:, [0, 1, 2], [0, 1, 2]] += lam * dp
    hinv = invert_point_blocks(h_pp, point_names, check=lam <= 0)
    t_blocks = np.matmul(neq.e_blocks, hinv[st.u_point])
    s = neq.h_bb - st.reduced_matrix(t_blocks, neq.e_blocks)
    if lam > 0:
        s[np.diag_indices_from(s)] += lam * db
    tg = np.einsum("uac,uc->ua", t_blocks, neq.g_p[st.u_point])
    rhs = -neq.g_b + st.to_params(
        np.asarray(
            np.bincount(st.u_pad_ids.ravel(), weights=tg.ravel(), minlength=st.n_pad), dtype=float
        )
    )
    return Reduced(s, rhs, hinv, t_blocks)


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
    red = reduce(neq, lam, point_names)
    d_b = solve_reduced(red.s, red.rhs, backend, neq.layout.block_dims)
    if d_b is None:
        return None
    rp = neq.g_p + neq.et_matvec(d_b)
    d_p = -np.einsum("jac,jc->ja", red.h_pp_inv, rp)
    pred = -(
        float(neq.g_b @ d_b) + float(np.einsum("ja,ja->", neq.g_p, d_p))
    ) - 0.5 * neq.quadratic(d_b, d_p)
    return SchurStep(d_b, d_p, pred)

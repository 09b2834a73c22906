"""GTSAM Gaussian factor graphs from numpy linearisations (no Python callbacks inside GTSAM).

* :func:`reduced_hessian_graph`: the reduced camera system ``S x = rhs`` over the bias blocks (the
  points already eliminated in numpy) as ``gtsam.HessianFactor``\\ s: one per block (its diagonal
  block) and one per coupled pair of blocks (the off-diagonal block, zero diagonal blocks);
  GTSAM's multifrontal Cholesky eliminates it.
* :func:`jacobian_factor_graph`: every whitened factor of a linearisation as one
  ``gtsam.JacobianFactor`` on its bias and point keys — the pre-linearised form iSAM2 (issue 6)
  takes via ``gtsam.LinearContainerFactor`` instead of Python ``CustomFactor`` callbacks.

GTSAM's HessianFactor convention: ``f(x) = ½ xᵀ G x - xᵀ g + ½ f``, minimised at ``G x = g``.
GTSAM's JacobianFactor minimises ``||A x - b||²``; with the whitened ``r + J δ`` that is
``A = J, b = -r``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from numpy.typing import NDArray

from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.graphs.keys import bias_key, point_key

F64 = NDArray[np.float64]

__all__ = [
    "reduced_hessian_graph",
    "solve_gaussian_graph",
    "jacobian_factor_graph",
    "vector_values_to_arrays",
]


def reduced_hessian_graph(
    s: F64, rhs: F64, block_dims: Sequence[int], tol: float = 0.0
) -> gtsam.GaussianFactorGraph:
    """``S x = rhs`` over keys ``bias_key(g)`` as HessianFactors (see the module docstring)."""
    off = np.concatenate([[0], np.cumsum(block_dims)]).astype(int)
    nbk = len(block_dims)
    gfg = gtsam.GaussianFactorGraph()
    for a in range(nbk):
        sa = slice(off[a], off[a + 1])
        gfg.push_back(gtsam.HessianFactor(bias_key(a), s[sa, sa], rhs[sa], 0.0))
    for a in range(nbk):
        sa = slice(off[a], off[a + 1])
        for c in range(a + 1, nbk):
            sc = slice(off[c], off[c + 1])
            blk = s[sa, sc]
            if not np.any(np.abs(blk) > tol):
                continue
            pa, pc = off[a + 1] - off[a], off[c + 1] - off[c]
            gfg.push_back(
                gtsam.HessianFactor(
                    bias_key(a),
                    bias_key(c),
                    np.zeros((pa, pa)),
                    blk,
                    np.zeros(pa),
                    np.zeros((pc, pc)),
                    np.zeros(pc),
                    0.0,
                )
            )
    return gfg


def solve_gaussian_graph(gfg: gtsam.GaussianFactorGraph, block_dims: Sequence[int]) -> F64:
    """Eliminate (multifrontal, COLAMD) and return the stacked bias solution ``(nb,)``."""
    vv = gfg.optimize()
    return (
        np.concatenate(
            [np.asarray(vv.at(bias_key(g)), dtype=float).ravel() for g in range(len(block_dims))]
        )
        if block_dims
        else np.zeros(0)
    )


def jacobian_factor_graph(
    families: Sequence[LinearizedFamily], weights: Sequence[F64] | None = None
) -> gtsam.GaussianFactorGraph:
    """Every factor of the families as a JacobianFactor (rows scaled by ``sqrt(weight)``).

    Keys: ``bias_key(block_index)`` and ``point_key(point_index)``. One Python call per factor
    (the scaling and the keys are vectorised beforehand): meant for incremental updates and
    small graphs, not the batch hot path.
    """
    gfg = gtsam.GaussianFactorGraph()
    push, jacobian = gfg.push_back, gtsam.JacobianFactor
    unit: dict[int, gtsam.noiseModel.Unit] = {}
    for t, f in enumerate(families):
        if not f.size:
            continue
        w = np.ones(f.size) if weights is None else np.asarray(weights[t], dtype=float)
        sw = np.sqrt(w)
        noise = unit.setdefault(f.dim, gtsam.noiseModel.Unit.Create(f.dim))
        b_all = -f.residual * sw[:, None]
        terms = []
        if f.jac_block is not None and f.block_index is not None:
            terms.append((_keys(bias_key, f.block_index), f.jac_block * sw[:, None, None]))
        if f.jac_point is not None and f.point_index is not None:
            terms.append((_keys(point_key, f.point_index), f.jac_point * sw[:, None, None]))
        if len(terms) == 2:
            (k1, a1), (k2, a2) = terms
            for k in range(f.size):
                push(jacobian(k1[k], a1[k], k2[k], a2[k], b_all[k], noise))
        elif len(terms) == 1:
            ((k1, a1),) = terms
            for k in range(f.size):
                push(jacobian(k1[k], a1[k], b_all[k], noise))
    return gfg


def _keys(key: Callable[[int], int], index: NDArray[np.int64]) -> list[int]:
    """``[key(i) for i in index]``, one ``key`` call per distinct index."""
    uniq, inv = np.unique(index, return_inverse=True)
    table = [key(int(u)) for u in uniq]
    return [table[i] for i in inv.ravel().tolist()]


def vector_values_to_arrays(
    vv: gtsam.VectorValues, block_dims: Sequence[int], n_points: int
) -> tuple[F64, F64]:
    """``(d_b (nb,), d_p (J, 3))`` from a solution over bias and point keys."""
    d_b = (
        np.concatenate([np.asarray(vv.at(bias_key(g))).ravel() for g in range(len(block_dims))])
        if block_dims
        else np.zeros(0)
    )
    d_p = (
        np.stack([np.asarray(vv.at(point_key(j))).ravel() for j in range(n_points)])
        if n_points
        else np.zeros((0, 3))
    )
    return d_b, d_p

"""Posterior covariance of bias parameters and ground points from the reduced normal matrix.

With ``S`` the undamped reduced matrix at the optimum (final IRLS weights)::

    C_bb = σ0² · S⁻¹
    C_pp_j = σ0² · (H_pp_j⁻¹ + T_jᵀ S⁻¹ T_j),   T = E · H_pp⁻¹   (the Schur back-substitution)

``σ0² = Σ w_k ||r_k||² / redundancy`` (variance of unit weight; ``redundancy`` = number of
effectively used residual components minus unknowns). It is ≈ 1 when the a-priori sigmas are
right; ``scale=False`` reports the a-priori (σ0 = 1) covariances. Points in ENU metres (E, N, U).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from blockgraph.solvers.schur import NormalEquations, reduce

F64 = NDArray[np.float64]

__all__ = ["Covariance", "posterior_covariance"]


@dataclass(frozen=True)
class Covariance:
    """``bias (nb, nb)``, ``points (J, 3, 3)`` (already multiplied by ``scale``), and ``scale`` (σ0² or 1)."""

    bias: F64
    points: F64
    scale: float


def posterior_covariance(
    neq: NormalEquations,
    scale: float = 1.0,
    chunk_pairs: int = 200_000,
    point_names: Sequence[str] | None = None,
) -> Covariance:
    """Covariances at the normal equations ``neq`` (see the module docstring). ``point_names``
    name the points an :class:`~blockgraph.errors.UnderconstrainedError` lists (before: "point 2",
    their index)."""
    red = reduce(neq, 0.0, point_names)
    st = neq.structure
    nb = red.s.shape[0]
    if nb:
        c = scipy.linalg.cho_factor(red.s, lower=True, check_finite=False)
        cbb = scipy.linalg.cho_solve(c, np.eye(nb), check_finite=False)
        cbb = 0.5 * (cbb + cbb.T)
    else:
        cbb = np.zeros((0, 0))
    cpp = red.h_pp_inv.copy()
    jn = cpp.shape[0]
    if nb and st.n_pairs:
        add = np.zeros((jn, 9))
        for a in range(0, st.n_pairs, chunk_pairs):
            sl = slice(a, min(st.n_pairs, a + chunk_pairs))
            pu, pv = st.pair_u[sl], st.pair_v[sl]
            cblk = st.pair_blocks_slice(cbb, sl)
            x = np.matmul(np.matmul(red.t_blocks[pu].transpose(0, 2, 1), cblk), red.t_blocks[pv])
            # only u <= v is stored: the (v, u) term of an off-diagonal pair is xᵀ
            x = np.where((pu != pv)[:, None, None], x + x.transpose(0, 2, 1), x)
            g = x.reshape(-1, 9)
            j = st.u_point[pu]
            for q in range(9):
                add[:, q] += np.bincount(j, weights=g[:, q], minlength=jn)
        cpp += add.reshape(jn, 3, 3)
    return Covariance(bias=cbb * scale, points=cpp * scale, scale=scale)

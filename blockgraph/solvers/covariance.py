"""Posterior covariance of bias parameters and ground points from the reduced normal matrix.

With ``S`` the undamped reduced matrix at the optimum (final IRLS weights)::

    C_bb = σ0² · S⁻¹
    C_pp_j = σ0² · (H_pp_j⁻¹ + T_jᵀ S⁻¹ T_j),   T = E · H_pp⁻¹   (the Schur back-substitution)

``σ0² = Σ w_k ||r_k||² / redundancy`` (variance of unit weight; ``redundancy`` = number of
effectively used residual components minus unknowns). It is ≈ 1 when the a-priori sigmas are
right; ``scale=False`` reports the a-priori (σ0 = 1) covariances. Points in ENU metres (E, N, U).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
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
    neq: NormalEquations, scale: float = 1.0, chunk_points: int = 4096
) -> Covariance:
    """Covariances at the normal equations ``neq`` (see the module docstring)."""
    s, _, hinv, t, _ = reduce(neq, 0.0)
    nb = s.shape[0]
    if nb:
        c = scipy.linalg.cho_factor(s, lower=True, check_finite=False)
        cbb = scipy.linalg.cho_solve(c, np.eye(nb), check_finite=False)
        cbb = 0.5 * (cbb + cbb.T)
    else:
        cbb = np.zeros((0, 0))
    cpp = hinv.copy()
    jn = hinv.shape[0]
    tcsc = sp.csc_matrix(t)
    for a in range(0, jn, chunk_points):
        b = min(jn, a + chunk_points)
        tc = tcsc[:, 3 * a : 3 * b].toarray()  # (nb, 3c)
        if nb == 0:
            break
        y = cbb @ tc
        cpp[a:b] += np.einsum("rja,rjc->jac", tc.reshape(nb, b - a, 3), y.reshape(nb, b - a, 3))
    return Covariance(bias=cbb * scale, points=cpp * scale, scale=scale)

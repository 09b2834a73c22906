"""The one per-observation linearisation interface every factor family hands to the solvers.

A *family* is K factors of the same shape: residual dimension ``m``, optionally one ground point
(3-vector in the block's local ENU frame, metres, tangent order E, N, U) and optionally one
*parameter block* of dimension ``p`` (a bias group's theta, a pushbroom image's attitude/position
corrections, ...). Every factor's residual is **whitened** (divided by its sigma) and defined as
``r = measured - predicted`` (so ``jac = dr/dx = -L dh/dx``); the linear model is
``r(x ⊕ δ) ≈ r + J δ`` with the ⊕ of the variable (plain addition for all variables here).

The solvers (:mod:`blockgraph.solvers.schur`) only see this structure: they never call a sensor
model. iSAM2 (issue 6) can turn the same arrays into ``gtsam.JacobianFactor``\\ s
(:func:`blockgraph.graphs.linear.jacobian_factor_graph`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["LinearizedFamily"]


@dataclass(frozen=True)
class LinearizedFamily:
    """K whitened residuals of dimension m and their Jacobians.

    * ``name``: family name (``"rpc"``, ``"gcp"``, ``"bias_prior"``) for reports;
    * ``residual (K, m)``: whitened ``measured - predicted``;
    * ``point_index (K,)`` and ``jac_point (K, m, 3)``, or both None;
    * ``block_index (K,)`` (global parameter-block index) and ``jac_block (K, m, p)``, or both None;
    * ``robust``: whether the robust loss applies (priors on parameters: False);
    * ``valid (K,)``: False where the model could not be evaluated (the rows are then zero).
    """

    name: str
    residual: F64
    point_index: I64 | None = None
    jac_point: F64 | None = None
    block_index: I64 | None = None
    jac_block: F64 | None = None
    robust: bool = True
    valid: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        r = self.residual
        if r.ndim != 2:
            raise InvalidInputError(f"family {self.name!r}: residual must be (K, m), got {r.shape}")
        k, m = r.shape
        if (self.point_index is None) != (self.jac_point is None):
            raise InvalidInputError(f"family {self.name!r}: point_index and jac_point go together")
        if (self.block_index is None) != (self.jac_block is None):
            raise InvalidInputError(f"family {self.name!r}: block_index and jac_block go together")
        if self.jac_point is not None and self.jac_point.shape != (k, m, 3):
            raise InvalidInputError(
                f"family {self.name!r}: jac_point must be ({k}, {m}, 3), got {self.jac_point.shape}"
            )
        if self.jac_block is not None and (
            self.jac_block.ndim != 3 or self.jac_block.shape[:2] != (k, m)
        ):
            raise InvalidInputError(
                f"family {self.name!r}: jac_block must be ({k}, {m}, p), got {self.jac_block.shape}"
            )

    @property
    def size(self) -> int:
        return int(self.residual.shape[0])

    @property
    def dim(self) -> int:
        return int(self.residual.shape[1])

    @property
    def block_dim(self) -> int:
        return 0 if self.jac_block is None else int(self.jac_block.shape[2])

    def norms(self) -> F64:
        """Whitened residual norm per factor, ``(K,)``."""
        return np.sqrt(np.einsum("km,km->k", self.residual, self.residual))

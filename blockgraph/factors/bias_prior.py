"""Weak priors on bias parameters (regularisation for blocks with too little control).

For bias group g with prior mean ``mu_g`` (px, theta order) and sigmas ``sigma_g`` (px)::

    residual_g = (mu_g - theta_g) / sigma_g              # whitened, theta order

Jacobian ``-diag(1/sigma_g)``. Never robust. The GTSAM form is the built-in
``gtsam.PriorFactorVector``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.linearized import LinearizedFamily

F64 = NDArray[np.float64]

__all__ = ["BiasPrior"]


@dataclass(frozen=True)
class BiasPrior:
    """Priors on some bias groups: ``groups`` (indices), ``means`` and ``sigmas`` (per group, theta order, px)."""

    groups: tuple[int, ...]
    means: tuple[F64, ...]
    sigmas: tuple[F64, ...]

    def __post_init__(self) -> None:
        if not (len(self.groups) == len(self.means) == len(self.sigmas)):
            raise InvalidInputError("BiasPrior: groups, means and sigmas must have the same length")
        means = tuple(np.asarray(m, dtype=float).ravel() for m in self.means)
        sigmas = tuple(
            np.broadcast_to(np.asarray(s, dtype=float), m.shape).copy()
            for s, m in zip(self.sigmas, means, strict=False)
        )
        for g, m, s in zip(self.groups, means, sigmas, strict=False):
            if not (np.isfinite(m).all() and np.isfinite(s).all() and (s > 0).all()):
                raise InvalidInputError(
                    f"BiasPrior on group {g}: means must be finite and sigmas positive"
                )
        object.__setattr__(self, "groups", tuple(int(g) for g in self.groups))
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "sigmas", sigmas)

    @classmethod
    def weak(cls, n_params: Sequence[int], sigma_px: float = 10.0) -> BiasPrior:
        """A zero-mean prior of ``sigma_px`` on every parameter of every group (sizes ``n_params``)."""
        return cls(
            groups=tuple(range(len(n_params))),
            means=tuple(np.zeros(p) for p in n_params),
            sigmas=tuple(np.full(p, float(sigma_px)) for p in n_params),
        )

    def linearize(
        self, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> list[LinearizedFamily]:
        """One family per parameter dimension present (block index = group index)."""
        by_dim: dict[int, list[int]] = {}
        for q, m in enumerate(self.means):
            by_dim.setdefault(m.shape[0], []).append(q)
        fams = []
        for p, qs in by_dim.items():
            g = np.array([self.groups[q] for q in qs], dtype=np.int64)
            mu = np.stack([self.means[q] for q in qs])
            sg = np.stack([self.sigmas[q] for q in qs])
            th = np.stack([np.asarray(thetas[self.groups[q]], dtype=float) for q in qs])
            r = (mu - th) / sg
            jb = None
            if jacobians:
                jb = np.zeros((len(qs), p, p))
                jb[:, np.arange(p), np.arange(p)] = -1.0 / sg
            fams.append(
                LinearizedFamily(
                    name="bias_prior",
                    residual=r,
                    block_index=g if jacobians else None,
                    jac_block=jb,
                    robust=False,
                )
            )
        return fams

    def gtsam_factors(self, bias_key) -> list:
        """Built-in ``gtsam.PriorFactorVector`` per group; ``bias_key(g)`` gives the GTSAM key."""
        import gtsam

        return [
            gtsam.PriorFactorVector(bias_key(g), m, gtsam.noiseModel.Diagonal.Sigmas(s))
            for g, m, s in zip(self.groups, self.means, self.sigmas, strict=False)
        ]

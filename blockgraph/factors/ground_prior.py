"""Ground priors (GCPs): a surveyed point with per-point horizontal/vertical sigmas.

For GCP q on ground point j::

    residual_q = (X_surveyed_q - X_j) / (sigma_xy_q, sigma_xy_q, sigma_h_q)     # whitened, order E, N, U

with ``X`` in the block's local ENU frame (metres, tangent order E, N, U). The Jacobian is
``-diag(1/sigma)``. The robust loss (Tukey by default) applies to the 3-D whitened norm, so a GCP
whose survey is a blunder is down-weighted as a whole while its image observations still tie.
The GTSAM form is the built-in ``gtsam.PriorFactorPoint3`` with a diagonal noise model (optionally
wrapped in a robust model), so no Python callback is involved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.linearized import LinearizedFamily

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["GroundPrior"]


@dataclass(frozen=True)
class GroundPrior:
    """Q ground priors: ``point_index (Q,)``, ``points_enu (Q, 3)``, ``sigma_xy_m (Q,)``, ``sigma_h_m (Q,)``."""

    point_index: I64
    points_enu: F64
    sigma_xy_m: F64
    sigma_h_m: F64

    def __post_init__(self) -> None:
        pj = np.atleast_1d(np.asarray(self.point_index, dtype=np.int64))
        q = pj.shape[0]
        pts = np.asarray(self.points_enu, dtype=float).reshape(q, 3)
        sxy = np.broadcast_to(np.asarray(self.sigma_xy_m, dtype=float), (q,)).copy()
        sh = np.broadcast_to(np.asarray(self.sigma_h_m, dtype=float), (q,)).copy()
        if not np.isfinite(pts).all():
            raise InvalidInputError(
                f"GCP {int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])}: surveyed coordinates are not finite"
            )
        if not (
            (sxy > 0).all() and (sh > 0).all() and np.isfinite(sxy).all() and np.isfinite(sh).all()
        ):
            raise InvalidInputError("GCP sigmas must be positive and finite")
        if np.unique(pj).size != q:
            raise InvalidInputError("GroundPrior: a point has more than one prior")
        for name, arr in (
            ("point_index", pj),
            ("points_enu", pts),
            ("sigma_xy_m", sxy),
            ("sigma_h_m", sh),
        ):
            object.__setattr__(self, name, arr)

    @property
    def size(self) -> int:
        return int(self.point_index.shape[0])

    @property
    def sigmas_enu(self) -> F64:
        """Per-GCP sigmas ``(Q, 3)`` in E, N, U order."""
        return np.stack([self.sigma_xy_m, self.sigma_xy_m, self.sigma_h_m], axis=1)

    def subset(self, keep: ArrayLike) -> GroundPrior:
        """Priors whose rows are selected by a boolean mask or index array."""
        k = np.asarray(keep)
        return GroundPrior(
            self.point_index[k], self.points_enu[k], self.sigma_xy_m[k], self.sigma_h_m[k]
        )

    def residual_m(self, points_enu: ArrayLike) -> F64:
        """``surveyed - current`` in metres, ``(Q, 3)``."""
        return self.points_enu - np.asarray(points_enu, dtype=float)[self.point_index]

    def linearize(self, points_enu: ArrayLike, *, jacobians: bool = True) -> LinearizedFamily:
        s = self.sigmas_enu
        r = self.residual_m(points_enu) / s
        jp = None
        if jacobians:
            jp = np.zeros((self.size, 3, 3))
            jp[:, [0, 1, 2], [0, 1, 2]] = -1.0 / s
        return LinearizedFamily(
            name="gcp",
            residual=r,
            point_index=self.point_index if jacobians else None,
            jac_point=jp,
            robust=True,
        )

    def gtsam_factors(self, point_key, robust_threshold: float | None = None) -> list:
        """Built-in ``gtsam.PriorFactorPoint3`` per GCP; ``point_key(j)`` gives the GTSAM key.

        With ``robust_threshold`` the noise model is wrapped in a Tukey m-estimator.
        """
        import gtsam

        out = []
        for q in range(self.size):
            noise: gtsam.noiseModel.Base = gtsam.noiseModel.Diagonal.Sigmas(self.sigmas_enu[q])
            if robust_threshold is not None:
                noise = gtsam.noiseModel.Robust.Create(
                    gtsam.noiseModel.mEstimator.Tukey.Create(robust_threshold), noise
                )
            out.append(
                gtsam.PriorFactorPoint3(
                    point_key(int(self.point_index[q])), gtsam.Point3(*self.points_enu[q]), noise
                )
            )
        return out

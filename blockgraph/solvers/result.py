"""The typed result of an adjustment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.factors.bias import BiasModel
from blockgraph.factors.robust import RobustLoss
from blockgraph.solvers.lm import Termination

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

__all__ = ["AdjustmentResult", "BiasEstimate", "BlockSolution", "StageReport", "Timing"]


@dataclass(frozen=True)
class BiasEstimate:
    """One bias group's parameters (px, :class:`BiasModel` order) and posterior sigmas (px)."""

    group: str
    model: BiasModel
    names: tuple[str, ...]
    values: F64
    sigmas: F64

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{param: (value, sigma)}``."""
        return {
            n: (float(v), float(s))
            for n, v, s in zip(self.names, self.values, self.sigmas, strict=False)
        }


@dataclass(frozen=True)
class StageReport:
    """One IRLS stage: its loss, threshold, LM termination, iterations and costs."""

    loss: RobustLoss
    threshold: float
    termination: Termination
    iterations: int
    initial_cost: float
    final_cost: float


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds: total, linearisation (incl. cost evaluations), reduced solves, covariance."""

    total_s: float
    linearize_s: float
    solve_s: float
    covariance_s: float


@dataclass(frozen=True, kw_only=True)
class BlockSolution:
    """What every batch solve of a block reports, whatever its sensor parameters (the base of
    :class:`AdjustmentResult` and of
    :class:`~blockgraph.solvers.pushbroom.PushbroomSolution`).

    Costs are the robust cost ``Σ rho`` of the stage they belong to (``initial_cost``: first stage
    at the start; ``final_cost``: last stage at the end). Observation arrays follow the problem's
    observation order (K); GCP arrays the problem's GCP order (Q); points the problem's order (J).

    * ``residuals_px (K, 2)``: measured - predicted (col, row) through the adjusted model;
      ``residuals_whitened (K, 2)`` divided by sigma; ``weights (K,)`` final IRLS weights;
      ``outliers (K,)``;
    * ``gcp_residuals_m (Q, 3)`` surveyed - adjusted (E, N, U), ``gcp_weights``, ``gcp_outliers``;
    * ``points_enu (J, 3)``, ``points_cov_enu (J, 3, 3)``, ``points_sigma_enu (J, 3)`` (E, N, U
      metres); ``points_lonlath (J, 3)`` (lon_deg, lat_deg, h_m) via the block's LocalFrame;
      ``points_sigma_lonlath_m`` is not given: use ENU sigmas (east ≈ lon, north ≈ lat, up = h);
    * ``sigma0_squared`` and ``redundancy``; covariances are scaled by ``covariance_scale``
      (σ0² or 1).

    Fields are keyword-only (the subclasses add their parameter estimates).
    """

    termination: Termination
    iterations: int
    initial_cost: float
    final_cost: float
    stages: tuple[StageReport, ...]
    residuals_px: F64
    residuals_whitened: F64
    weights: F64
    outliers: B
    gcp_residuals_m: F64
    gcp_weights: F64
    gcp_outliers: B
    point_names: tuple[str, ...]
    points_enu: F64
    points_cov_enu: F64
    points_sigma_enu: F64
    points_lonlath: F64
    sigma0_squared: float
    redundancy: int
    covariance_scale: float
    timing: Timing

    @property
    def converged(self) -> bool:
        return self.termination.converged

    @property
    def rms_px(self) -> float:
        """Radial RMS of image residuals over inlier observations."""
        r = self.residuals_px[~self.outliers]
        return float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if r.size else float("nan")


@dataclass(frozen=True, kw_only=True)
class AdjustmentResult(BlockSolution):
    """Outcome of :func:`blockgraph.solvers.adjust.adjust` (the fields of :class:`BlockSolution`
    plus the RPC bias estimates).

    * ``bias``: one :class:`BiasEstimate` per group; ``image_group (I,)`` maps images to groups;
    * ``bias_covariance (nb, nb)``;
    * ``weak_parameters``: bias parameters of weakly determined directions (see
      :func:`~blockgraph.solvers.rank.check_determined`), empty for a well-conditioned block.
    """

    bias: tuple[BiasEstimate, ...]
    image_names: tuple[str, ...]
    image_group: NDArray[np.int64]
    bias_covariance: F64
    weak_parameters: tuple[str, ...] = ()

    @property
    def thetas(self) -> tuple[F64, ...]:
        return tuple(b.values for b in self.bias)

    def image_bias(self, image: int | str) -> BiasEstimate:
        """The bias estimate of an image (by index or name); shared by every image of its group."""
        i = self.image_names.index(image) if isinstance(image, str) else int(image)
        return self.bias[int(self.image_group[i])]

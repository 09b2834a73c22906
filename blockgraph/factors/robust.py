"""Robust losses (M-estimators) on whitened residual norms, and the IRLS stage schedule.

For a factor with whitened residual vector ``r`` the robust argument is ``s = ||r||`` (the 2-D
norm for an image observation, 3-D for a GCP prior), as GTSAM's robust noise models do. With
threshold ``c`` (in units of the whitened residual, i.e. of sigma)::

    L2     rho = s²/2                                   w = 1
    HUBER  rho = s²/2 (s <= c),  c·s - c²/2 (s > c)     w = 1 (s <= c),  c/s (s > c)
    TUKEY  rho = c²/6 · (1 - (1 - (s/c)²)³) (s <= c),   w = (1 - (s/c)²)² (s <= c),  0 (s > c)
           c²/6 (s > c)

IRLS minimises ``Σ rho(s)`` by weighted least squares with ``w = rho'(s)/s``. Redescending Tukey
converges to a wrong local minimum from a poor start (measured: a 22 px start), so the default
:class:`RobustSchedule` runs L2 → Huber → Tukey, each stage starting from the previous optimum.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, closest_key_hint

F64 = NDArray[np.float64]

__all__ = [
    "RobustLoss",
    "RobustStage",
    "RobustSchedule",
    "robust_rho",
    "robust_weight",
    "TUKEY_C",
    "HUBER_C",
]

#: 95 % Gaussian efficiency constants.
TUKEY_C = 4.685
HUBER_C = 1.345


class RobustLoss(Enum):
    """The loss applied to whitened residual norms (the satellite, pushbroom and frame engines)."""

    L2 = "none"
    NONE = "none"  #: alias of L2 (plain least squares)
    HUBER = "huber"
    TUKEY = "tukey"

    @classmethod
    def parse(cls, text: str) -> RobustLoss:
        key = text.strip().lower()
        if key == "l2":
            return cls.L2
        for m in cls:
            if m.value == key:
                return m
        raise InvalidInputError(
            f"unknown robust loss {text!r}; expected one of {[m.value for m in cls]}"
            + closest_key_hint(key, [m.value for m in cls])
        )


def robust_rho(loss: RobustLoss, s: ArrayLike, c: float) -> F64:
    """Loss ``rho(s)`` for residual norms ``s`` (whitened), same shape."""
    s = np.asarray(s, dtype=float)
    if loss is RobustLoss.L2:
        return 0.5 * s * s
    if loss is RobustLoss.HUBER:
        return np.where(s <= c, 0.5 * s * s, c * s - 0.5 * c * c)
    t = np.minimum(s / c, 1.0)
    return (c * c / 6.0) * (1.0 - (1.0 - t * t) ** 3)


def robust_weight(loss: RobustLoss, s: ArrayLike, c: float) -> F64:
    """IRLS weight ``rho'(s)/s`` for residual norms ``s``, same shape."""
    s = np.asarray(s, dtype=float)
    if loss is RobustLoss.L2:
        return np.ones_like(s)
    if loss is RobustLoss.HUBER:
        with np.errstate(divide="ignore"):
            return np.where(s <= c, 1.0, c / np.maximum(s, 1e-300))
    t = s / c
    return np.where(t < 1.0, (1.0 - t * t) ** 2, 0.0)


@dataclass(frozen=True)
class RobustStage:
    """One IRLS stage: a loss and its threshold (whitened units)."""

    loss: RobustLoss
    threshold: float = TUKEY_C

    def __post_init__(self) -> None:
        if not isinstance(self.loss, RobustLoss):
            raise InvalidInputError(f"RobustStage.loss must be a RobustLoss, got {self.loss!r}")
        if not (np.isfinite(self.threshold) and self.threshold > 0):
            raise InvalidInputError(f"RobustStage.threshold must be positive, got {self.threshold}")

    def rho(self, s: ArrayLike) -> F64:
        return robust_rho(self.loss, s, self.threshold)

    def weight(self, s: ArrayLike) -> F64:
        return robust_weight(self.loss, s, self.threshold)


@dataclass(frozen=True)
class RobustSchedule:
    """Stages run in order, each to convergence; the last stage's weights define the outliers.

    A factor is flagged an outlier when its final whitened norm exceeds ``outlier_threshold``
    (default: the last stage's threshold for Tukey — exactly where its weight reaches zero —,
    4.685 for a final Huber stage, never for L2).
    """

    stages: tuple[RobustStage, ...]
    outlier_threshold: float | None = None

    def __post_init__(self) -> None:
        if not self.stages:
            raise InvalidInputError("RobustSchedule needs at least one stage")

    @classmethod
    def none(cls) -> RobustSchedule:
        """Plain least squares (no outlier is ever flagged unless ``outlier_threshold`` is given)."""
        return cls((RobustStage(RobustLoss.L2),))

    @classmethod
    def huber(cls, threshold: float = HUBER_C) -> RobustSchedule:
        return cls((RobustStage(RobustLoss.L2), RobustStage(RobustLoss.HUBER, threshold)))

    @classmethod
    def tukey(cls, threshold: float = TUKEY_C, huber_threshold: float = HUBER_C) -> RobustSchedule:
        """The default: L2, then Huber, then Tukey (threshold 4.685 on whitened residuals)."""
        return cls(
            (
                RobustStage(RobustLoss.L2),
                RobustStage(RobustLoss.HUBER, huber_threshold),
                RobustStage(RobustLoss.TUKEY, threshold),
            )
        )

    @classmethod
    def from_loss(cls, loss: RobustLoss, threshold: float | None = None) -> RobustSchedule:
        if loss is RobustLoss.L2:
            return cls.none()
        if loss is RobustLoss.HUBER:
            return cls.huber(HUBER_C if threshold is None else threshold)
        return cls.tukey(TUKEY_C if threshold is None else threshold)

    @property
    def final(self) -> RobustStage:
        return self.stages[-1]

    def outliers(self, s: ArrayLike) -> NDArray[np.bool_]:
        """Outlier flags for final whitened norms ``s``."""
        s = np.asarray(s, dtype=float)
        if self.outlier_threshold is not None:
            return s > self.outlier_threshold
        if self.final.loss is RobustLoss.L2:
            return np.zeros(s.shape, dtype=bool)
        if self.final.loss is RobustLoss.HUBER:
            # Huber's threshold marks where down-weighting starts (about 40 % of 2-D residuals
            # exceed 1.345), not where an observation is a blunder.
            return s > TUKEY_C
        return s > self.final.threshold

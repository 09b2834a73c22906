"""Correction parameters of a pushbroom model: what an adjustment (issue 4) estimates.

A :class:`PushbroomCorrection` is applied by :class:`~blockgraph.sensors.pushbroom.model.PushbroomModel`
on top of the vendor (or simulated) geometry; the identity correction leaves the model unchanged.
All terms are expressed in the **orbital frame** ``O(t)`` built from the *uncorrected* ephemeris
(see :func:`~blockgraph.sensors.pushbroom.attitude.orbital_frame_ecef`), so that roll/pitch/yaw
and along/across/radial mean the same for every sensor, whatever the vendor's body frame:

* attitude: ``ecef_from_body' = O @ Rz(dyaw) Ry(dpitch) Rx(droll) @ O^T @ ecef_from_body``, with
  ``(droll, dpitch, dyaw)(tau) = attitude_coeffs_rad @ [1, tau, tau^2, ...]``;
* position: ``S' = S + along * x_orb + across * y_orb + radial * (-z_orb)`` (radial positive
  *up*, away from the body centre), ``(along, across, radial)(tau) = position_coeffs_m @ [1, tau, ...]``;
* look angles: both camera-frame tangents are multiplied by ``1 + look_angle_scale`` (a focal
  length error: ``f' = f / (1 + look_angle_scale)``).

``tau = (t - time_ref_s) / time_scale_s``; :meth:`PushbroomModel.identity_correction` picks the
image's mid time and half duration so that coefficients of every order have comparable effects.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]

__all__ = ["PushbroomCorrection"]

_ATT = ("roll", "pitch", "yaw")
_POS = ("along", "across", "radial")


def _coeffs(name: str, value: ArrayLike) -> F64:
    c = np.asarray(value, dtype=float)
    if c.ndim == 1 and c.size == 3:
        c = c[:, None]
    if c.ndim != 2 or c.shape[0] != 3 or c.shape[1] < 1 or not np.isfinite(c).all():
        raise InvalidInputError(
            f"PushbroomCorrection.{name} must be finite with shape (3, order+1), got shape {c.shape}"
        )
    return c


@dataclass(frozen=True)
class PushbroomCorrection:
    """Attitude and position polynomials in the orbital frame, plus a look-angle scale.

    ``attitude_coeffs_rad (3, Ka)``: rows droll, dpitch, dyaw; ``position_coeffs_m (3, Kp)``: rows
    along, across, radial; column k multiplies ``tau**k``. Defaults are zero (identity).
    """

    attitude_coeffs_rad: F64 = field(default_factory=lambda: np.zeros((3, 1)))
    position_coeffs_m: F64 = field(default_factory=lambda: np.zeros((3, 1)))
    look_angle_scale: float = 0.0
    time_ref_s: float = 0.0
    time_scale_s: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "attitude_coeffs_rad", _coeffs("attitude_coeffs_rad", self.attitude_coeffs_rad)
        )
        object.__setattr__(
            self, "position_coeffs_m", _coeffs("position_coeffs_m", self.position_coeffs_m)
        )
        for name in ("look_angle_scale", "time_ref_s", "time_scale_s"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InvalidInputError(f"PushbroomCorrection.{name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        if self.time_scale_s <= 0:
            raise InvalidInputError(
                f"PushbroomCorrection.time_scale_s must be positive, got {self.time_scale_s}"
            )
        if self.look_angle_scale <= -1:
            raise InvalidInputError(
                f"PushbroomCorrection.look_angle_scale must be > -1, got {self.look_angle_scale}"
            )

    # ------------------------------------------------------------------ structure
    @property
    def attitude_order(self) -> int:
        return self.attitude_coeffs_rad.shape[1] - 1

    @property
    def position_order(self) -> int:
        return self.position_coeffs_m.shape[1] - 1

    @property
    def is_identity(self) -> bool:
        return not (
            self.attitude_coeffs_rad.any() or self.position_coeffs_m.any() or self.look_angle_scale
        )

    @classmethod
    def identity(
        cls,
        time_ref_s: float = 0.0,
        time_scale_s: float = 1.0,
        attitude_order: int = 0,
        position_order: int = 0,
    ) -> PushbroomCorrection:
        if attitude_order < 0 or position_order < 0:
            raise InvalidInputError(
                f"PushbroomCorrection orders must be >= 0, got {attitude_order}, {position_order}"
            )
        return cls(
            np.zeros((3, attitude_order + 1)),
            np.zeros((3, position_order + 1)),
            0.0,
            time_ref_s,
            time_scale_s,
        )

    # ------------------------------------------------------------------ parameter vector
    def parameter_names(self) -> list[str]:
        """Names of :meth:`to_vector` entries: ``roll_0, pitch_0, yaw_0, roll_1, …, along_0, …, look_scale``."""
        names = [f"{a}_{k}" for k in range(self.attitude_order + 1) for a in _ATT]
        names += [f"{p}_{k}" for k in range(self.position_order + 1) for p in _POS]
        return names + ["look_scale"]

    def to_vector(self) -> F64:
        """Flat parameters (rad, m, unitless) in :meth:`parameter_names` order."""
        return np.concatenate(
            [
                self.attitude_coeffs_rad.T.ravel(),
                self.position_coeffs_m.T.ravel(),
                [self.look_angle_scale],
            ]
        )

    def with_vector(self, vector: ArrayLike) -> PushbroomCorrection:
        """A correction of the same orders and time frame with parameters ``vector``."""
        v = np.asarray(vector, dtype=float).ravel()
        na, npos = 3 * (self.attitude_order + 1), 3 * (self.position_order + 1)
        if v.size != na + npos + 1:
            raise InvalidInputError(
                f"PushbroomCorrection.with_vector: expected {na + npos + 1} values, got {v.size}"
            )
        return replace(
            self,
            attitude_coeffs_rad=v[:na].reshape(-1, 3).T,
            position_coeffs_m=v[na : na + npos].reshape(-1, 3).T,
            look_angle_scale=float(v[-1]),
        )

    # ------------------------------------------------------------------ evaluation
    def _tau(self, time_s: F64) -> F64:
        return (np.asarray(time_s, dtype=float) - self.time_ref_s) / self.time_scale_s

    @staticmethod
    def _poly(coeffs: F64, tau: F64) -> F64:
        out = np.zeros((3, tau.size))
        for k in range(coeffs.shape[1] - 1, -1, -1):
            out = out * tau[None, :] + coeffs[:, k : k + 1]
        return out

    def attitude_rpy_at(self, time_s: ArrayLike) -> F64:
        """``(droll, dpitch, dyaw)`` in rad, shape ``(3, N)``."""
        return self._poly(
            self.attitude_coeffs_rad, np.atleast_1d(self._tau(np.asarray(time_s, dtype=float)))
        )

    def position_offset_at(self, time_s: ArrayLike) -> F64:
        """``(along, across, radial)`` in m, shape ``(3, N)``."""
        return self._poly(
            self.position_coeffs_m, np.atleast_1d(self._tau(np.asarray(time_s, dtype=float)))
        )

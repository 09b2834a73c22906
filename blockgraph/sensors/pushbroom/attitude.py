"""Attitude: the rotation ``ecef_from_body(t)`` of the satellite body frame, two ways.

* :class:`QuaternionAttitude` — sampled unit quaternions, **scalar first** ``(w, x, y, z)``,
  each the rotation that maps body-frame vectors to ECEF (``v_ecef = R(q) @ v_body``, active,
  Hamilton product). Interpolated by slerp between the two samples around ``t``. Readers convert
  vendor orders (DigitalGlobe: scalar last; Pleiades: Q0 scalar) and directions to this one.
* :class:`PolynomialQuaternionAttitude` — quaternion components as polynomials of normalised
  time, normalised after evaluation (the Pleiades DIMAP ``Sensor_Attitudes`` model);
* :class:`OrbitalAttitude` — roll/pitch/yaw relative to the **orbital frame** built from the
  ephemeris S(t), V(t) (the LAPAN-A4 formulation), each a polynomial in normalised time plus
  optional sinusoidal jitter.

Orbital frame (:func:`orbital_frame_ecef`), columns of ``ecef_from_orbital``::

    z_orb = -S / |S|                 (towards the body centre: nadir)
    y_orb = (z_orb x V) / |z_orb x V| (minus the orbit normal)
    x_orb = y_orb x z_orb            (in the orbit plane, ~ along the ground-relative velocity)

``S, V`` are body-fixed (ECEF), so x_orb follows the ground-relative velocity (a yaw-steered
frame). Roll is about x (across-track tilt), pitch about y (along-track tilt, positive =
looking forward), yaw about z::

    orbital_from_body = Rz(yaw) @ Ry(pitch) @ Rx(roll)

with right-handed active rotations ``Rx(a) = [[1,0,0],[0,c,-s],[0,s,c]]`` etc., so that body +z
tilts towards +x_orb by ``pitch`` and towards -y_orb by ``roll``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.pushbroom.ephemeris import Ephemeris

F64 = NDArray[np.float64]

__all__ = [
    "QuaternionAttitude",
    "OrbitalAttitude",
    "PolynomialQuaternionAttitude",
    "orbital_frame_ecef",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "rotation_from_rpy",
    "QUATERNION_NORM_TOL",
]

#: Relative tolerance on |q| - 1 accepted in input quaternions before they are renormalised.
QUATERNION_NORM_TOL = 1e-6


def rotation_from_quaternion(q_wxyz: ArrayLike) -> F64:
    """Rotation matrices ``(N,3,3)`` of unit quaternions ``(N,4)`` ``(w, x, y, z)``."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=float))
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quaternion_from_rotation(rot: ArrayLike) -> F64:
    """Unit quaternions ``(N,4)`` ``(w,x,y,z)`` with ``w >= 0`` of rotation matrices ``(N,3,3)``."""
    r = np.asarray(rot, dtype=float).reshape(-1, 3, 3)
    tr = np.trace(r, axis1=1, axis2=2)
    cand = np.stack(
        [
            np.stack(
                [1 + tr, r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]],
                -1,
            ),
            np.stack(
                [
                    r[:, 2, 1] - r[:, 1, 2],
                    1 + 2 * r[:, 0, 0] - tr,
                    r[:, 0, 1] + r[:, 1, 0],
                    r[:, 0, 2] + r[:, 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    r[:, 0, 2] - r[:, 2, 0],
                    r[:, 0, 1] + r[:, 1, 0],
                    1 + 2 * r[:, 1, 1] - tr,
                    r[:, 1, 2] + r[:, 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    r[:, 1, 0] - r[:, 0, 1],
                    r[:, 0, 2] + r[:, 2, 0],
                    r[:, 1, 2] + r[:, 2, 1],
                    1 + 2 * r[:, 2, 2] - tr,
                ],
                -1,
            ),
        ],
        axis=1,
    )  # (N, 4 candidates, 4)
    diag = np.stack(
        [1 + tr, 1 + 2 * r[:, 0, 0] - tr, 1 + 2 * r[:, 1, 1] - tr, 1 + 2 * r[:, 2, 2] - tr], -1
    )
    best = np.argmax(diag, axis=1)
    q = cand[np.arange(r.shape[0]), best]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def rotation_from_rpy(roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike) -> F64:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` for N angle triples, shape ``(N,3,3)``."""
    r, p, y = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(a, dtype=float)) for a in (roll_rad, pitch_rad, yaw_rad))
    )
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    m = np.empty(r.shape + (3, 3))
    m[..., 0, 0] = cy * cp
    m[..., 0, 1] = cy * sp * sr - sy * cr
    m[..., 0, 2] = cy * sp * cr + sy * sr
    m[..., 1, 0] = sy * cp
    m[..., 1, 1] = sy * sp * sr + cy * cr
    m[..., 1, 2] = sy * sp * cr - cy * sr
    m[..., 2, 0] = -sp
    m[..., 2, 1] = cp * sr
    m[..., 2, 2] = cp * cr
    return m


def orbital_frame_ecef(positions_m: ArrayLike, velocities_m_s: ArrayLike) -> F64:
    """``ecef_from_orbital (N,3,3)``: columns x_orb, y_orb, z_orb (see module docstring)."""
    s = np.atleast_2d(np.asarray(positions_m, dtype=float))
    v = np.atleast_2d(np.asarray(velocities_m_s, dtype=float))
    z = -s / np.linalg.norm(s, axis=1, keepdims=True)
    y = np.cross(z, v)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _poly_eval(coeffs: F64, tau: F64) -> F64:
    """Evaluate ``coeffs (3,K)`` (increasing powers) at ``tau (N,)`` -> ``(3,N)``."""
    out = np.zeros((coeffs.shape[0], tau.size))
    for k in range(coeffs.shape[1] - 1, -1, -1):
        out = out * tau[None, :] + coeffs[:, k : k + 1]
    return out


@dataclass(frozen=True)
class QuaternionAttitude:
    """Sampled ``ecef_from_body`` quaternions, slerp-interpolated; NaN outside the sample span.

    ``times_s (M,)`` strictly increasing; ``quaternions_wxyz (M,4)`` unit norm within
    :data:`QUATERNION_NORM_TOL` (then renormalised). Signs are made continuous (q and -q are the
    same rotation) so that slerp takes the short way.
    """

    times_s: F64
    quaternions_wxyz: F64

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        q = np.asarray(self.quaternions_wxyz, dtype=float).copy()
        if t.ndim != 1 or t.size < 2:
            raise InvalidInputError(
                f"QuaternionAttitude.times_s must be 1-D with at least 2 samples, got shape {t.shape}"
            )
        if q.shape != (t.size, 4):
            raise InvalidInputError(
                f"QuaternionAttitude.quaternions_wxyz must have shape ({t.size}, 4), got {q.shape}"
            )
        if not (np.isfinite(t).all() and np.isfinite(q).all()):
            raise InvalidInputError("QuaternionAttitude times and quaternions must be finite")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise InvalidInputError(
                f"QuaternionAttitude.times_s must be strictly increasing (non-monotonic at sample {k + 1}: {t[k]} then {t[k + 1]})"
            )
        norms = np.linalg.norm(q, axis=1)
        bad = np.abs(norms - 1.0) > QUATERNION_NORM_TOL
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InvalidInputError(
                f"QuaternionAttitude.quaternions_wxyz: quaternion {k} is not normalised (|q| = {norms[k]:.9f}, expected 1 within {QUATERNION_NORM_TOL})"
            )
        q /= norms[:, None]
        for k in range(1, q.shape[0]):
            if np.dot(q[k], q[k - 1]) < 0:
                q[k] = -q[k]
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "quaternions_wxyz", q)

    @property
    def time_span_s(self) -> tuple[float, float]:
        return float(self.times_s[0]), float(self.times_s[-1])

    def covers(self, t_start_s: float, t_end_s: float) -> bool:
        return bool(self.times_s[0] <= t_start_s and t_end_s <= self.times_s[-1])

    def quaternion_at(self, time_s: ArrayLike) -> F64:
        """Slerp-interpolated ``(N,4)`` quaternions; NaN outside the sample span."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        ts, q = self.times_s, self.quaternions_wxyz
        k = np.clip(np.searchsorted(ts, t) - 1, 0, ts.size - 2)
        s = np.nan_to_num((t - ts[k]) / (ts[k + 1] - ts[k]))[:, None]
        q0, q1 = q[k], q[k + 1]
        cos_om = np.clip(np.sum(q0 * q1, axis=1, keepdims=True), -1.0, 1.0)
        om = np.arccos(cos_om)
        sin_om = np.sin(om)
        small = sin_om < 1e-9
        safe = np.where(small, 1.0, sin_om)
        w0 = np.where(small, 1.0 - s, np.sin((1.0 - s) * om) / safe)
        w1 = np.where(small, s, np.sin(s * om) / safe)
        out = w0 * q0 + w1 * q1
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        out[~((t >= ts[0]) & (t <= ts[-1]))] = np.nan
        return out

    def ecef_from_body(self, time_s: ArrayLike, ephemeris: Ephemeris | None = None) -> F64:
        """Rotations ``(N,3,3)`` (``ephemeris`` is unused: the quaternions are absolute)."""
        return rotation_from_quaternion(self.quaternion_at(time_s))


@dataclass(frozen=True)
class PolynomialQuaternionAttitude:
    """``ecef_from_body`` quaternions ``(w,x,y,z)`` as polynomials of ``tau = (t - time_ref_s) / time_scale_s``.

    ``coeffs_wxyz (4,K)``: row per component, column k multiplies ``tau**k``; the evaluated
    quaternion is normalised. ``valid_span_s (2,)``: times outside it give NaN (the vendor's
    range, possibly widened by the reader).
    """

    coeffs_wxyz: F64
    time_ref_s: float
    time_scale_s: float
    valid_span_s: tuple[float, float]

    def __post_init__(self) -> None:
        c = np.asarray(self.coeffs_wxyz, dtype=float)
        if c.ndim != 2 or c.shape[0] != 4 or c.shape[1] < 1 or not np.isfinite(c).all():
            raise InvalidInputError(
                f"PolynomialQuaternionAttitude.coeffs_wxyz must be finite with shape (4, K>=1), got {c.shape}"
            )
        object.__setattr__(self, "coeffs_wxyz", c)
        if not (
            np.isfinite(self.time_ref_s)
            and np.isfinite(self.time_scale_s)
            and self.time_scale_s > 0
        ):
            raise InvalidInputError(
                "PolynomialQuaternionAttitude.time_ref_s must be finite and time_scale_s positive"
            )
        span = tuple(float(v) for v in self.valid_span_s)
        if len(span) != 2 or not np.isfinite(span).all() or span[1] <= span[0]:
            raise InvalidInputError(
                f"PolynomialQuaternionAttitude.valid_span_s must be an increasing finite pair, got {self.valid_span_s}"
            )
        object.__setattr__(self, "valid_span_s", span)
        q0 = _poly_eval(c, np.array([0.0]))[:, 0]
        if abs(np.linalg.norm(q0) - 1.0) > 1e-3:
            raise InvalidInputError(
                f"PolynomialQuaternionAttitude: the quaternion at time_ref_s has norm {np.linalg.norm(q0):.6f}, expected ~1 (unnormalised or wrong coefficients)"
            )

    @property
    def time_span_s(self) -> tuple[float, float]:
        return self.valid_span_s

    def covers(self, t_start_s: float, t_end_s: float) -> bool:
        return bool(self.valid_span_s[0] <= t_start_s and t_end_s <= self.valid_span_s[1])

    def quaternion_at(self, time_s: ArrayLike) -> F64:
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        q = _poly_eval(self.coeffs_wxyz, (t - self.time_ref_s) / self.time_scale_s).T
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        q[~((t >= self.valid_span_s[0]) & (t <= self.valid_span_s[1]))] = np.nan
        return q

    def ecef_from_body(self, time_s: ArrayLike, ephemeris: Ephemeris | None = None) -> F64:
        """Rotations ``(N,3,3)`` (``ephemeris`` is unused)."""
        return rotation_from_quaternion(self.quaternion_at(time_s))


@dataclass(frozen=True)
class OrbitalAttitude:
    """Roll/pitch/yaw of the body relative to the orbital frame, polynomials in time plus jitter.

    ``rpy_coeffs_rad (3,K)``: rows roll, pitch, yaw; column k multiplies ``tau**k`` with
    ``tau = (t - time_ref_s) / time_scale_s``. Jitter adds
    ``sum_j jitter_amplitude_rad[j] * sin(2 pi jitter_frequency_hz[j] (t - time_ref_s) + jitter_phase_rad[j])``
    with ``jitter_amplitude_rad (J,3)``, ``jitter_frequency_hz (J,)``, ``jitter_phase_rad (J,3)``.
    """

    rpy_coeffs_rad: F64
    time_ref_s: float = 0.0
    time_scale_s: float = 1.0
    jitter_amplitude_rad: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    jitter_frequency_hz: F64 = field(default_factory=lambda: np.zeros(0))
    jitter_phase_rad: F64 = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        c = np.atleast_2d(np.asarray(self.rpy_coeffs_rad, dtype=float))
        if c.ndim != 2 or c.shape[0] != 3 or c.shape[1] < 1 or not np.isfinite(c).all():
            raise InvalidInputError(
                f"OrbitalAttitude.rpy_coeffs_rad must be finite with shape (3, K>=1), got {c.shape}"
            )
        object.__setattr__(self, "rpy_coeffs_rad", c)
        if not (
            np.isfinite(self.time_ref_s)
            and np.isfinite(self.time_scale_s)
            and self.time_scale_s > 0
        ):
            raise InvalidInputError(
                "OrbitalAttitude.time_ref_s must be finite and time_scale_s positive"
            )
        a = np.asarray(self.jitter_amplitude_rad, dtype=float).reshape(-1, 3)
        f = np.asarray(self.jitter_frequency_hz, dtype=float).reshape(-1)
        ph = np.asarray(self.jitter_phase_rad, dtype=float).reshape(-1, 3)
        if not (a.shape[0] == f.shape[0] == ph.shape[0]) or not (
            np.isfinite(a).all() and np.isfinite(f).all() and np.isfinite(ph).all()
        ):
            raise InvalidInputError(
                f"OrbitalAttitude jitter arrays must be finite with shapes (J,3), (J,), (J,3); got {a.shape}, {f.shape}, {ph.shape}"
            )
        object.__setattr__(self, "jitter_amplitude_rad", a)
        object.__setattr__(self, "jitter_frequency_hz", f)
        object.__setattr__(self, "jitter_phase_rad", ph)

    @property
    def time_span_s(self) -> tuple[float, float]:
        return (-np.inf, np.inf)

    def covers(self, t_start_s: float, t_end_s: float) -> bool:
        return True

    def rpy_at(self, time_s: ArrayLike) -> F64:
        """Roll, pitch, yaw ``(3,N)`` in radians."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        rpy = _poly_eval(self.rpy_coeffs_rad, (t - self.time_ref_s) / self.time_scale_s)
        if self.jitter_frequency_hz.size:
            arg = (
                2 * np.pi * self.jitter_frequency_hz[:, None] * (t - self.time_ref_s)[None, :]
            )  # (J,N)
            rpy = rpy + np.einsum(
                "jk,jkn->kn",
                self.jitter_amplitude_rad,
                np.sin(arg[:, None, :] + self.jitter_phase_rad[:, :, None]),
            )
        return rpy

    def ecef_from_body(self, time_s: ArrayLike, ephemeris: Ephemeris | None = None) -> F64:
        """Rotations ``(N,3,3)``; needs the ephemeris that defines the orbital frame."""
        if ephemeris is None:
            raise InvalidInputError(
                "OrbitalAttitude.ecef_from_body needs the ephemeris (orbital frame from S(t), V(t))"
            )
        pos, vel = ephemeris.state_at(time_s)
        rpy = self.rpy_at(time_s)
        return orbital_frame_ecef(pos, vel) @ rotation_from_rpy(rpy[0], rpy[1], rpy[2])


AttitudeModel = QuaternionAttitude | PolynomialQuaternionAttitude | OrbitalAttitude

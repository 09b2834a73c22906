"""Light-path corrections between the detector's apparent direction and the geometric ray.

Two effects that vendors' RPCs include implicitly (DigitalGlobe) and that a rigorous model must
therefore reproduce to match them:

* **velocity aberration** — a sensor moving with velocity ``v`` sees light arriving along ``u``
  (unit, sensor → target) from the apparent direction ``L = normalise(u + v/c)``; ``v`` is the
  body-fixed (ground-relative) velocity, which also absorbs the first-order light-time effect
  of the rotating ground (residual ~ |ω × (S − P)| / c ≈ 1.5e-7 rad for Earth orbits).
  ``v/c`` ≈ 2.5e-5 rad: ~14 m on the ground from 560 km.
* **atmospheric refraction** (Earth only) — Saastamoinen's model (as in ASP/VisionWorkbench):
  the ray arriving at the sensor at off-nadir angle ``alpha`` reaches the ground as if it had
  been ``alpha - K tan(alpha)`` off nadir, ``K(H, h)`` (rad) from the sensor height ``H`` and
  target height ``h`` in km: ``K = [2335/(H-h) (1 - 0.02257 h)^5.256 - 0.854^(H-11) (82.2 - 521/(H-h))] 1e-6``
  (~4.7e-6 at 500 km: ~1 m at 23° off nadir).

Each pair of functions is an exact inverse pair (to rounding), so round trips stay at 1e-9 px.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from blockgraph.frames.geodesy import Ellipsoid, geodetic_from_ecef

F64 = NDArray[np.float64]

__all__ = [
    "SPEED_OF_LIGHT_M_S",
    "true_from_apparent",
    "apparent_from_true",
    "saastamoinen_k",
    "geometric_from_arrival",
    "arrival_from_geometric",
]

SPEED_OF_LIGHT_M_S = 299792458.0


def true_from_apparent(look_ecef: F64, velocity_ecef: F64) -> F64:
    """Unit geometric rays ``u (N,3)`` of unit apparent directions ``L (N,3)``: solves ``L ∝ u + v/c``."""
    beta = velocity_ecef / SPEED_OF_LIGHT_M_S
    lb = np.sum(look_ecef * beta, axis=1)
    s = lb + np.sqrt(lb * lb - np.sum(beta * beta, axis=1) + 1.0)
    return s[:, None] * look_ecef - beta


def apparent_from_true(ray_ecef: F64, velocity_ecef: F64) -> F64:
    """Unit apparent directions ``normalise(u + v/c)`` of rays ``(N,3)`` (any length)."""
    u = ray_ecef / np.linalg.norm(ray_ecef, axis=1, keepdims=True)
    a = u + velocity_ecef / SPEED_OF_LIGHT_M_S
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def saastamoinen_k(sensor_ecef: F64, target_h_m: F64, ellipsoid: Ellipsoid) -> F64:
    """Saastamoinen's refraction constant ``K`` (rad) for sensors ``(N,3)`` and target heights ``(N,)``."""
    _, _, cam_h = geodetic_from_ecef(sensor_ecef, ellipsoid)
    big_h, small_h = cam_h / 1000.0, np.asarray(target_h_m, dtype=float) / 1000.0
    dh = big_h - small_h
    p1 = (2335.0 / dh) * (1.0 - 0.02257 * small_h) ** 5.256
    p2 = 0.8540 ** (big_h - 11.0) * (82.2 - 521.0 / dh)
    return (p1 - p2) * 1e-6


def _nadir_split(d: F64, sensor_ecef: F64) -> tuple[F64, F64, F64]:
    """Off-nadir angle ``(N,)``, nadir unit ``(N,3)`` and in-plane unit ``(N,3)`` of rays ``d``."""
    n = -sensor_ecef / np.linalg.norm(sensor_ecef, axis=1, keepdims=True)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    c = np.clip(np.sum(u * n, axis=1), -1.0, 1.0)
    e = u - c[:, None] * n
    ne = np.linalg.norm(e, axis=1, keepdims=True)
    e = np.divide(e, ne, out=np.zeros_like(e), where=ne > 0)
    return np.arccos(c), n, e


def geometric_from_arrival(d: F64, sensor_ecef: F64, target_h_m: F64, ellipsoid: Ellipsoid) -> F64:
    """Unit straight rays sensor → target of arrival directions ``d (N,3)`` (rotated towards nadir)."""
    alpha, n, e = _nadir_split(d, sensor_ecef)
    a = alpha - saastamoinen_k(sensor_ecef, target_h_m, ellipsoid) * np.tan(alpha)
    return np.cos(a)[:, None] * n + np.sin(a)[:, None] * e


def arrival_from_geometric(u: F64, sensor_ecef: F64, target_h_m: F64, ellipsoid: Ellipsoid) -> F64:
    """Inverse of :func:`geometric_from_arrival` (fixed point ``a = alpha_u + K tan a``, factor ~1e-5)."""
    alpha_u, n, e = _nadir_split(u, sensor_ecef)
    k = saastamoinen_k(sensor_ecef, target_h_m, ellipsoid)
    a = alpha_u
    for _ in range(4):
        a = alpha_u + k * np.tan(a)
    return np.cos(a)[:, None] * n + np.sin(a)[:, None] * e

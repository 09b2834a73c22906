"""Photogrammetric omega–phi–kappa angles ↔ blockgraph camera rotations.

Convention (the classical aerial one, used by orthority, PATB, Match-AT, ODM ``*_opk`` files):
``R_opk = Rx(ω) · Ry(φ) · Rz(κ)`` maps *photogrammetric* camera axes (x right, y up, z backwards,
i.e. the camera looks along −z) to the map axes: ``world = C + R_opk @ [x, y, −f]``.
blockgraph cameras use OpenCV axes (x right, y down, z forward), so
``world_from_cam = R_opk @ diag(1, −1, −1)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["world_from_cam_from_opk", "opk_from_world_from_cam"]

F64 = NDArray[np.float64]
_FLIP = np.diag([1.0, -1.0, -1.0])


def world_from_cam_from_opk(omega_deg: ArrayLike, phi_deg: ArrayLike, kappa_deg: ArrayLike) -> F64:
    """``world_from_cam (N, 3, 3)`` (OpenCV camera axes) of N omega/phi/kappa triples in degrees."""
    w, p, k = (
        np.deg2rad(np.atleast_1d(np.asarray(a, dtype=float)))
        for a in (omega_deg, phi_deg, kappa_deg)
    )
    w, p, k = np.broadcast_arrays(w, p, k)
    n = w.size
    cw, sw, cp, sp, ck, sk = np.cos(w), np.sin(w), np.cos(p), np.sin(p), np.cos(k), np.sin(k)
    r = np.empty((n, 3, 3))
    r[:, 0, 0] = cp * ck
    r[:, 0, 1] = -cp * sk
    r[:, 0, 2] = sp
    r[:, 1, 0] = cw * sk + sw * sp * ck
    r[:, 1, 1] = cw * ck - sw * sp * sk
    r[:, 1, 2] = -sw * cp
    r[:, 2, 0] = sw * sk - cw * sp * ck
    r[:, 2, 1] = sw * ck + cw * sp * sk
    r[:, 2, 2] = cw * cp
    return r @ _FLIP


def opk_from_world_from_cam(world_from_cam: ArrayLike) -> F64:
    """``(N, 3)`` omega, phi, kappa in degrees of ``world_from_cam (N, 3, 3)`` (φ in [−90°, 90°])."""
    r = np.asarray(world_from_cam, dtype=float).reshape(-1, 3, 3) @ _FLIP
    phi = np.arcsin(np.clip(r[:, 0, 2], -1.0, 1.0))
    omega = np.arctan2(-r[:, 1, 2], r[:, 2, 2])
    kappa = np.arctan2(-r[:, 0, 1], r[:, 0, 0])
    return np.rad2deg(np.column_stack([omega, phi, kappa]))

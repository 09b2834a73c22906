"""Geodetic ↔ ECEF ↔ local ENU, vectorised, with analytic Jacobians.

Conventions (see docs/conventions.md):

* geodetic coordinates are ``(lon_deg, lat_deg, h_m)``: degrees, longitude first, heights above
  the ellipsoid in metres;
* ``points_ecef`` are ``(N, 3)`` Earth-centred Earth-fixed metres;
* a :class:`LocalFrame` is an east-north-up frame tangent to the ellipsoid at an origin;
  ``enu_from_ecef`` maps ECEF to it.

Pure numpy: this module does not use pyproj so that hot paths (factors, sensor models) can
call it without a transformer. :mod:`blockgraph.frames.crs` handles every other CRS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

__all__ = [
    "Ellipsoid",
    "WGS84",
    "ecef_from_geodetic",
    "geodetic_from_ecef",
    "enu_rotation_from_ecef",
    "jacobian_ecef_from_geodetic",
    "jacobian_geodetic_from_ecef",
    "LocalFrame",
]

F64 = NDArray[np.float64]
DEG = np.pi / 180.0


@dataclass(frozen=True)
class Ellipsoid:
    """A biaxial ellipsoid: equatorial radius ``a_m`` and polar radius ``b_m``."""

    a_m: float
    b_m: float
    name: str = ""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.a_m) and np.isfinite(self.b_m)) or self.a_m <= 0 or self.b_m <= 0:
            raise InvalidInputError(
                f"ellipsoid radii must be positive and finite, got a={self.a_m}, b={self.b_m}"
            )
        if self.b_m > self.a_m:
            raise InvalidInputError(
                f"ellipsoid polar radius b={self.b_m} exceeds equatorial radius a={self.a_m}"
            )

    @classmethod
    def from_flattening(cls, a_m: float, inv_f: float, name: str = "") -> Ellipsoid:
        return cls(a_m=a_m, b_m=a_m * (1.0 - 1.0 / inv_f), name=name)

    @property
    def e2(self) -> float:
        """First eccentricity squared."""
        return 1.0 - (self.b_m / self.a_m) ** 2

    @property
    def ep2(self) -> float:
        """Second eccentricity squared."""
        return (self.a_m / self.b_m) ** 2 - 1.0

    def prime_vertical_radius(self, lat_rad: ArrayLike) -> F64:
        s = np.sin(np.asarray(lat_rad, dtype=float))
        return self.a_m / np.sqrt(1.0 - self.e2 * s * s)

    def meridian_radius(self, lat_rad: ArrayLike) -> F64:
        s = np.sin(np.asarray(lat_rad, dtype=float))
        return self.a_m * (1.0 - self.e2) / (1.0 - self.e2 * s * s) ** 1.5


WGS84 = Ellipsoid.from_flattening(6378137.0, 298.257223563, name="WGS84")


def ecef_from_geodetic(
    lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike, ellipsoid: Ellipsoid = WGS84
) -> F64:
    """Return ``points_ecef`` of shape ``broadcast_shape + (3,)``."""
    lon = np.asarray(lon_deg, dtype=float) * DEG
    lat = np.asarray(lat_deg, dtype=float) * DEG
    h = np.asarray(h_m, dtype=float)
    n = ellipsoid.prime_vertical_radius(lat)
    cl = np.cos(lat)
    x = (n + h) * cl * np.cos(lon)
    y = (n + h) * cl * np.sin(lon)
    z = (n * (1.0 - ellipsoid.e2) + h) * np.sin(lat)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def geodetic_from_ecef(
    points_ecef: ArrayLike, ellipsoid: Ellipsoid = WGS84
) -> tuple[F64, F64, F64]:
    """Return ``(lon_deg, lat_deg, h_m)`` for ``points_ecef (..., 3)``.

    Bowring's initial guess refined by Newton-like fixed-point steps; converges to well below
    a micrometre for any point above 1 km from the Earth's centre.
    """
    p = np.asarray(points_ecef, dtype=float)
    if p.shape[-1] != 3:
        raise InvalidInputError(f"points_ecef must have shape (..., 3), got {p.shape}")
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    a, b, e2, ep2 = ellipsoid.a_m, ellipsoid.b_m, ellipsoid.e2, ellipsoid.ep2
    lon = np.arctan2(y, x)
    r = np.hypot(x, y)
    # Bowring (1976) parametric-latitude start.
    beta = np.arctan2(a * z, b * r)
    lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, r - e2 * a * np.cos(beta) ** 3)
    for _ in range(2):
        beta = np.arctan2((1.0 - ellipsoid.e2) ** 0.5 * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, r - e2 * a * np.cos(beta) ** 3)
    s, c = np.sin(lat), np.cos(lat)
    n = ellipsoid.prime_vertical_radius(lat)
    # Height formula stable at all latitudes.
    h = r * c + z * s - a * a / n
    return lon / DEG, lat / DEG, h


def enu_rotation_from_ecef(lon_deg: float, lat_deg: float) -> F64:
    """Rotation ``R (3,3)`` with ``enu = R @ ecef_vector`` at the given geodetic position."""
    lon, lat = lon_deg * DEG, lat_deg * DEG
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    return np.array(
        [
            [-sl, cl, 0.0],
            [-sp * cl, -sp * sl, cp],
            [cp * cl, cp * sl, sp],
        ]
    )


def jacobian_ecef_from_geodetic(
    lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike, ellipsoid: Ellipsoid = WGS84
) -> F64:
    """d(points_ecef)/d(lon_deg, lat_deg, h_m), shape ``(N, 3, 3)`` (rows x,y,z; columns lon,lat,h)."""
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=float)) * DEG
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=float)) * DEG
    h = np.atleast_1d(np.asarray(h_m, dtype=float))
    lon, lat, h = np.broadcast_arrays(lon, lat, h)
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    n = ellipsoid.prime_vertical_radius(lat)
    m = ellipsoid.meridian_radius(lat)
    jac = np.empty(lon.shape + (3, 3))
    jac[..., 0, 0] = -(n + h) * cp * sl * DEG
    jac[..., 1, 0] = (n + h) * cp * cl * DEG
    jac[..., 2, 0] = 0.0
    # d/dlat of ((N+h) cos φ cos λ, ..., (N(1-e2)+h) sin φ) = -(M+h) sin φ cos λ, ...
    jac[..., 0, 1] = -(m + h) * sp * cl * DEG
    jac[..., 1, 1] = -(m + h) * sp * sl * DEG
    jac[..., 2, 1] = (m + h) * cp * DEG
    jac[..., 0, 2] = cp * cl
    jac[..., 1, 2] = cp * sl
    jac[..., 2, 2] = sp
    return jac


def jacobian_geodetic_from_ecef(
    lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike, ellipsoid: Ellipsoid = WGS84
) -> F64:
    """d(lon_deg, lat_deg, h_m)/d(points_ecef), shape ``(N, 3, 3)``, evaluated at a geodetic point.

    The columns of :func:`jacobian_ecef_from_geodetic` are orthogonal (east, north, up directions
    scaled), so the inverse is the scaled transpose.
    """
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=float)) * DEG
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=float)) * DEG
    h = np.atleast_1d(np.asarray(h_m, dtype=float))
    lon, lat, h = np.broadcast_arrays(lon, lat, h)
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    n = ellipsoid.prime_vertical_radius(lat)
    m = ellipsoid.meridian_radius(lat)
    jac = np.empty(lon.shape + (3, 3))
    ke = 1.0 / ((n + h) * cp * DEG)
    kn = 1.0 / ((m + h) * DEG)
    jac[..., 0, :] = np.stack([-sl, cl, np.zeros_like(sl)], axis=-1) * ke[..., None]
    jac[..., 1, :] = np.stack([-sp * cl, -sp * sl, cp], axis=-1) * kn[..., None]
    jac[..., 2, :] = np.stack([cp * cl, cp * sl, sp], axis=-1)
    return jac


@dataclass(frozen=True)
class LocalFrame:
    """An east-north-up frame tangent to the ellipsoid at ``(lon0_deg, lat0_deg, h0_m)``.

    ``enu = R @ (ecef - origin_ecef)`` with ``R = enu_from_ecef_rotation``.
    """

    lon0_deg: float
    lat0_deg: float
    h0_m: float = 0.0
    ellipsoid: Ellipsoid = WGS84

    def __post_init__(self) -> None:
        for name in ("lon0_deg", "lat0_deg", "h0_m"):
            if not np.isfinite(getattr(self, name)):
                raise InvalidInputError(f"LocalFrame.{name} must be finite")
        if abs(self.lat0_deg) > 90:
            raise InvalidInputError(
                f"LocalFrame.lat0_deg must be in [-90, 90], got {self.lat0_deg}"
            )

    @property
    def origin_ecef(self) -> F64:
        return ecef_from_geodetic(self.lon0_deg, self.lat0_deg, self.h0_m, self.ellipsoid)

    @property
    def enu_from_ecef_rotation(self) -> F64:
        return enu_rotation_from_ecef(self.lon0_deg, self.lat0_deg)

    def enu_from_ecef(self, points_ecef: ArrayLike) -> F64:
        p = np.asarray(points_ecef, dtype=float)
        return (p - self.origin_ecef) @ self.enu_from_ecef_rotation.T

    def ecef_from_enu(self, points_enu: ArrayLike) -> F64:
        p = np.asarray(points_enu, dtype=float)
        return p @ self.enu_from_ecef_rotation + self.origin_ecef

    def enu_from_geodetic(self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike) -> F64:
        return self.enu_from_ecef(ecef_from_geodetic(lon_deg, lat_deg, h_m, self.ellipsoid))

    def geodetic_from_enu(self, points_enu: ArrayLike) -> tuple[F64, F64, F64]:
        return geodetic_from_ecef(self.ecef_from_enu(points_enu), self.ellipsoid)

    def local_offsets_enu(self, points_enu: ArrayLike, reference_enu: ArrayLike) -> F64:
        """``points - reference`` in the east-north-up frame *at each reference point*, ``(N, 3)``
        metres: X east, Y north, H along the ellipsoid normal there. (This frame's own axes lean
        from a point's vertical by about its distance / 6371 km, 4.7 mrad at 30 km: there a 2 m
        horizontal error would show as 9 mm of height.)

        A point without a height (NaN ``H`` only, e.g. mono-plotted at the reference's height)
        gets its horizontal offset with ``H`` NaN; any other non-finite row gives NaN."""
        p = np.array(points_enu, dtype=float).reshape(-1, 3)
        ref_all = np.asarray(reference_enu, dtype=float).reshape(-1, 3)
        if p.shape != ref_all.shape:
            raise InvalidInputError(
                f"local_offsets_enu: points {p.shape} and references {ref_all.shape} differ"
            )
        out = np.full(p.shape, np.nan)
        ref_ok = np.isfinite(ref_all).all(axis=1)
        flat = np.isnan(p[:, 2]) & np.isfinite(p[:, :2]).all(axis=1) & ref_ok
        p[flat, 2] = ref_all[flat, 2]
        ok = np.isfinite(p).all(axis=1) & ref_ok
        if not ok.any():
            return out
        p, ref = p[ok], ref_all[ok]
        lon, lat, _ = self.geodetic_from_enu(ref)
        lo, la = np.asarray(lon, dtype=float) * DEG, np.asarray(lat, dtype=float) * DEG
        sl, cl, sp, cp = np.sin(lo), np.cos(lo), np.sin(la), np.cos(la)
        z = np.zeros_like(lo)
        local_from_ecef = np.stack(
            [
                np.stack([-sl, cl, z], axis=-1),
                np.stack([-sp * cl, -sp * sl, cp], axis=-1),
                np.stack([cp * cl, cp * sl, sp], axis=-1),
            ],
            axis=1,
        )
        # (the offset's ECEF vector: the frame's rotation transposed; a translation cancels)
        d_ecef = (p - ref) @ self.enu_from_ecef_rotation
        out[ok] = np.einsum("nab,nb->na", local_from_ecef, d_ecef)
        out[flat, 2] = np.nan
        return out

    def jacobian_geodetic_from_enu(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> F64:
        """d(lon_deg, lat_deg, h_m)/d(points_enu) at geodetic points, shape ``(N, 3, 3)``."""
        return (
            jacobian_geodetic_from_ecef(lon_deg, lat_deg, h_m, self.ellipsoid)
            @ self.enu_from_ecef_rotation.T
        )

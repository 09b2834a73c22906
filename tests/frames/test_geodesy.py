"""Geodesy against pyproj (an independent implementation) and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blockgraph.errors import InvalidInputError
from blockgraph.frames.crs import transform_points
from blockgraph.frames.geodesy import (
    WGS84,
    Ellipsoid,
    LocalFrame,
    ecef_from_geodetic,
    geodetic_from_ecef,
    jacobian_ecef_from_geodetic,
    jacobian_geodetic_from_ecef,
)

RNG = np.random.default_rng(42)


def _random_geodetic(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lon = RNG.uniform(-180, 180, n)
    lat = RNG.uniform(-89.9, 89.9, n)
    h = RNG.uniform(-500, 900_000, n)  # from below sea level to satellite altitude
    return lon, lat, h


def test_ecef_matches_pyproj() -> None:
    lon, lat, h = _random_geodetic(2000)
    ours = ecef_from_geodetic(lon, lat, h)
    ref = transform_points("EPSG:4979", "EPSG:4978", np.column_stack([lon, lat, h]))
    assert np.max(np.abs(ours - ref)) < 1e-6


def test_geodetic_round_trip_sub_micrometre() -> None:
    lon, lat, h = _random_geodetic(5000)
    lon2, lat2, h2 = geodetic_from_ecef(ecef_from_geodetic(lon, lat, h))
    back = ecef_from_geodetic(lon2, lat2, h2)
    assert np.max(np.linalg.norm(back - ecef_from_geodetic(lon, lat, h), axis=1)) < 1e-6
    assert np.max(np.abs(h2 - h)) < 1e-6


@settings(max_examples=200, deadline=None)
@given(st.floats(-180, 180), st.floats(-89.99, 89.99), st.floats(-1000, 1_000_000))
def test_geodetic_from_ecef_property(lon: float, lat: float, h: float) -> None:
    lon2, lat2, h2 = geodetic_from_ecef(ecef_from_geodetic(lon, lat, h))
    assert abs(float(h2) - h) < 1e-5
    assert abs(float(lat2) - lat) < 1e-10
    dlon = (float(lon2) - lon + 180) % 360 - 180
    assert abs(dlon) * np.cos(np.radians(lat)) < 1e-10


def test_jacobians_against_finite_differences() -> None:
    lon, lat, h = _random_geodetic(50)
    jac = jacobian_ecef_from_geodetic(lon, lat, h)
    steps = (1e-6, 1e-6, 1e-2)
    for a, eps in enumerate(steps):
        args_p = [lon.copy(), lat.copy(), h.copy()]
        args_m = [lon.copy(), lat.copy(), h.copy()]
        args_p[a] += eps
        args_m[a] -= eps
        fd = (ecef_from_geodetic(*args_p) - ecef_from_geodetic(*args_m)) / (2 * eps)
        assert (
            np.max(np.abs(fd - jac[:, :, a])) < 1e-4 * max(1.0, np.abs(jac[:, :, a]).max()) * 1e-3
        )
    inv = jacobian_geodetic_from_ecef(lon, lat, h)
    eye = np.einsum("nij,njk->nik", inv, jac)
    assert np.max(np.abs(eye - np.eye(3))) < 1e-9


def test_local_frame_round_trip_and_axes() -> None:
    frame = LocalFrame(lon0_deg=2.35, lat0_deg=48.85, h0_m=35.0)
    enu = frame.enu_from_geodetic(2.35, 48.85, 35.0)
    assert np.allclose(enu, 0.0, atol=1e-8)
    # A point 1e-4 deg east is east (x > 0) and 1e-4 deg north is north (y > 0).
    e = frame.enu_from_geodetic(2.3501, 48.85, 35.0)
    n = frame.enu_from_geodetic(2.35, 48.8501, 35.0)
    assert e[0] > 7.0 and abs(e[1]) < 1e-3
    assert n[1] > 11.0 and abs(n[0]) < 1e-8
    pts = RNG.normal(scale=5000, size=(100, 3))
    lon, lat, h = frame.geodetic_from_enu(pts)
    assert np.max(np.abs(frame.enu_from_geodetic(lon, lat, h) - pts)) < 1e-6
    jac = frame.jacobian_geodetic_from_enu(lon, lat, h)
    eps = 0.1  # metres: large enough that the ~1e-9 m rounding of h is negligible
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        gp = np.column_stack(frame.geodetic_from_enu(pts + d))
        gm = np.column_stack(frame.geodetic_from_enu(pts - d))
        assert np.max(np.abs((gp - gm) / (2 * eps) - jac[:, :, a])) < 1e-7


def test_ellipsoid_validation_and_other_bodies() -> None:
    with pytest.raises(InvalidInputError, match="polar radius"):
        Ellipsoid(a_m=1.0, b_m=2.0)
    with pytest.raises(InvalidInputError, match="positive"):
        Ellipsoid(a_m=-1.0, b_m=-2.0)
    mars = Ellipsoid(3_396_190.0, 3_376_200.0, "Mars")
    p = ecef_from_geodetic(137.4, -4.6, -4500.0, mars)
    lon, lat, h = geodetic_from_ecef(p, mars)
    assert abs(float(h) + 4500.0) < 1e-6 and abs(float(lat) + 4.6) < 1e-10
    assert WGS84.e2 == pytest.approx(6.69437999014e-3, rel=1e-10)

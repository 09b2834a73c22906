"""GridDem.height_at is NaN wherever the DEM has no value, and never raises or indexes garbage."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from blockgraph.frames.dem import GridDem
from blockgraph.io import read_dem


def _plane_dem(void_rows: slice | None = None) -> GridDem:
    lon = 10 + 0.01 * np.arange(6)
    lat = 45 - 0.01 * np.arange(5)
    glon, glat = np.meshgrid(lon, lat)
    h = 100 + 2000 * (glon - 10) - 500 * (glat - 45)
    if void_rows is not None:
        h[void_rows] = np.nan
    return GridDem(h, lon0_deg=10, lat0_deg=45, dlon_deg=0.01, dlat_deg=-0.01, name="plane")


def _plane(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    return 100 + 2000 * (lon - 10) - 500 * (lat - 45)


def test_non_finite_and_outside_positions_give_nan_without_warnings() -> None:
    dem = _plane_dem()
    lon = np.array([np.nan, 10.02, np.inf, -np.inf, 10.02, 10.5, 9.99, 10.031])
    lat = np.array([44.98, np.nan, 44.98, 44.98, -np.inf, 44.98, 44.98, 44.973])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the old code warned "invalid value encountered in cast"
        h = dem.height_at(lon, lat)
    assert h.shape == lon.shape
    assert np.isnan(h[:7]).all()
    assert h[7] == pytest.approx(_plane(lon[7:], lat[7:])[0], abs=1e-9)
    assert dem.valid(lon, lat).tolist() == [False] * 7 + [True]


def test_scalar_and_broadcast_inputs() -> None:
    dem = _plane_dem()
    assert np.isnan(dem.height_at(np.nan, 44.98)[()])
    assert dem.height_at(np.array([np.nan]), np.array([44.98])).shape == (1,)
    lat = np.array([44.99, 44.975, np.nan])
    h = dem.height_at(10.015, lat)
    assert h.shape == (3,) and np.isnan(h[2])
    np.testing.assert_allclose(h[:2], _plane(np.full(2, 10.015), lat[:2]), atol=1e-9)


def test_grid_edges_are_inside_and_just_beyond_is_nan() -> None:
    dem = _plane_dem()
    lon0, lon1, lat0, lat1 = dem.bounds()
    assert (
        (lon0, lat1) == (10, 45) and lon1 == pytest.approx(10.05) and lat0 == pytest.approx(44.96)
    )
    corners_lon = np.array([lon0, lon1, lon0, lon1])
    corners_lat = np.array([lat0, lat0, lat1, lat1])
    np.testing.assert_allclose(
        dem.height_at(corners_lon, corners_lat), _plane(corners_lon, corners_lat), atol=1e-9
    )
    eps = 1e-9
    assert np.isnan(dem.height_at([lon0 - eps, lon1 + eps, 10.02, 10.02], [44.98, 44.98, lat0 - eps, lat1 + eps])).all()  # fmt: skip


def test_positions_next_to_a_void_are_nan_and_others_unchanged() -> None:
    full, holed = _plane_dem(), _plane_dem(void_rows=slice(2, 3))  # row 2 = lat 44.98 void
    lat = np.array([44.995, 44.985, 44.98, 44.975, 44.965])
    lon = np.full(lat.size, 10.024)
    h = holed.height_at(lon, lat)
    # the cells on either side of the void row have a void corner: no value
    assert np.isnan(h[1:4]).all()
    np.testing.assert_allclose(h[[0, 4]], full.height_at(lon, lat)[[0, 4]], atol=1e-12)


def test_real_srtm_voids_and_nan_positions(shared_data: Path) -> None:
    dem = read_dem(shared_data / "pleiades_shareloc/ventoux/N44E005.hgt", geoid_offset_m=49.5)
    iy, ix = np.argwhere(np.isnan(dem.heights_m))[0]  # a void of the real tile
    lon = np.array([dem.lon0_deg + ix * dem.dlon_deg, np.nan, 5.5, 7.0, 5.2786])
    lat = np.array([dem.lat0_deg + iy * dem.dlat_deg, 44.5, np.nan, 44.5, 44.1741])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = dem.height_at(lon, lat)
    assert np.isnan(h[:4]).all()
    assert 1850 < h[4] - 49.5 < 1915  # Mont Ventoux summit

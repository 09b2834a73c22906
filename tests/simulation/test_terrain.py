"""Synthetic terrain: seeded, covers its box, relief and roughness as specified."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.simulation.terrain import MAX_DEM_CELLS, TerrainSpec, make_terrain

SPEC = TerrainSpec(
    110.0, 110.5, 35.0, 35.4, base_h_m=800.0, relief_m=1000.0, roughness_m=10.0, spacing_m=200.0
)


def test_same_seed_same_terrain_and_different_seed_differs() -> None:
    a, b, c = make_terrain(SPEC, 4), make_terrain(SPEC, 4), make_terrain(SPEC, 5)
    np.testing.assert_array_equal(a.dem.heights_m, b.dem.heights_m)
    assert np.abs(a.dem.heights_m - c.dem.heights_m).max() > 10.0


def test_covers_box_with_relief_as_specified() -> None:
    t = make_terrain(SPEC, 1)
    rng = np.random.default_rng(0)
    lon = rng.uniform(SPEC.lon_min_deg, SPEC.lon_max_deg, 5000)
    lat = rng.uniform(SPEC.lat_min_deg, SPEC.lat_max_deg, 5000)
    h = t.height_at(lon, lat)
    assert np.isfinite(h).all()
    assert np.isfinite(
        t.height_at(
            np.array([SPEC.lon_min_deg, SPEC.lon_max_deg]),
            np.array([SPEC.lat_min_deg, SPEC.lat_max_deg]),
        )
    ).all()
    lo, hi = t.height_range_m
    # Hills peak-to-peak = relief; roughness adds a few sigma on top.
    assert 0.9 * SPEC.relief_m < hi - lo < SPEC.relief_m + 12 * SPEC.roughness_m
    assert abs(np.mean(t.dem.heights_m) - SPEC.base_h_m) < 5 * SPEC.roughness_m


def test_roughness_std_and_spacing() -> None:
    flat = TerrainSpec(110.0, 110.2, 35.0, 35.2, relief_m=0.0, roughness_m=7.0, spacing_m=100.0)
    t = make_terrain(flat, 2)
    assert np.std(t.dem.heights_m) == pytest.approx(7.0, rel=1e-6)
    dy_m = abs(t.dem.dlat_deg) * 111_000
    assert 95 < dy_m < 105 and t.dem.dlat_deg < 0


def test_large_box_is_coarsened() -> None:
    big = TerrainSpec(100.0, 104.0, 30.0, 34.0, spacing_m=10.0)
    t = make_terrain(big, 0)
    assert t.dem.heights_m.size <= MAX_DEM_CELLS * 1.05


def test_invalid_spec() -> None:
    with pytest.raises(InvalidInputError):
        TerrainSpec(1.0, 0.0, 0.0, 1.0)
    with pytest.raises(InvalidInputError):
        TerrainSpec(0.0, 1.0, 0.0, 1.0, spacing_m=0.0)
    with pytest.raises(InvalidInputError):
        TerrainSpec(0.0, 1.0, 0.0, 1.0, relief_m=float("nan"))

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import ConstantHeight, GridDem


def test_bilinear_reproduces_a_plane_and_masks_outside() -> None:
    lon = 10 + 0.01 * np.arange(5)
    lat = 45 - 0.01 * np.arange(4)
    glon, glat = np.meshgrid(lon, lat)
    heights = 100 + 2000 * (glon - 10) - 500 * (glat - 45)
    dem = GridDem(heights, lon0_deg=10, lat0_deg=45, dlon_deg=0.01, dlat_deg=-0.01)
    q_lon = np.array([10.013, 10.037, 10.5])
    q_lat = np.array([44.985, 44.971, 44.99])
    h = dem.height_at(q_lon, q_lat)
    expect = 100 + 2000 * (q_lon - 10) - 500 * (q_lat - 45)
    assert np.allclose(h[:2], expect[:2], atol=1e-9)
    assert np.isnan(h[2]) and not dem.valid(q_lon, q_lat)[2]
    assert np.allclose(dem.with_offset(10.0).height_at(q_lon[:2], q_lat[:2]), expect[:2] + 10)
    assert ConstantHeight(5.0).height_at([1, 2], [3, 4]).tolist() == [5.0, 5.0]


def test_bad_dem_is_rejected() -> None:
    with pytest.raises(InvalidInputError, match="2-D grid"):
        GridDem(np.zeros(5), 0, 0, 1, 1)
    with pytest.raises(InvalidInputError, match="non-zero"):
        GridDem(np.zeros((3, 3)), 0, 0, 0.0, 1)
    with pytest.raises(InvalidInputError, match="void"):
        GridDem(np.full((3, 3), np.nan), 0, 0, 1, 1)

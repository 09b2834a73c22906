"""DEM of difference against analytic surfaces with known volumes (numpy grids and GeoTIFFs)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.analysis.dem_difference import dem_of_difference, grid_points, plot_dod


def _surfaces(n=400, cell=0.5):
    x = (np.arange(n) + 0.5) * cell
    xx, yy = np.meshgrid(x, x[::-1])
    pre = 10.0 + 0.01 * xx - 0.02 * yy
    s = 12.0
    bump = 3.0 * np.exp(-((xx - 60) ** 2 + (yy - 140) ** 2) / (2 * s**2))  # volume 3·2πs²
    pit = -2.0 * np.exp(-((xx - 140) ** 2 + (yy - 60) ** 2) / (2 * s**2))  # volume 2·2πs²
    return xx, yy, pre, pre + bump + pit, 3.0 * 2 * np.pi * s**2, 2.0 * 2 * np.pi * s**2


def test_gaussian_bump_and_pit_volumes():
    _, _, pre, post, v_gain, v_loss = _surfaces()
    r = dem_of_difference(pre, post, 0.25)
    assert r.gain_volume_m3 == pytest.approx(v_gain, rel=1e-3)
    assert r.loss_volume_m3 == pytest.approx(v_loss, rel=1e-3)
    assert r.net_volume_m3 == pytest.approx(v_gain - v_loss, rel=1e-3)
    # Level of detection: only |dz| >= 0.5 m counts; the area is the disc exp(-r²/2s²) >= 0.5/3.
    r2 = dem_of_difference(pre, post, 0.25, min_change_m=0.5)
    area = np.pi * 2 * 12.0**2 * np.log(3.0 / 0.5)
    assert r2.gain_area_m2 == pytest.approx(area, rel=0.01)
    assert r2.gain_volume_m3 < r.gain_volume_m3


def test_grid_points_recovers_the_surface(tmp_path):
    xx, yy, pre, post, v_gain, v_loss = _surfaces(n=200, cell=1.0)
    rng = np.random.default_rng(0)
    # Four points per cell at random positions inside it, carrying the cell's post height.
    r, c = np.divmod(np.repeat(np.arange(200 * 200), 4), 200)
    pts = np.column_stack(
        [c + rng.uniform(0.01, 0.99, r.size), 200 - r - rng.uniform(0.01, 0.99, r.size), post[r, c]]
    )
    g = grid_points(pts, 0.0, 200.0, 1.0, -1.0, (200, 200))
    np.testing.assert_allclose(g, post, atol=1e-9)
    res = dem_of_difference(pre, g, 1.0)
    assert res.net_volume_m3 == pytest.approx(v_gain - v_loss, rel=0.02)
    plot_dod(res, tmp_path / "dod.png")
    assert (tmp_path / "dod.png").stat().st_size > 5000


def test_rasters_in_different_crs(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import Affine

    def from_origin(x, y, dx, dy):  # rasterio's helper triggers affine's own deprecation warning
        return Affine(dx, 0.0, x, 0.0, -dy, y)

    from blockgraph.frames.crs import transform_points
    from blockgraph.io.dod_rasters import read_dem_pair

    n, cell = 300, 1.0
    x0, y0 = 500000.0, 5800300.0  # UTM 33N
    xs = x0 + (np.arange(n) + 0.5) * cell
    ys = y0 - (np.arange(n) + 0.5) * cell
    xx, yy = np.meshgrid(xs, ys)
    s = 15.0
    pre = 50.0 + 0.0 * xx
    bump = 4.0 * np.exp(-((xx - x0 - 150) ** 2 + (yy - y0 + 150) ** 2) / (2 * s**2))
    profile = {
        "driver": "GTiff",
        "dtype": "float64",
        "count": 1,
        "width": n,
        "height": n,
        "nodata": np.nan,
    }
    with rasterio.open(
        tmp_path / "pre.tif",
        "w",
        crs="EPSG:32633",
        transform=from_origin(x0, y0, cell, cell),
        **profile,
    ) as ds:
        ds.write(pre, 1)
    # The post DSM in geographic coordinates, finer sampling, covering the same area.
    ll = transform_points(
        "EPSG:32633", "EPSG:4326", np.array([[x0, y0, 0.0], [x0 + n * cell, y0 - n * cell, 0.0]])
    )
    m = 600
    lon = np.linspace(ll[0, 0], ll[1, 0], m)
    lat = np.linspace(ll[0, 1], ll[1, 1], m)
    lo, la = np.meshgrid(lon, lat)
    utm = transform_points(
        "EPSG:4326", "EPSG:32633", np.column_stack([lo.ravel(), la.ravel(), np.zeros(lo.size)])
    )
    post = 50.0 + 4.0 * np.exp(
        -((utm[:, 0] - x0 - 150) ** 2 + (utm[:, 1] - y0 + 150) ** 2) / (2 * s**2)
    )
    dlon, dlat = lon[1] - lon[0], lat[1] - lat[0]
    tr = from_origin(lon[0] - dlon / 2, lat[0] - dlat / 2, dlon, -dlat)
    with rasterio.open(
        tmp_path / "post.tif",
        "w",
        crs="EPSG:4326",
        transform=tr,
        **{**profile, "width": m, "height": m},
    ) as ds:
        ds.write(post.reshape(m, m), 1)
    pair = read_dem_pair(tmp_path / "pre.tif", tmp_path / "post.tif")
    assert pair.cell_area_m2 == pytest.approx(1.0)
    res = dem_of_difference(pair.pre_z, pair.post_z, pair.cell_area_m2)
    assert res.gain_volume_m3 == pytest.approx(4.0 * 2 * np.pi * s**2, rel=0.02)
    assert res.loss_volume_m3 < 0.01 * res.gain_volume_m3
    np.testing.assert_allclose(np.nansum(bump) * 1.0, res.net_volume_m3, rtol=0.02)

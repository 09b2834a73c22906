"""Forward intersection recovers known ground points (truth-based)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.intersection import intersect
from tests.sensors.rpc_factory import synthetic_rpc


def _stereo(rng):
    a = synthetic_rpc(rng, name="a")
    b = synthetic_rpc(rng, name="b")
    # A different along-track view: heights move rows the other way (parallax ~ 0.6 B/H).
    row_num = b.row_num.copy()
    row_num[3] = -0.45
    return {"a": a, "b": b.replace(row_num=row_num)}


def test_noise_free_intersection_recovers_truth() -> None:
    rng = np.random.default_rng(3)
    models = _stereo(rng)
    a = models["a"]
    n = 200
    lon = a.lon_off + 0.7 * a.lon_scale * rng.uniform(-1, 1, n)
    lat = a.lat_off + 0.7 * a.lat_scale * rng.uniform(-1, 1, n)
    h = a.h_off + 0.7 * a.h_scale * rng.uniform(-1, 1, n)
    image, point, col, row = [], [], [], []
    for name, m in models.items():
        c, r = m.image_from_ground(lon, lat, h)
        image += [name] * n
        point += [f"p{j}" for j in range(n)]
        col.append(c)
        row.append(r)
    # p_single is seen once only: it cannot be intersected.
    c1, r1 = a.image_from_ground(lon[:1], lat[:1], h[:1])
    image.append("a")
    point.append("p_single")
    res = intersect(models, image, point, np.concatenate(col + [c1]), np.concatenate(row + [r1]))
    assert res.point_ids[-1] == "p_single" and not res.ok[-1] and np.isnan(res.h_m[-1])
    assert res.ok[:n].all()
    assert np.max(np.abs(res.h_m[:n] - h)) < 1e-5
    assert np.max(np.abs(res.lon_deg[:n] - lon)) < 1e-10
    assert np.max(res.rms_px[:n]) < 1e-6
    assert res.n_rays[:n].tolist() == [2] * n


def test_noisy_intersection_scatter_matches_formal_sigma() -> None:
    rng = np.random.default_rng(4)
    models = _stereo(rng)
    a = models["a"]
    n = 2000
    lon = a.lon_off + 0.5 * a.lon_scale * rng.uniform(-1, 1, n)
    lat = a.lat_off + 0.5 * a.lat_scale * rng.uniform(-1, 1, n)
    h = np.full(n, a.h_off)
    image, point, col, row = [], [], [], []
    sigma_px = 0.5
    for name, m in models.items():
        c, r = m.image_from_ground(lon, lat, h)
        image += [name] * n
        point += [f"p{j}" for j in range(n)]
        col.append(c + rng.normal(scale=sigma_px, size=n))
        row.append(r + rng.normal(scale=sigma_px, size=n))
    res = intersect(
        models,
        image,
        point,
        np.concatenate(col),
        np.concatenate(row),
        sigma_px=np.full(2 * n, sigma_px),
    )
    truth = res.frame.enu_from_geodetic(lon, lat, h)
    err = res.points_enu - truth
    ratio = err.std(axis=0) / np.median(res.sigma_enu_m, axis=0)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


def test_unknown_image_is_named() -> None:
    models = _stereo(np.random.default_rng(5))
    with pytest.raises(InvalidInputError, match="did you mean 'a'"):
        intersect(models, ["aa", "b"], ["p", "p"], np.zeros(2), np.zeros(2))

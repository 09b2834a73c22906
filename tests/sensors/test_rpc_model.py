"""RpcModel: projection, analytic Jacobians, localisation, validity masks, input validation."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import GridDem
from blockgraph.frames.geodesy import LocalFrame, ecef_from_geodetic
from blockgraph.sensors.rpc.model import (
    MONOMIAL_EXPONENTS,
    RpcInverse,
    project_many,
    rpc_monomial_derivatives,
    rpc_monomials,
)
from tests.sensors.contract import check_sensor_contract
from tests.sensors.rpc_factory import synthetic_rpc


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _ground(model, rng, n):
    lon = model.lon_off + model.lon_scale * rng.uniform(-1, 1, n)
    lat = model.lat_off + model.lat_scale * rng.uniform(-1, 1, n)
    h = model.h_off + model.h_scale * rng.uniform(-1, 1, n)
    return lon, lat, h


def test_monomials_follow_the_documented_exponents(rng) -> None:
    x, y, z = rng.normal(size=(3, 11))
    m = rpc_monomials(x, y, z)
    for i, (ex, ey, ez) in enumerate(MONOMIAL_EXPONENTS):
        assert np.allclose(m[i], x**ex * y**ey * z**ez)
    dx, dy, dz = rpc_monomial_derivatives(x, y, z)
    for i, (ex, ey, ez) in enumerate(MONOMIAL_EXPONENTS):
        assert np.allclose(dx[i], ex * x ** max(ex - 1, 0) * y**ey * z**ez)
        assert np.allclose(dy[i], ey * x**ex * y ** max(ey - 1, 0) * z**ez)
        assert np.allclose(dz[i], ez * x**ex * y**ey * z ** max(ez - 1, 0))


def test_projection_matches_a_direct_evaluation(rng) -> None:
    model = synthetic_rpc(rng)
    lon, lat, h = _ground(model, rng, 500)
    x = (lon - model.lon_off) / model.lon_scale
    y = (lat - model.lat_off) / model.lat_scale
    z = (h - model.h_off) / model.h_scale

    def poly(c):
        return sum(
            c[i] * x**ex * y**ey * z**ez for i, (ex, ey, ez) in enumerate(MONOMIAL_EXPONENTS)
        )

    col = poly(model.col_num) / poly(model.col_den) * model.col_scale + model.col_off
    row = poly(model.row_num) / poly(model.row_den) * model.row_scale + model.row_off
    c2, r2 = model.image_from_ground(lon, lat, h)
    assert np.max(np.abs(c2 - col)) < 1e-8 and np.max(np.abs(r2 - row)) < 1e-8


def test_geodetic_jacobian_against_finite_differences(rng) -> None:
    model = synthetic_rpc(rng, curvature=0.01)
    lon, lat, h = _ground(model, rng, 200)
    jac = model.project(lon, lat, h, jacobian=True).jac_geodetic
    steps = (1e-7, 1e-7, 1e-3)
    for a, eps in enumerate(steps):
        p = [lon.copy(), lat.copy(), h.copy()]
        m = [lon.copy(), lat.copy(), h.copy()]
        p[a] += eps
        m[a] -= eps
        cp, rp = model.image_from_ground(*p)
        cm, rm = model.image_from_ground(*m)
        fd = np.stack([(cp - cm), (rp - rm)], axis=1) / (2 * eps)
        assert np.max(np.abs(fd - jac[:, :, a])) < 1e-6 * np.abs(jac[:, :, a]).max()


def test_enu_jacobian_via_ecef(rng) -> None:
    model = synthetic_rpc(rng, curvature=0.01)
    frame = LocalFrame(model.lon_off, model.lat_off, model.h_off)
    lon, lat, h = _ground(model, rng, 50)
    _, jac_ecef = model.jacobian_ecef(lon, lat, h)
    jac_enu = jac_ecef @ frame.enu_from_ecef_rotation.T
    pts = frame.enu_from_geodetic(lon, lat, h)
    eps = 0.05
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        cp, rp = model.image_from_ground(*frame.geodetic_from_enu(pts + d))
        cm, rm = model.image_from_ground(*frame.geodetic_from_enu(pts - d))
        fd = np.stack([(cp - cm), (rp - rm)], axis=1) / (2 * eps)
        assert np.max(np.abs(fd - jac_enu[:, :, a])) < 1e-6
    assert np.allclose(ecef_from_geodetic(lon, lat, h), frame.ecef_from_enu(pts), atol=1e-6)


def test_sensor_contract(rng) -> None:
    check_sensor_contract(synthetic_rpc(rng), rng)


def test_validity_mask_outside_domain_and_vanishing_denominator(rng) -> None:
    model = synthetic_rpc(rng)
    lon = np.array([model.lon_off, model.lon_off + 10 * model.lon_scale, np.inf])
    lat = np.full(3, model.lat_off)
    p = model.project(lon, lat, model.h_off, jacobian=True)
    assert p.valid.tolist() == [True, False, False]
    assert np.isnan(p.col[1:]).all() and np.isnan(p.jac_geodetic[1:]).all()
    # A denominator that vanishes at L = 0.5: 1 - 2 L.
    den = np.zeros(20)
    den[0], den[1] = 1.0, -2.0
    singular = model.replace(col_den=den)
    q = singular.project(model.lon_off + 0.5 * model.lon_scale, model.lat_off, model.h_off)
    assert not q.valid[0] and np.isnan(q.col[0])


def test_project_many_equals_projecting_model_by_model(rng) -> None:
    """One vectorised pass over several models == each model's own projection (values,
    Jacobians, validity, NaN outside the domain, at a vanishing denominator and for NaN input)."""
    models = [synthetic_rpc(rng, lon0=13.4 + 0.01 * i, curvature=2e-3) for i in range(4)]
    den = np.zeros(20)
    den[0], den[1] = 1.0, -2.0
    models.append(models[0].replace(col_den=den))  # vanishes at L = 0.5
    idx = rng.integers(0, len(models), 200)
    lon, lat, h = _ground(models[0], rng, 200)
    lon[:3] = [models[0].lon_off + 10 * models[0].lon_scale, np.nan, np.inf]
    idx[3], lon[3], lat[3] = 4, models[4].lon_off + 0.5 * models[4].lon_scale, models[4].lat_off
    many = project_many(tuple(models), idx, lon, lat, h, jacobian=True)
    for i, m in enumerate(models):
        s = idx == i
        one = m.project(lon[s], lat[s], h[s], jacobian=True)
        np.testing.assert_array_equal(many.valid[s], one.valid)
        np.testing.assert_allclose(many.col[s], one.col, rtol=0, atol=1e-9)
        np.testing.assert_allclose(many.row[s], one.row, rtol=0, atol=1e-9)
        np.testing.assert_allclose(many.jac_geodetic[s], one.jac_geodetic, rtol=1e-12, atol=1e-9)
    assert not many.valid[:4].any() and np.isnan(many.col[:4]).all()
    assert many.valid[4:].sum() > 150


def test_localisation_on_a_dem_converges_to_the_surface(rng) -> None:
    model = synthetic_rpc(rng)
    lon_g = model.lon_off + model.lon_scale * np.linspace(-1.2, 1.2, 60)
    lat_g = model.lat_off + model.lat_scale * np.linspace(1.2, -1.2, 50)
    glon, glat = np.meshgrid(lon_g, lat_g)
    heights = 100 + 300 * np.sin(6 * (glon - model.lon_off)) * np.cos(8 * (glat - model.lat_off))
    dem = GridDem(heights, lon_g[0], lat_g[0], lon_g[1] - lon_g[0], lat_g[1] - lat_g[0])
    lon_t, lat_t, _ = _ground(model, rng, 300)
    lon_t, lat_t = lon_t * 0.8 + 0.2 * model.lon_off, lat_t * 0.8 + 0.2 * model.lat_off
    h_t = dem.height_at(lon_t, lat_t)
    col, row = model.image_from_ground(lon_t, lat_t, h_t)
    lon, lat, h, ok = model.ground_from_image_dem(col, row, dem)
    assert ok.all()
    assert np.max(np.abs(h - h_t)) < 1e-3
    assert np.max(np.abs(lon - lon_t)) < 1e-8 and np.max(np.abs(lat - lat_t)) < 1e-8


def test_inverse_model_is_only_a_starting_guess(rng) -> None:
    model = synthetic_rpc(rng)
    # A deliberately wrong image→ground RFM (a constant offset of 0.2 in normalised ground).
    lon_num = np.zeros(20)
    lat_num = np.zeros(20)
    den = np.zeros(20)
    den[0] = 1.0
    lon_num[0], lon_num[1] = 0.2, 1.0
    lat_num[0], lat_num[2] = -0.2, -1.0
    bad = model.replace(inverse=RpcInverse(lon_num, den, lat_num, den))
    lon, lat, h = _ground(model, rng, 100)
    col, row = model.image_from_ground(lon, lat, h)
    lon2, lat2 = bad.ground_from_image(col, row, h)
    assert np.max(np.abs(lon2 - lon)) < 1e-9 and np.max(np.abs(lat2 - lat)) < 1e-9


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"col_num": np.zeros(19)}, "col_num.*20 coefficients"),
        ({"row_den": np.full(20, np.nan)}, "row_den.*finite"),
        ({"lon_scale": 0.0}, "lon_scale.*non-zero"),
        ({"h_off": float("nan")}, "h_off.*finite"),
        ({"lat_off": 95.0}, "lat_off"),
        ({"col_scale": "abc"}, "col_scale.*number"),
        ({"col_den": np.zeros(20)}, "identically zero"),
    ],
)
def test_invalid_models_are_rejected_with_the_field_named(rng, change, match) -> None:
    with pytest.raises(InvalidInputError, match=match):
        synthetic_rpc(rng).replace(**change)


def test_localise_outside_the_ground_domain_is_not_converged(rng) -> None:
    """As project: a height or a solution beyond |L|, |P|, |H| <= domain_limit is invalid (the
    polynomial can be inverted there, but it does not describe the sensor)."""
    model = synthetic_rpc(rng)
    lim = model.domain_limit
    lon, lat, h = _ground(model, rng, 3)
    col, row = model.image_from_ground(lon, lat, h)
    h_far = model.h_off + 1.2 * lim * abs(model.h_scale)
    lo, la, ok = model.localise(col, row, np.array([h[0], h_far, h[2]]))
    assert ok.tolist() == [True, False, True]
    assert np.isnan(lo[1]) and np.isnan(la[1]) and np.isfinite(lo[[0, 2]]).all()
    assert not model.project(lon[:1], lat[:1], [h_far]).valid[0]  # the same verdict
    # an image point whose ground solution lies far beyond the domain (at a valid height)
    far_col = model.col_off + 4.0 * lim * model.col_scale
    _, _, ok2 = model.localise([far_col], [model.row_off], [model.h_off])
    assert not ok2[0]

"""Pushbroom collinearity factor: Jacobians vs finite differences, parameter layout, priors."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.pushbroom_reprojection import (
    PPM,
    URAD,
    CorrectionPrior,
    CorrectionSet,
    PushbroomImage,
    PushbroomReprojection,
)
from blockgraph.frames.geodesy import LocalFrame, geodetic_from_ecef
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.sensors.pushbroom.synthetic import AttitudeJitter
from tests.pushbroom.simblock import small_triplet


@pytest.fixture(scope="module")
def model() -> PushbroomModel:
    rng = np.random.default_rng(3)
    return small_triplet(jitter=AttitudeJitter.random(rng, amplitude_rad=1e-6))["fwd"]


def _setup(model: PushbroomModel, cs: CorrectionSet, n: int = 150, seed: int = 0):
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, model.n_cols - 1, n)
    r = rng.uniform(0, model.n_rows - 1, n)
    h = rng.uniform(0, 1500, n)
    p = model.ground_from_image_ecef(c, r, h)
    lon, lat, _ = geodetic_from_ecef(p.mean(axis=0, keepdims=True))
    frame = LocalFrame(float(lon[0]), float(lat[0]), 500.0)
    t0, t1 = model.image_time_span_s
    im = PushbroomImage(model, 0, cs.base_correction(0.5 * (t0 + t1), 0.5 * (t1 - t0)))
    obs = PushbroomReprojection(frame, (im,), 1, cs, np.zeros(n, np.int64), np.arange(n),
                                np.column_stack([c, r]), np.full(n, 0.5))  # fmt: skip
    return obs, frame.enu_from_ecef(p), rng


def test_jacobians_match_central_differences(model: PushbroomModel) -> None:
    cs = CorrectionSet(attitude_order=2, position=True, look_scale=True)
    obs, x, rng = _setup(model, cs)
    theta = rng.normal(0.0, 10.0, cs.n_params)
    pred = obs.predict(x, [theta])
    assert pred.valid.all() and pred.jac_point_px is not None and pred.jac_theta is not None
    for a in range(3):
        d = np.zeros(3)
        d[a] = 5.0
        fd = (obs.predict(x + d, [theta], jacobians=False).predicted_px
              - obs.predict(x - d, [theta], jacobians=False).predicted_px) / 10.0  # fmt: skip
        scale = np.abs(fd).max()
        assert np.abs(fd - pred.jac_point_px[:, :, a]).max() <= 1e-6 * scale
    for q in range(cs.n_params):
        e = np.zeros(cs.n_params)
        e[q] = 5.0
        fd = (obs.predict(x, [theta + e], jacobians=False).predicted_px
              - obs.predict(x, [theta - e], jacobians=False).predicted_px) / 10.0  # fmt: skip
        scale = np.abs(fd).max()
        # projections are exact to ~1e-8 px (float noise): relative 1e-5 of a 10-unit difference
        assert np.abs(fd - pred.jac_theta[:, :, q]).max() <= 1e-5 * scale, cs.param_names[q]


def test_linearized_family_is_whitened_measured_minus_predicted(model: PushbroomModel) -> None:
    cs = CorrectionSet(1)
    obs, x, rng = _setup(model, cs, n=20)
    theta = rng.normal(0.0, 5.0, cs.n_params)
    (fam,) = obs.linearize(x, [theta])
    pred = obs.predict(x, [theta])
    np.testing.assert_allclose(fam.residual, (obs.uv_px - pred.predicted_px) / 0.5, atol=1e-7)
    np.testing.assert_allclose(fam.jac_block, -pred.jac_theta / 0.5, rtol=1e-5, atol=1e-9)
    assert fam.jac_point is not None and fam.jac_point.shape == (20, 2, 3)


def test_parameter_layout_units_and_names() -> None:
    cs = CorrectionSet(1, position=True, look_scale=True)
    assert cs.param_names == ("roll_0_urad", "pitch_0_urad", "yaw_0_urad", "roll_1_urad",
                              "pitch_1_urad", "yaw_1_urad", "along_m", "across_m", "radial_m",
                              "look_scale_ppm")  # fmt: skip
    base = cs.base_correction(10.0, 2.0)
    m = cs.embedding(base)
    theta = np.arange(1.0, 11.0)
    c = base.with_vector(base.to_vector() + m @ theta)
    np.testing.assert_allclose(c.attitude_coeffs_rad, np.array([[1, 4], [2, 5], [3, 6]]) * URAD)
    np.testing.assert_allclose(c.position_coeffs_m[:, 0], [7, 8, 9])
    assert c.look_angle_scale == pytest.approx(10 * PPM)
    with pytest.raises(InvalidInputError):
        CorrectionSet(-1)


def test_increments_add_to_the_models_own_correction(model: PushbroomModel) -> None:
    cs = CorrectionSet(0)
    base = model.identity_correction(0, 0)
    start = base.with_vector(np.r_[[5e-6, -3e-6, 1e-6], np.zeros(4)])
    im = PushbroomImage(model.with_correction(start), 0, start)
    frame = LocalFrame(110.0, 35.0)
    obs = PushbroomReprojection(frame, (im,), 1, cs, np.zeros(0, np.int64), np.zeros(0, np.int64),
                                np.zeros((0, 2)), np.zeros(0))  # fmt: skip
    c = obs.correction(0, [-5.0, 3.0, -1.0])
    np.testing.assert_allclose(c.attitude_coeffs_rad, 0.0, atol=1e-18)


def test_correction_prior_family() -> None:
    cs = CorrectionSet(0, position=True)
    prior = CorrectionPrior.on(2, cs, {"along_m": 10.0, "attitude": 100.0})
    assert prior.size == 2 * 4
    fam = prior.linearize([np.arange(6.0), np.zeros(6)])
    assert fam.residual.shape == (8, 1) and not fam.robust
    assert fam.residual[0, 0] == pytest.approx(-0.0 / 100.0)
    k = int(np.flatnonzero((prior.block_index == 0) & (prior.param_index == 3))[0])
    assert fam.residual[k, 0] == pytest.approx(-3.0 / 10.0)
    assert fam.jac_block is not None and fam.jac_block[k, 0, 3] == pytest.approx(-0.1)


def test_gtsam_custom_factor_matches_the_vectorised_factor(model: PushbroomModel) -> None:
    gtsam = pytest.importorskip("gtsam")
    from blockgraph.factors.pushbroom_reprojection import pushbroom_custom_factor

    cs = CorrectionSet(1)
    obs, x, rng = _setup(model, cs, n=3)
    theta = rng.normal(0.0, 5.0, cs.n_params)
    pred = obs.predict(x, [theta])
    values = gtsam.Values()
    values.insert(0, theta)
    values.insert(1, gtsam.Point3(*x[2]))
    f = pushbroom_custom_factor(obs, 2, 0, 1)
    lin = f.linearize(values)
    a, b = lin.jacobian()
    # GTSAM whitens by 1/sigma (0.5 px): A = J / sigma, b = -(predicted - measured) / sigma
    np.testing.assert_allclose(
        b * 0.5, obs.uv_px[2] - pred.predicted_px[2], atol=1e-7
    )  # b = -error
    np.testing.assert_allclose(
        a * 0.5, np.hstack([pred.jac_theta[2], pred.jac_point_px[2]]), rtol=1e-5, atol=1e-9
    )

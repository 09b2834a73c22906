"""Truth recovery on simulated pushbroom blocks, and degenerate set-ups diagnosed.

Truth: nominal models (what the adjustment gets) and truth models = nominal with a known
attitude correction; image noise 0.3 px, survey noise 0.2 m / 0.3 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom, predicted_check_rmse
from blockgraph.errors import UnderconstrainedError
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.sensors.pushbroom.synthetic import CircularOrbit, synthetic_pushbroom
from tests.pushbroom.simblock import grid_uv, long_strip, simulate, small_triplet


def _truth(
    models: list[PushbroomModel], rng: np.random.Generator, order: int, sigma_urad: float = 20.0
):
    truth, theta = [], {}
    for m in models:
        base = m.identity_correction(order, 0)
        v = base.to_vector()
        th = rng.normal(0.0, sigma_urad, 3 * (order + 1))
        v[: th.size] = th * 1e-6
        truth.append(m.with_correction(base.with_vector(v)))
        theta[m.name] = th
    return truth, theta


@pytest.fixture(scope="module")
def triplet_run():
    rng = np.random.default_rng(11)
    tri = small_triplet()
    nominal = [tri[k] for k in ("fwd", "nad", "bwd")]
    truth, theta = _truth(nominal, rng, order=1)
    sim = simulate(nominal, truth, rng, gcp_uv=grid_uv(nominal[1], 3, 3, 0.15),
                   check_uv=grid_uv(nominal[1], 10, 10, 0.2), n_ties=400, reference=1)  # fmt: skip
    opts = PushbroomOptions(attitude_order=1, gcp_sigma_xy_m=0.2, gcp_sigma_h_m=0.3)
    return sim, theta, adjust_pushbroom(sim.block, opts)


def test_triplet_attitude_within_three_sigma(triplet_run) -> None:
    _, theta, adj = triplet_run
    sol = adj.solution
    assert sol.converged
    for est in sol.estimates:
        z = (est.values - theta[est.group]) / est.sigmas
        assert np.all(np.abs(z) < 3.0), (est.group, z)
    assert 0.7 < np.sqrt(sol.sigma0_squared) < 1.3


def test_triplet_check_rmse_matches_covariance_prediction(triplet_run) -> None:
    sim, _, adj = triplet_run
    pred = predicted_check_rmse(adj, sim.survey_sigma_xy_m, sim.survey_sigma_h_m)
    assert pred["count"] == adj.checkpoints.n_observations > 100
    assert abs(adj.checkpoints.rmse_px / pred["rmse_px"] - 1.0) < 0.10, (
        adj.checkpoints.rmse_px,
        pred,
    )
    assert adj.initial_checkpoints.rmse_px > 5 * adj.checkpoints.rmse_px
    assert adj.rpc_fit_max_px < 0.01


@pytest.fixture(scope="module")
def strip() -> PushbroomModel:
    return long_strip()


def test_four_corner_gcps_give_subpixel_checks(strip: PushbroomModel) -> None:
    rng = np.random.default_rng(5)
    truth, theta = _truth([strip], rng, order=1, sigma_urad=30.0)
    corners = grid_uv(strip, 2, 2, 0.02)
    sim = simulate(
        [strip], truth, rng, gcp_uv=corners, check_uv=grid_uv(strip, 5, 12, 0.08), reference=0
    )
    # 8 GCP observations for 6 parameters: sigma0 from 2 degrees of freedom is too noisy to
    # scale the covariance, so the test uses the a-priori sigmas.
    adj = adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=1, gcp_sigma_xy_m=0.2,
                                                       gcp_sigma_h_m=0.3, scale_covariance=False))  # fmt: skip
    assert adj.solution.converged and adj.gcps.count == 4
    assert adj.initial_checkpoints.rmse_px > 5.0
    assert adj.checkpoints.rmse_px < 1.0, adj.checkpoints
    est = adj.solution.estimates[0]
    assert np.all(np.abs(est.values - theta["strip"]) < 3 * est.sigmas)


def test_gcps_on_one_line_are_underconstrained(strip: PushbroomModel) -> None:
    rng = np.random.default_rng(6)
    truth, _ = _truth([strip], rng, order=1)
    cols = np.linspace(200, strip.n_cols - 200, 6)
    sim = simulate([strip], truth, rng, gcp_uv=(cols, np.full(6, 9000.0)), reference=0)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=1))
    assert {"strip.roll_1_urad", "strip.pitch_1_urad"} <= set(exc.value.free)
    # order 0 is determined by the same line of GCPs
    adj = adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=0, rpc_fit=False))
    assert adj.solution.converged


def test_order_higher_than_the_gcps_support_is_underconstrained(strip: PushbroomModel) -> None:
    rng = np.random.default_rng(7)
    truth, _ = _truth([strip], rng, order=1)
    sim = simulate(
        [strip],
        truth,
        rng,
        gcp_uv=(np.array([500.0, 2500.0, 4500.0]), np.array([1000.0, 10000.0, 19000.0])),
        reference=0,
    )
    with pytest.raises(UnderconstrainedError) as exc:
        adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=3))
    assert any(n.endswith("_3_urad") for n in exc.value.free), exc.value.free
    assert "free direction" in str(exc.value)


def test_blunders_are_flagged_and_do_not_bias(strip: PushbroomModel) -> None:
    rng = np.random.default_rng(8)
    truth, theta = _truth([strip], rng, order=0)
    sim = simulate(
        [strip],
        truth,
        rng,
        gcp_uv=grid_uv(strip, 3, 5),
        check_uv=grid_uv(strip, 3, 3, 0.2),
        reference=0,
    )
    o = sim.block.observations
    col = o.col.copy()
    col[[2, 7]] += 25.0  # two GCP observations off by 25 px
    from dataclasses import replace

    block = replace(sim.block, observations=replace(o, col=col))
    adj = adjust_pushbroom(block, PushbroomOptions(attitude_order=0, rpc_fit=False))
    flagged = {o.point[adj.info.obs_index[k]] for k in np.flatnonzero(adj.solution.outliers)}
    assert flagged == {o.point[2], o.point[7]}
    est = adj.solution.estimates[0]
    assert np.all(np.abs(est.values - theta["strip"]) < 3 * est.sigmas)


def test_look_angle_scale_and_position_bias_recovered(strip: PushbroomModel) -> None:
    rng = np.random.default_rng(9)
    base = strip.identity_correction(0, 0)
    v = base.to_vector()
    v[:3] = [20e-6, -10e-6, 30e-6]
    v[-1] = 150e-6  # look-angle scale 150 ppm
    sim = simulate([strip], [strip.with_correction(base.with_vector(v))], rng,
                   gcp_uv=grid_uv(strip, 4, 6), check_uv=grid_uv(strip, 5, 10, 0.1))  # fmt: skip
    opts = PushbroomOptions(attitude_order=0, look_scale=True, gcp_sigma_xy_m=0.2,
                            gcp_sigma_h_m=0.3, rpc_fit=False)  # fmt: skip
    est = adjust_pushbroom(sim.block, opts).solution.estimates[0]
    truth = np.array([20.0, -10.0, 30.0, 150.0])
    assert est.names[-1] == "look_scale_ppm"
    assert np.all(np.abs(est.values - truth) < 3 * est.sigmas), (est.values, est.sigmas)
    # A position bias is nearly confounded with the attitude on one image: with the ephemeris
    # accuracy as a prior the adjustment stays determined and the attitude still recovers.
    opts = PushbroomOptions(attitude_order=0, position=True, position_prior_sigma_m=5.0, look_scale=True,
                            gcp_sigma_xy_m=0.2, gcp_sigma_h_m=0.3, rpc_fit=False)  # fmt: skip
    adj = adjust_pushbroom(sim.block, opts)
    est = adj.solution.estimates[0]
    assert adj.solution.converged and np.all(est.sigmas[3:6] < 5.0)
    assert est.names[3:6] == ("along_m", "across_m", "radial_m")
    # every estimate within 3 sigma of the truth, the position bias (truth 0) included
    # (measured: along/across/radial -0.03 / -0.02 / 0.00 m, sigmas 4.4 m)
    truth_all = np.array([20.0, -10.0, 30.0, 0.0, 0.0, 0.0, 150.0])
    assert np.all(np.abs(est.values - truth_all) < 3 * est.sigmas), (est.values, est.sigmas)
    assert adj.checkpoints.rmse_px < 0.7


def test_scenes_of_one_strip_share_one_attitude_law() -> None:
    """Three scenes of one strip in one correction group (tau over the strip), GCPs only at the
    strip's corners and mid-edges: the middle scene's 2 GCPs alone could not fix an order-2 law."""
    from blockgraph.factors.pushbroom_reprojection import CorrectionSet
    from blockgraph.sensors.pushbroom.synthetic import split_strip

    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    strip = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=4000, n_rows=24500, gsd_m=2.1, name="s")  # fmt: skip
    scenes = split_strip(strip, 8500, 500)
    spans = np.array([m.image_time_span_s for m in scenes])
    t0, t1 = spans.min(), spans.max()
    rng = np.random.default_rng(12)
    theta = rng.normal(0.0, 15.0, 9)  # order 2 over the strip, µrad
    cs = CorrectionSet(2)
    base = cs.base_correction(0.5 * (t0 + t1), 0.5 * (t1 - t0))
    corr = base.with_vector(base.to_vector() + cs.embedding(base) @ theta)
    truth = [m.with_correction(corr) for m in scenes]
    c = np.array([0.02, 0.98]) * (strip.n_cols - 1)
    r = np.array([0.02, 0.5, 0.98]) * (strip.n_rows - 1)
    groups = {m.name: "pass" for m in scenes}
    sim = simulate(scenes, truth, rng, gcp_uv=(np.tile(c, 3), np.repeat(r, 2)), check_uv=grid_uv(strip, 4, 12, 0.05),
                   reference_model=strip.with_correction(corr), groups=groups)  # fmt: skip
    adj = adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=2, gcp_sigma_xy_m=0.2,
                                                       gcp_sigma_h_m=0.3, rpc_fit=False, scale_covariance=False))  # fmt: skip
    (est,) = adj.solution.estimates
    assert est.images == tuple(m.name for m in scenes)
    assert est.time_ref_s == pytest.approx(0.5 * (t0 + t1))
    assert np.all(np.abs(est.values - theta) < 3 * est.sigmas), (est.values - theta) / est.sigmas
    assert adj.checkpoints.rmse_px < 1.0

"""Truth-based satellite adjustment: recovered biases within 3 sigma, check RMSE as predicted."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite, predicted_check_rmse
from blockgraph.factors.bias import BiasModel
from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block


@pytest.fixture(scope="module")
def sim():
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=30, n_check=300, n_tie=800)
    )
    return simulate_zy3_block(spec, seed=11)


def _block(sim) -> SatelliteBlock:
    pts = sim.points.delivered()
    obs = sim.observations.delivered(sim.image_names, list(sim.points.ids))
    return SatelliteBlock(sim.rpcs, pts, obs, sim.strips)


def test_affine_bias_recovered_within_three_sigma(sim) -> None:
    adj = adjust_satellite(
        _block(sim),
        SatelliteOptions(bias=BiasModel.AFFINE, scope=BiasScope.SCENE),
        write_back_rpcs=False,
    )
    assert adj.result.converged
    for scene in sim.scenes:
        est = adj.result.image_bias(scene.name)
        truth = np.concatenate([scene.bias_affine_col_px, scene.bias_affine_row_px])
        # The affine is a fit to the true bias field; allow its own residual on top of 3 sigma.
        tol = 3 * est.sigmas + 2 * scene.bias_affine_residual_px
        assert np.all(np.abs(est.values - truth) <= tol), (
            scene.name,
            est.values - truth,
            est.sigmas,
        )
    assert adj.initial_checkpoints.rmse_px > 5 * adj.checkpoints.rmse_px


def test_check_rmse_within_ten_percent_of_prediction(sim) -> None:
    adj = adjust_satellite(
        _block(sim),
        SatelliteOptions(bias=BiasModel.AFFINE, scope=BiasScope.SCENE),
        write_back_rpcs=False,
    )
    spec = sim.spec.observations
    pred = predicted_check_rmse(adj, spec.gcp_sigma_xy_m, spec.gcp_sigma_h_m)
    assert pred["count"] == adj.checkpoints.n_observations
    ratio = adj.checkpoints.rmse_px / pred["rmse_px"]
    assert 0.9 <= ratio <= 1.1, (adj.checkpoints.rmse_px, pred)


def test_virtual_strip_matches_scene_scope_with_fewer_parameters(sim) -> None:
    block = _block(sim)
    scene = adjust_satellite(block, SatelliteOptions(scope=BiasScope.SCENE), write_back_rpcs=False)
    strip = adjust_satellite(
        block, SatelliteOptions(scope=BiasScope.VIRTUAL_STRIP), write_back_rpcs=False
    )
    assert len(strip.result.bias) == 3 and len(scene.result.bias) == 6
    assert strip.checkpoints.rmse_px <= 1.1 * scene.checkpoints.rmse_px
    for s in strip.info.strip_shifts:
        for p in s.pairs:
            assert p.max_dev_px < 0.05  # adjacent scenes' RPCs agree on their overlap


def test_ill_conditioned_poly2_is_diagnosed_not_returned() -> None:
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.simulation.satellite import Kompsat3aSpec, simulate_kompsat3a_block

    sim = simulate_kompsat3a_block(
        Kompsat3aSpec(observations=ObservationSpec(n_gcp=30, n_check=50, n_tie=0)), seed=0
    )
    block = SatelliteBlock(
        sim.rpcs,
        sim.points.delivered(),
        sim.observations.delivered(sim.image_names, list(sim.points.ids)),
    )
    gcps = tuple(
        p for p, r in zip(block.points.ids, block.points.roles, strict=True) if r.value == "gcp"
    )
    # 6 GCPs for the 12 poly2 parameters: exactly determined, sigmas of hundreds of px.
    with pytest.raises(UnderconstrainedError, match="practically undetermined") as info:
        adjust_satellite(
            block, SatelliteOptions(bias=BiasModel.POLY2, gcp_ids=gcps[:6]), write_back_rpcs=False
        )
    assert info.value.free and all(n.startswith("k3a.") for n in info.value.free)
    # Enough GCPs: determined, and the same model is accurate.
    ok = adjust_satellite(
        block, SatelliteOptions(bias=BiasModel.POLY2, gcp_ids=gcps), write_back_rpcs=False
    )
    assert ok.checkpoints.rmse_px < 2.0
    # The affine from 6 GCPs is fine.
    assert (
        adjust_satellite(
            block, SatelliteOptions(bias=BiasModel.AFFINE, gcp_ids=gcps[:6]), write_back_rpcs=False
        ).checkpoints.rmse_px
        < 2.5
    )


def test_tukey_rejecting_noisy_control_says_so_instead_of_asking_for_more_gcps() -> None:
    """A GCP table 25x noisier than its declared sigma: Tukey rejects nearly every ray and the
    redundancy goes negative. The error must say the loss rejected them (with names and the
    median normalised residual), not "add GCPs" to a user who gave 10 of them."""
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
    from tests.sensors.rpc_factory import synthetic_rpc

    rng = np.random.default_rng(11)
    m = synthetic_rpc(rng, name="img")
    n = 10
    lon = m.lon_off + 0.5 * m.lon_scale * rng.uniform(-1, 1, n)
    lat = m.lat_off + 0.5 * m.lat_scale * rng.uniform(-1, 1, n)
    h = np.full(n, m.h_off)
    c, r = m.image_from_ground(lon, lat, h)
    ids = tuple(f"g{j}" for j in range(n))
    pts = GroundPoints(ids, (PointRole.GCP,) * n, lon, lat, h, [np.nan] * n, [np.nan] * n)
    noise = 25.0 * rng.standard_normal((2, n))
    obs = ImageObservations(("img",) * n, ids, c + 3.0 + noise[0], r - 2.0 + noise[1], [1.0] * n)
    block = SatelliteBlock((m,), pts, obs)
    with pytest.raises(UnderconstrainedError, match=r"tukey loss rejected \d+ of 10 image observations \(e\.g\. \(img, g\d\).*median normalised image residual.*--robust huber"):  # fmt: skip
        adjust_satellite(block, SatelliteOptions(bias=BiasModel.AFFINE))
    # huber keeps every ray (down-weighted): the same table adjusts
    from blockgraph.factors.robust import RobustLoss

    adj = adjust_satellite(block, SatelliteOptions(bias=BiasModel.AFFINE, robust=RobustLoss.HUBER))
    assert adj.result.redundancy > 0

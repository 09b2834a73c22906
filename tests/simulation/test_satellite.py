"""Satellite blocks: truth-based checks of geometry, RPC bias, observations, blunders, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.simulation.satellite import (
    Kompsat3aSpec,
    ObservationSpec,
    PerturbationSpec,
    SatelliteBlock,
    SatelliteView,
    Zy3BlockSpec,
    simulate_kompsat3a_block,
    simulate_zy3_block,
)

OBS = ObservationSpec(
    n_gcp=60,
    n_check=20,
    n_tie=400,
    sigma_px=0.3,
    tie_blunder_fraction=0.1,
    gcp_blunder_count=2,
    blunder_px=(5.0, 30.0),
)
SMALL = Zy3BlockSpec(
    scenes_per_pass=(2, 3),
    views=(SatelliteView.NADIR, SatelliteView.FORWARD),
    terrain_spacing_m=400.0,
    observations=OBS,
)


@pytest.fixture(scope="module")
def block() -> SatelliteBlock:
    return simulate_zy3_block(SMALL, seed=11)


@pytest.fixture(scope="module")
def kompsat() -> SatelliteBlock:
    return simulate_kompsat3a_block(Kompsat3aSpec(terrain_spacing_m=60.0), seed=3)


def gsd_m(model, col: float, row: float, h: float) -> tuple[float, float]:
    lon, lat = model.ground_from_image([col, col + 1, col], [row, row, row + 1], [h] * 3)
    f = LocalFrame(float(lon[0]), float(lat[0]), h)
    p = f.enu_from_geodetic(lon, lat, h)
    return float(np.linalg.norm(p[1] - p[0])), float(np.linalg.norm(p[2] - p[0]))


def test_layout_passes_views_scenes(block: SatelliteBlock) -> None:
    assert len(block.scenes) == (2 + 3) * 2
    strips = block.strips
    assert set(strips.values()) == {"zy3_p0_nad", "zy3_p0_fwd", "zy3_p1_nad", "zy3_p1_fwd"}
    nad = [s for s in block.scenes if s.view is SatelliteView.NADIR]
    assert nad[0].true_model.n_cols == 24000 and nad[0].true_model.n_rows == 12000
    c, r = gsd_m(nad[0].true_model, 12000.0, 6000.0, 800.0)
    assert c == pytest.approx(2.1, rel=0.03) and r == pytest.approx(2.1, rel=0.03)


def test_adjacent_scenes_share_the_strip_geometry(block: SatelliteBlock) -> None:
    # A ground point in the overlap of scenes k and k+1 of one strip: rows differ by exactly the step.
    p1 = [s for s in block.scenes if s.strip == "zy3_p1_nad"]
    step = p1[1].first_strip_row - p1[0].first_strip_row
    assert step == 12000 - 400
    lon, lat = p1[0].true_model.ground_from_image(
        [5000.0, 17000.0], [11800.0, 11900.0], [900.0, 900.0]
    )
    c0, r0 = p1[0].true_model.image_from_ground(lon, lat, 900.0)
    c1, r1 = p1[1].true_model.image_from_ground(lon, lat, 900.0)
    np.testing.assert_allclose(c1, c0, atol=1e-6)
    np.testing.assert_allclose(r1, r0 - step, atol=1e-6)


def test_forward_view_looks_about_22_degrees_ahead(block: SatelliteBlock) -> None:
    fwd = next(s for s in block.scenes if s.view is SatelliteView.FORWARD).true_model
    e = fwd.extent()
    row = 0.5 * (e.row_min + e.row_max)
    pose = fwd.pose_at_time(fwd.time_from_row(np.array([row])))
    ground = fwd.ground_from_image_ecef(
        np.array([0.5 * (e.col_min + e.col_max)]), np.array([row]), np.array([800.0])
    )
    los = ground[0] - pose.position_ecef[0]
    nadir = -pose.position_ecef[0]
    angle = np.degrees(np.arccos(los @ nadir / np.linalg.norm(los) / np.linalg.norm(nadir)))
    assert 20.0 < angle < 24.0


def test_observations_through_true_models_equal_truth_to_the_noise(block: SatelliteBlock) -> None:
    obs, pts = block.observations, block.points
    for i, s in enumerate(block.scenes):
        k = np.flatnonzero(obs.image_index == i)
        j = obs.point_index[k]
        c, r = s.true_model.image_from_ground(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        np.testing.assert_allclose(obs.col_true_px[k], c, atol=1e-6)
        np.testing.assert_allclose(obs.row_true_px[k], r, atol=1e-6)
        e = s.true_model.extent()
        assert (c >= e.col_min + 5).all() and (r <= e.row_max - 5).all()
    clean = ~obs.is_blunder
    res = np.concatenate(
        [(obs.col_px - obs.col_true_px)[clean], (obs.row_px - obs.row_true_px)[clean]]
    )
    assert res.std() == pytest.approx(OBS.sigma_px, rel=0.08)
    assert np.abs(res).max() < 6 * OBS.sigma_px
    # Ground truth lies on the terrain.
    np.testing.assert_allclose(
        block.terrain.height_at(pts.lon_deg, pts.lat_deg), pts.h_m, atol=1e-9
    )


def test_points_roles_views_and_blunders(block: SatelliteBlock) -> None:
    pts, obs = block.points, block.observations
    assert (
        (pts.roles == "gcp").sum() == 60
        and (pts.roles == "check").sum() == 20
        and (pts.roles == "tie").sum() == 400
    )
    views = obs.views_per_point(pts.size)
    assert (views[pts.roles == "tie"] >= 2).all() and (views >= 1).all()
    bl = obs.is_blunder
    assert bl.sum() == 40 + 2
    assert (pts.roles[obs.point_index[bl]] == "gcp").sum() == 2
    mag = np.hypot(obs.blunder_col_px, obs.blunder_row_px)[bl]
    assert (mag >= 5.0).all() and (mag <= 30.0).all()
    # One blunder per blundered point.
    assert np.unique(obs.point_index[bl]).size == bl.sum()


def test_delivered_rpcs_fit_the_perturbed_models(block: SatelliteBlock) -> None:
    for s in block.scenes:
        assert s.fit.check_rms_px < 0.01 and s.fit.check_max_px < 0.01
        # ... and not the true model: the RPC bias is what the perturbation made.
        assert np.hypot(*s.bias_mean_px) > 0.5


def test_rpc_bias_at_gcps_is_in_the_intended_range(block: SatelliteBlock) -> None:
    obs, pts = block.observations, block.points
    gcp = pts.roles[obs.point_index] == "gcp"
    for i, s in enumerate(block.scenes):
        k = np.flatnonzero((obs.image_index == i) & gcp)
        j = obs.point_index[k]
        c, r = s.rpc.image_from_ground(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        np.testing.assert_allclose(block.rpc_bias_col_px[k], obs.col_true_px[k] - c, atol=1e-9)
        mag = np.hypot(block.rpc_bias_col_px[k], block.rpc_bias_row_px[k])
        assert (mag > 1.0).all() and (mag < 30.0).all(), s.name


def test_rpc_bias_is_shift_plus_drift_consistent_along_the_strip(block: SatelliteBlock) -> None:
    for strip in ("zy3_p1_nad", "zy3_p1_fwd"):
        sc = [s for s in block.scenes if s.strip == strip]
        # Within a scene: nearly affine (attitude/ephemeris errors), a few mpx of residual.
        assert max(s.bias_affine_residual_px for s in sc) < 0.05
        # Along the strip: the shift of scene k moves by the in-scene drift times the scene step
        # (one smooth bias per strip: the virtual-strip premise).
        scale = 0.5 * max(sc[0].true_model.n_cols, sc[0].true_model.n_rows)
        step_v = (sc[1].first_strip_row - sc[0].first_strip_row) / scale
        for a, b in zip(sc[:-1], sc[1:], strict=True):
            np.testing.assert_allclose(
                b.bias_affine_col_px[0] - a.bias_affine_col_px[0],
                a.bias_affine_col_px[2] * step_v,
                atol=0.03,
            )
            np.testing.assert_allclose(
                b.bias_affine_row_px[0] - a.bias_affine_row_px[0],
                a.bias_affine_row_px[2] * step_v,
                atol=0.03,
            )
    # The affine truth predicts the per-observation bias field.
    obs = block.observations
    s = block.scenes[0]
    k = obs.image_index == 0
    scale = 0.5 * max(s.true_model.n_cols, s.true_model.n_rows)
    c_rpc = obs.col_true_px[k] - block.rpc_bias_col_px[k]
    r_rpc = obs.row_true_px[k] - block.rpc_bias_row_px[k]
    u, v = (
        (c_rpc - 0.5 * (s.true_model.n_cols - 1)) / scale,
        (r_rpc - 0.5 * (s.true_model.n_rows - 1)) / scale,
    )
    pred = s.bias_affine_col_px[0] + s.bias_affine_col_px[1] * u + s.bias_affine_col_px[2] * v
    assert np.abs(pred - block.rpc_bias_col_px[k]).max() < 0.1


def test_no_perturbation_means_no_bias() -> None:
    spec = Zy3BlockSpec(scenes_per_pass=(1, 1), views=(SatelliteView.NADIR,), terrain_spacing_m=500.0, perturbation=PerturbationSpec.none(),
                        observations=ObservationSpec(n_gcp=10, n_check=0, n_tie=20))  # fmt: skip
    b = simulate_zy3_block(spec, seed=0)
    assert np.abs(b.rpc_bias_col_px).max() < 1e-5 and np.abs(b.rpc_bias_row_px).max() < 1e-5


def test_same_seed_same_block() -> None:
    spec = Zy3BlockSpec(
        scenes_per_pass=(1, 2),
        views=(SatelliteView.NADIR,),
        terrain_spacing_m=500.0,
        observations=ObservationSpec(n_gcp=10, n_check=5, n_tie=50),
    )
    a, b, c = (
        simulate_zy3_block(spec, seed=5),
        simulate_zy3_block(spec, seed=5),
        simulate_zy3_block(spec, seed=6),
    )
    np.testing.assert_array_equal(a.observations.col_px, b.observations.col_px)
    np.testing.assert_array_equal(a.points.lon_deg, b.points.lon_deg)
    np.testing.assert_array_equal(a.rpc_bias_row_px, b.rpc_bias_row_px)
    np.testing.assert_array_equal(a.scenes[0].rpc.col_num, b.scenes[0].rpc.col_num)
    assert not np.array_equal(a.points.lon_deg, c.points.lon_deg)


def test_kompsat3a_scene(kompsat: SatelliteBlock) -> None:
    s = kompsat.scenes[0]
    assert s.true_model.n_cols == 24000 and s.true_model.n_rows == 24000
    c, r = gsd_m(s.true_model, 12000.0, 12000.0, 200.0)
    assert 0.5 < c < 0.65 and 0.5 < r < 0.65  # 0.55 m at nadir, a little more off nadir
    assert s.fit.check_rms_px < 0.01
    mag = np.hypot(kompsat.rpc_bias_col_px, kompsat.rpc_bias_row_px)
    assert mag.min() > 1.0 and mag.max() < 35.0
    assert (kompsat.points.roles == "gcp").sum() == 90 and (
        kompsat.points.roles == "tie"
    ).sum() == 0


def test_invalid_specs() -> None:
    with pytest.raises(InvalidInputError):
        Zy3BlockSpec(scenes_per_pass=())
    with pytest.raises(InvalidInputError):
        Zy3BlockSpec(overlap_rows=20000)
    with pytest.raises(InvalidInputError):
        ObservationSpec(sigma_px=0.0)
    with pytest.raises(InvalidInputError):
        PerturbationSpec(attitude_offset_urad=(5.0, 1.0))
    with pytest.raises(InvalidInputError):
        simulate_kompsat3a_block(
            Kompsat3aSpec(observations=ObservationSpec(n_gcp=5, n_check=0, n_tie=10))
        )


def test_strip_products_share_the_scene_truth(block: SatelliteBlock) -> None:
    sb = block.as_strip_products()
    assert [s.name for s in sb.scenes] == ["zy3_p0_nad", "zy3_p0_fwd", "zy3_p1_nad", "zy3_p1_fwd"]
    nad1 = sb.scenes[2].true_model
    assert nad1.n_rows == 3 * (12000 - 400) + 400
    obs, pts = sb.observations, sb.points
    for i, s in enumerate(sb.scenes):
        assert s.fit.check_max_px < 0.01
        k = np.flatnonzero(obs.image_index == i)
        j = obs.point_index[k]
        c, r = s.true_model.image_from_ground(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        np.testing.assert_allclose(obs.col_true_px[k], c, atol=1e-6)
        np.testing.assert_allclose(obs.row_true_px[k], r, atol=1e-6)
    key = obs.image_index * pts.size + obs.point_index
    assert np.unique(key).size == obs.size
    # Each (strip, point) pair of the scene block survives exactly once.
    strip_of = np.array(
        [
            [p.name for p in sb.scenes].index(block.scenes[i].strip)
            for i in block.observations.image_index
        ]
    )
    assert np.unique(strip_of * pts.size + block.observations.point_index).size == obs.size
    # Scene and strip RPCs fit the same perturbed geometry: the same bias at the same ground point.
    scene_k = {
        (int(block.observations.point_index[k]), int(strip_of[k])): k
        for k in range(block.observations.size)
    }
    for kk in range(0, obs.size, 7):
        k = scene_k[(int(obs.point_index[kk]), int(obs.image_index[kk]))]
        assert abs(sb.rpc_bias_col_px[kk] - block.rpc_bias_col_px[k]) < 1e-4
        assert abs(sb.rpc_bias_row_px[kk] - block.rpc_bias_row_px[k]) < 1e-4
    assert sb.observations.is_blunder.sum() <= block.observations.is_blunder.sum()


def test_single_scene_block_has_no_strip_products(kompsat: SatelliteBlock) -> None:
    with pytest.raises(InvalidInputError):
        kompsat.as_strip_products()


def test_attitude_jitter_is_truth_the_rpc_cannot_follow() -> None:
    spec = Zy3BlockSpec(scenes_per_pass=(2,), views=(SatelliteView.NADIR,), terrain_spacing_m=500.0, jitter_urad=1.0,
                        observations=ObservationSpec(n_gcp=30, n_check=0, n_tie=50))  # fmt: skip
    b = simulate_zy3_block(spec, seed=0)
    obs, pts = b.observations, b.points
    for i, s in enumerate(b.scenes):
        assert (
            0.05 < s.fit.check_rms_px < 0.5
        )  # the jitter (~0.24 px per µrad) stays in the RPC bias
        k = np.flatnonzero(obs.image_index == i)
        j = obs.point_index[k]
        c, r = s.true_model.image_from_ground(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        np.testing.assert_allclose(obs.col_true_px[k], c, atol=1e-6)
    with pytest.raises(InvalidInputError):
        Zy3BlockSpec(jitter_urad=-1.0)

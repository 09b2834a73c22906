"""UAV blocks: flight plan geometry, GPS noise and jumps, observations, blunders, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.simulation.uav import (
    FlightPlan,
    UavBlock,
    UavSpec,
    flight_plan_poses,
    simulate_uav_block,
)

PLAN = FlightPlan(
    width_m=200.0,
    length_m=250.0,
    altitude_agl_m=80.0,
    gsd_m=0.025,
    forward_overlap=0.75,
    side_overlap=0.6,
)
SPEC = UavSpec(plan=PLAN, gps_sigma_h_m=0.8, gps_sigma_v_m=1.5, gps_jump_fraction=0.1, gps_jump_m=10.0, n_gcp=6, n_check=8,
               n_tie=1500, sigma_px=0.5, tie_blunder_fraction=0.2, gcp_blunder_count=1, blunder_px=(10.0, 50.0))  # fmt: skip


@pytest.fixture(scope="module")
def block() -> UavBlock:
    return simulate_uav_block(SPEC, seed=21)


def test_flight_plan_overlap_and_gsd(block: UavBlock) -> None:
    xy, heading = flight_plan_poses(PLAN)
    assert len(block.cameras) == xy.shape[0]
    # Consecutive images of a strip are one base apart: footprint along track * (1 - overlap).
    base = PLAN.footprint_along_m * (1 - PLAN.forward_overlap)
    same_strip = heading[1:] == heading[:-1]
    d = np.linalg.norm(np.diff(xy, axis=0), axis=1)[same_strip]
    np.testing.assert_allclose(d, base, rtol=1e-12)
    # GSD at the image centre: one pixel on the ground ≈ gsd_m (terrain relief changes it a bit).
    cam = block.cameras[len(block.cameras) // 2]
    k = cam.intrinsics
    h = float(
        block.terrain.height_at(np.array([block.frame.lon0_deg]), np.array([block.frame.lat0_deg]))[
            0
        ]
    )
    lon, lat = cam.ground_from_image([k.cx_px, k.cx_px + 1], [k.cy_px, k.cy_px], h)
    p = block.frame.enu_from_geodetic(lon, lat, h)
    assert np.linalg.norm(p[1] - p[0]) == pytest.approx(PLAN.gsd_m, rel=0.3)
    assert k.fx_px == pytest.approx(PLAN.altitude_agl_m / PLAN.gsd_m)


def test_gps_noise_statistics_match_sigma(block: UavBlock) -> None:
    err = block.gps_enu - block.centres_enu - block.gps_jump_enu
    ok = ~block.gps_outlier
    n = ok.sum()
    assert n > 80
    horiz = err[ok, :2].ravel()
    # std within ~4 standard errors of the sigma; means near zero.
    assert horiz.std() == pytest.approx(SPEC.gps_sigma_h_m, rel=4 / np.sqrt(2 * horiz.size))
    assert err[ok, 2].std() == pytest.approx(SPEC.gps_sigma_v_m, rel=4 / np.sqrt(2 * n))
    assert abs(horiz.mean()) < 4 * SPEC.gps_sigma_h_m / np.sqrt(horiz.size)


def test_gps_jumps_are_recorded(block: UavBlock) -> None:
    n_img = len(block.cameras)
    assert block.gps_outlier.sum() == round(0.1 * n_img)
    np.testing.assert_allclose(np.linalg.norm(block.gps_jump_enu[block.gps_outlier], axis=1), 10.0)
    assert not block.gps_jump_enu[~block.gps_outlier].any()


def test_observations_equal_truth_to_the_noise(block: UavBlock) -> None:
    obs = block.observations
    pts_enu = block.points_enu
    for i in range(0, len(block.cameras), 17):
        k = obs.image_index == i
        p = block.cameras[i].project_enu(pts_enu[obs.point_index[k]])
        np.testing.assert_allclose(obs.col_true_px[k], p.col, atol=1e-6)
        np.testing.assert_allclose(obs.row_true_px[k], p.row, atol=1e-6)
    clean = ~obs.is_blunder
    res = np.concatenate([obs.noise_col_px[clean], obs.noise_row_px[clean]])
    assert res.std() == pytest.approx(SPEC.sigma_px, rel=0.05)
    np.testing.assert_allclose(
        block.terrain.height_at(block.points.lon_deg, block.points.lat_deg),
        block.points.h_m,
        atol=1e-9,
    )


def test_points_and_blunders(block: UavBlock) -> None:
    pts, obs = block.points, block.observations
    assert (
        (pts.roles == "gcp").sum() == 6
        and (pts.roles == "check").sum() == 8
        and (pts.roles == "tie").sum() == 1500
    )
    views = obs.views_per_point(pts.size)
    assert (views[pts.roles == "tie"] >= 2).all() and (views[pts.roles != "tie"] >= 2).all()
    bl = obs.is_blunder
    assert bl.sum() == 300 + 1 and np.unique(obs.point_index[bl]).size == bl.sum()
    mag = np.hypot(obs.blunder_col_px, obs.blunder_row_px)[bl]
    assert (mag >= 10.0).all() and (mag <= 50.0).all()
    # Survey noise of the targets at the declared sigmas (few points: loose bound).
    ctrl = pts.roles != "tie"
    d = (
        block.frame.enu_from_geodetic(
            pts.surveyed_lon_deg[ctrl], pts.surveyed_lat_deg[ctrl], pts.surveyed_h_m[ctrl]
        )
        - pts_enu_of(block)[ctrl]
    )
    assert (
        np.abs(d[:, :2]).max() < 5 * SPEC.gcp_sigma_xy_m
        and np.abs(d[:, 2]).max() < 5 * SPEC.gcp_sigma_h_m
    )


def pts_enu_of(block: UavBlock) -> np.ndarray:
    return block.points_enu


def test_same_seed_same_block() -> None:
    small = UavSpec(
        plan=FlightPlan(width_m=100.0, length_m=100.0), n_tie=200, gps_jump_fraction=0.2
    )
    a, b, c = (
        simulate_uav_block(small, 3),
        simulate_uav_block(small, 3),
        simulate_uav_block(small, 4),
    )
    np.testing.assert_array_equal(a.gps_enu, b.gps_enu)
    np.testing.assert_array_equal(a.observations.col_px, b.observations.col_px)
    np.testing.assert_array_equal(
        a.cameras[5].world_from_cam_rotation, b.cameras[5].world_from_cam_rotation
    )
    assert not np.array_equal(a.gps_enu, c.gps_enu)


def test_invalid_specs() -> None:
    with pytest.raises(InvalidInputError):
        FlightPlan(forward_overlap=1.0)
    with pytest.raises(InvalidInputError):
        FlightPlan(gsd_m=0.0)
    with pytest.raises(InvalidInputError):
        UavSpec(gcp_blunder_count=10, n_gcp=3)
    with pytest.raises(InvalidInputError):
        UavSpec(min_tie_views=1)

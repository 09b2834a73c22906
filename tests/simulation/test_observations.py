"""Point and observation truth containers: noise, blunders, visibility, delivery."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.frame import FrameCamera, FrameIntrinsics, world_from_cam_nadir
from blockgraph.simulation.observations import (
    SimulatedPoints,
    add_blunders,
    concatenate_observations,
    footprint,
    observe_points,
    predicted_visibility,
)

FRAME = LocalFrame(8.5, 47.3, 400.0)


def cameras(n: int = 4) -> list[FrameCamera]:
    k = FrameIntrinsics.ideal(2000, 1500, 2000.0)
    return [
        FrameCamera(
            f"c{i}",
            k,
            FRAME,
            world_from_cam_nadir(0.0),
            np.array([30.0 * i, 0.0, 100.0]),
            300.0,
            500.0,
        )
        for i in range(n)
    ]


def ground(n: int, rng: np.random.Generator):
    enu = np.column_stack(
        [rng.uniform(-60, 150, n), rng.uniform(-60, 60, n), rng.uniform(-3, 3, n)]
    )
    return FRAME.geodetic_from_enu(enu)


def test_observations_are_true_projection_plus_noise() -> None:
    rng = np.random.default_rng(0)
    cams = cameras()
    lon, lat, h = ground(3000, rng)
    obs = observe_points(cams, lon, lat, h, sigma_px=0.7, rng=rng, margin_px=3.0)
    assert obs.size > 3000
    for i, cam in enumerate(cams):
        k = obs.image_index == i
        c, r = cam.image_from_ground(
            lon[obs.point_index[k]], lat[obs.point_index[k]], h[obs.point_index[k]]
        )
        np.testing.assert_allclose(obs.col_true_px[k], c, atol=1e-9)
        np.testing.assert_allclose(obs.row_true_px[k], r, atol=1e-9)
        assert (obs.col_true_px[k] >= 2.5).all() and (obs.col_true_px[k] <= 1996.5).all()
    noise = np.concatenate([obs.noise_col_px, obs.noise_row_px])
    assert noise.std() == pytest.approx(0.7, rel=0.05) and abs(noise.mean()) < 0.03
    assert not obs.is_blunder.any()


def test_points_outside_every_image_are_not_observed() -> None:
    rng = np.random.default_rng(1)
    far = FRAME.geodetic_from_enu(np.array([[5000.0, 0.0, 0.0]]))
    obs = observe_points(cameras(), *far, sigma_px=1.0, rng=rng)
    assert obs.size == 0


def test_footprints_and_candidates_do_not_change_the_result() -> None:
    cams = cameras()
    lon, lat, h = ground(500, np.random.default_rng(2))
    fps = [footprint(c) for c in cams]
    # Candidates proposed by slightly wrong models (shifted cameras), margin covering the error.
    wrong = [
        FrameCamera(
            c.name,
            c.intrinsics,
            FRAME,
            c.world_from_cam_rotation,
            c.centre_enu + [0.5, -0.3, 0.0],
            300.0,
            500.0,
        )
        for c in cams
    ]
    cand = predicted_visibility(wrong, lon, lat, h, margin_px=50.0, footprints=fps)
    a = observe_points(cams, lon, lat, h, sigma_px=0.5, rng=np.random.default_rng(3))
    b = observe_points(
        cams,
        lon,
        lat,
        h,
        sigma_px=0.5,
        rng=np.random.default_rng(3),
        footprints=fps,
        candidates=cand,
    )
    np.testing.assert_array_equal(a.point_index, b.point_index)
    np.testing.assert_array_equal(a.col_px, b.col_px)
    assert sum(int(m.sum()) for m in cand) < len(cams) * lon.size


def test_blunders_one_per_point_and_recorded() -> None:
    rng = np.random.default_rng(4)
    cams = cameras()
    lon, lat, h = ground(400, rng)
    obs = observe_points(cams, lon, lat, h, sigma_px=0.5, rng=rng)
    pts = np.unique(obs.point_index)[:50]
    bad = add_blunders(obs, pts, magnitude_px=(10.0, 50.0), rng=rng)
    assert bad.is_blunder.sum() == 50 and bad.blunder_index.size == 50
    assert set(bad.point_index[bad.is_blunder].tolist()) == set(pts.tolist())
    mag = np.hypot(bad.blunder_col_px, bad.blunder_row_px)[bad.is_blunder]
    assert (mag >= 10.0).all() and (mag <= 50.0).all()
    np.testing.assert_allclose(bad.col_px - bad.blunder_col_px, obs.col_px)
    np.testing.assert_allclose(bad.noise_col_px, obs.noise_col_px, atol=1e-9)
    with pytest.raises(InvalidInputError):
        add_blunders(obs, np.array([99999]), magnitude_px=(1.0, 2.0), rng=rng)


def test_survey_noise_matches_sigma_and_delivery() -> None:
    rng = np.random.default_rng(5)
    n = 4000
    lon, lat, h = ground(n, rng)
    pts = SimulatedPoints.create(
        [f"g{j}" for j in range(n)],
        PointRole.GCP,
        lon,
        lat,
        h,
        sigma_xy_m=0.5,
        sigma_h_m=1.0,
        rng=rng,
    )
    d_enu = FRAME.enu_from_geodetic(
        pts.surveyed_lon_deg, pts.surveyed_lat_deg, pts.surveyed_h_m
    ) - FRAME.enu_from_geodetic(lon, lat, h)
    assert d_enu[:, 0].std() == pytest.approx(0.5, rel=0.05) and d_enu[:, 2].std() == pytest.approx(
        1.0, rel=0.05
    )
    gp = pts.delivered()
    assert isinstance(gp, GroundPoints) and gp.roles[0] is PointRole.GCP
    np.testing.assert_array_equal(gp.lon_deg, pts.surveyed_lon_deg)
    ties = SimulatedPoints.create(["t0", "t1"], PointRole.TIE, lon[:2], lat[:2], h[:2])
    assert np.isnan(ties.delivered().lon_deg).all()
    with pytest.raises(InvalidInputError):
        SimulatedPoints.create(
            ["a"], PointRole.GCP, lon[:1], lat[:1], h[:1], sigma_xy_m=0.5, sigma_h_m=1.0
        )  # no rng


def test_delivered_observations_and_concatenation() -> None:
    rng = np.random.default_rng(6)
    cams = cameras(2)
    lon, lat, h = ground(100, rng)
    a = observe_points(cams, lon[:50], lat[:50], h[:50], sigma_px=0.5, rng=rng)
    b = observe_points(cams, lon[50:], lat[50:], h[50:], sigma_px=0.5, rng=rng, point_offset=50)
    obs = concatenate_observations(a, b)
    assert (np.diff(obs.image_index) >= 0).all()
    d = obs.delivered([c.name for c in cams], [f"p{j}" for j in range(100)])
    assert isinstance(d, ImageObservations) and len(d) == obs.size
    assert d.point[0] == f"p{obs.point_index[0]}" and d.col[0] == obs.col_px[0]
    with pytest.raises(InvalidInputError):
        concatenate_observations(a, a)  # duplicated (image, point) pairs

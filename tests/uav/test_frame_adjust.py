"""Truth-based tests of the frame-block adjustment (synthetic blocks with known truth)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.frame import (
    CalibrationModel,
    RobustLoss,
    calibration_from_intrinsics,
    intrinsics_vector,
    project_points,
    projection_factor,
)
from blockgraph.graphs.frame_block import FrameBlock, PointRole, triangulate_points
from blockgraph.sensors.frame import BrownDistortion, FrameIntrinsics
from blockgraph.solvers.frame_adjust import (
    FrameAdjustOptions,
    RobustStrategy,
    Termination,
    adjust_frame_block,
)
from tests.uav.blocks import add_blunders, make_block


def check_rmse_m(truth, result) -> float:
    b = truth.block
    pts, _ = triangulate_points(
        b, result.world_from_cam_rotation, result.centre_enu, result.cameras
    )
    d = pts[b.check_mask] - truth.points[b.check_mask]
    return float(np.sqrt((d**2).sum(axis=1).mean()))


def test_numpy_projection_matches_gtsam_factor():
    rng = np.random.default_rng(3)
    cam = FrameIntrinsics(
        800, 600, 700.0, 710.0, 401.0, 299.0, BrownDistortion(k1=-0.1, k2=0.02, p1=1e-3, p2=-5e-4)
    )
    cal = calibration_from_intrinsics(cam, CalibrationModel.BROWN)
    n = 50
    rots = [gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)) for _ in range(n)]
    cens = rng.normal(0, 5, (n, 3))
    pts = []
    for r, c in zip(rots, cens, strict=True):
        pc = np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(8, 20)])
        pts.append(r.matrix() @ pc + c)
    pts = np.array(pts)
    uv, depth = project_points(
        np.array([r.matrix() for r in rots]),
        cens,
        pts,
        np.repeat(intrinsics_vector(cam)[None], n, 0),
    )
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    for k in range(n):
        f = projection_factor(np.zeros(2), noise, 1, 2, cal)
        v = gtsam.Values()
        v.insert(1, gtsam.Pose3(rots[k], cens[k]))
        v.insert(2, pts[k])
        # GTSAM's error is predicted - measured.
        np.testing.assert_allclose(f.unwhitenedError(v), uv[k], atol=1e-9)
    assert (depth > 0).all()


def test_clean_block_recovers_truth():
    truth = make_block(seed=0)
    res = adjust_frame_block(truth.block)
    assert res.termination is Termination.CONVERGED
    assert np.abs(res.centre_enu - truth.centres).max() < 0.1
    assert check_rmse_m(truth, res) < 0.06
    assert not res.obs_outlier.any() and not res.gps_outlier.any()
    assert [s.loss for s in res.stages] == ["none", "huber", "tukey"]
    # Check points never enter the solve.
    assert not res.obs_used[truth.block.check_mask[truth.block.obs_point]].any()
    assert np.isnan(res.points_enu[truth.block.check_mask]).all()


@pytest.mark.parametrize("seed", [0, 1])
def test_robust_schedule_with_blunders(seed):
    """Issue 5: one 10–50 px blunder in 20 % of the tie points and 10 m jumps in 10 % of the GPS:
    check RMSE within 1.2x of the clean run, every GPS jump and >= 95 % of tie blunders flagged."""
    truth = make_block(seed=seed)
    clean = adjust_frame_block(truth.block)
    block, blunder, jump = add_blunders(truth, seed=seed + 10)
    res = adjust_frame_block(block)
    rmse_clean, rmse_bad = check_rmse_m(truth, clean), check_rmse_m(truth, res)
    assert rmse_bad <= 1.2 * rmse_clean
    assert res.gps_outlier[jump].all()
    assert (res.obs_outlier & blunder).sum() >= 0.95 * blunder.sum()
    assert (res.obs_outlier & ~blunder).sum() <= 0.01 * (~blunder).sum()
    assert not res.gps_outlier[~jump].any()


def test_gnc_strategy_with_blunders():
    truth = make_block(seed=0)
    clean = adjust_frame_block(truth.block)
    block, blunder, jump = add_blunders(truth, seed=10)
    res = adjust_frame_block(block, FrameAdjustOptions(strategy=RobustStrategy.GNC))
    assert check_rmse_m(truth, res) <= 1.2 * check_rmse_m(truth, clean)
    assert res.gps_outlier[jump].all()
    assert (res.obs_outlier & blunder).sum() >= 0.95 * blunder.sum()


def test_l2_is_hurt_by_blunders():
    truth = make_block(seed=0)
    clean = adjust_frame_block(truth.block, FrameAdjustOptions(robust=RobustLoss.NONE))
    block, _, _ = add_blunders(truth, seed=10)
    res = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE))
    assert check_rmse_m(truth, res) > 2.0 * check_rmse_m(truth, clean)


def test_self_calibration_recovers_focal_and_distortion():
    """Every Cal3DS2 parameter recovered within 3 sigma (the marginal covariance of the graph at
    the solution, image sigma = the simulated 0.3 px noise): fx 1000 / fy 1004 (a swap is ~13
    sigma off), a principal point 12.5 / -8.5 px off the image centre, decentring p1 / p2 of
    6e-4 / -4e-4 (a swap is ~10 sigma off). Measured |z| <= 1.8 for all."""
    from dataclasses import replace

    from blockgraph.graphs.frame_block import (
        GraphLosses,
        build_frame_graph,
        calibration_key,
        initial_values,
    )

    true_dist = BrownDistortion(k1=-0.08, k2=0.01, p1=6e-4, p2=-4e-4)
    true_cam = FrameIntrinsics(1200, 900, 1000.0, 1004.0, 612.0, 441.0, true_dist)
    truth = make_block(seed=4, n_points=900, noise_px=0.0)
    b = truth.block
    q = np.repeat(intrinsics_vector(true_cam)[None], b.obs_image.size, axis=0)
    uv, _ = project_points(truth.rotations[b.obs_image], truth.centres[b.obs_image],
                           truth.points[b.obs_point], q)  # fmt: skip
    uv += np.random.default_rng(40).normal(0.0, 0.3, uv.shape)
    measured = replace(b, obs_uv_px=uv, obs_sigma_px=np.full(b.obs_image.size, 0.3))
    truth = replace(truth, block=measured)
    start_cam = FrameIntrinsics(1200, 900, 1030.0, 1030.0, 599.5, 449.5)  # centred, no distortion
    block = replace(measured, cameras=(start_cam,))
    fixed = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE))
    calib = adjust_frame_block(
        block, FrameAdjustOptions(robust=RobustLoss.NONE, self_calibrate=True)
    )
    assert calib.termination is Termination.CONVERGED
    cam = calib.cameras[0]
    d = cam.distortion
    est = np.array([cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px, d.k1, d.k2, d.p1, d.p2])
    tru = np.array([1000.0, 1004.0, 612.0, 441.0, -0.08, 0.01, 6e-4, -4e-4])
    adj = calib.adjusted_block()
    fg = build_frame_graph(adj, GraphLosses(), True)
    cov = gtsam.Marginals(fg.graph, initial_values(adj, fg, calib.cameras)).marginalCovariance(
        calibration_key(0)
    )
    sig = np.sqrt(np.diag(cov))[[0, 1, 3, 4, 5, 6, 7, 8]]  # Cal3DS2: fx fy s u0 v0 k1 k2 p1 p2
    assert np.all(sig < [1.0, 1.0, 1.0, 1.0, 2e-3, 3e-3, 2e-4, 2e-4]), sig  # well determined
    z = (est - tru) / sig
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]
    assert np.all(np.abs(z) < 3.0), dict(zip(names, z.round(2), strict=True))
    used = calib.obs_used
    rms_fixed = np.sqrt(np.nanmean(fixed.obs_residual_px[used] ** 2))
    rms_cal = np.sqrt(np.nanmean(calib.obs_residual_px[used] ** 2))
    assert rms_cal < 0.4 < rms_fixed
    assert check_rmse_m(truth, calib) < 0.1


def test_lever_arm_gps():
    from dataclasses import replace

    truth = make_block(seed=5)
    lever = np.array([0.1, -0.2, -0.3])
    antenna = truth.centres + np.einsum("iab,b->ia", truth.rotations, lever)
    block = replace(truth.block, gps_enu=antenna, lever_arm_cam=lever)
    res = adjust_frame_block(block)
    # measured 0.012 m (0.34 m with the lever arm ignored)
    assert np.abs(res.centre_enu - truth.centres).max() < 0.03
    # the reported GPS residuals are measured − adjusted antenna (centre + R · lever) ...
    ant = res.centre_enu + np.einsum("iab,b->ia", res.world_from_cam_rotation, lever)
    np.testing.assert_allclose(res.gps_residual_enu, antenna - ant, atol=1e-9)
    # ... and within 3 sigma (measured 0.2 / 0.23 sigma; 7.7 / 6.8 with the lever arm ignored)
    r = res.gps_residual_enu
    assert np.all(np.hypot(r[:, 0], r[:, 1]) < 3 * block.gps_sigma_h_m)
    assert np.all(np.abs(r[:, 2]) < 3 * block.gps_sigma_v_m)
    assert not res.gps_outlier.any()


def test_underconstrained_block_raises():
    from dataclasses import replace

    truth = make_block(seed=0, n_gcp=2)
    b = truth.block
    block = replace(b, gps_enu=np.full_like(b.gps_enu, np.nan))
    with pytest.raises(UnderconstrainedError, match="datum"):
        adjust_frame_block(block)


def test_block_validation_errors():
    b = make_block(seed=0).block
    from dataclasses import replace

    with pytest.raises(InvalidInputError, match="obs_uv_px"):
        replace(b, obs_uv_px=b.obs_uv_px[:-1])
    with pytest.raises(InvalidInputError, match="duplicate observation"):
        replace(
            b,
            obs_image=np.r_[b.obs_image, b.obs_image[:1]],
            obs_point=np.r_[b.obs_point, b.obs_point[:1]],
            obs_uv_px=np.r_[b.obs_uv_px, b.obs_uv_px[:1]],
            obs_sigma_px=np.r_[b.obs_sigma_px, 1.0],
        )
    roles = list(b.point_roles)
    j = roles.index(PointRole.TIE)
    roles[j] = PointRole.GCP
    with pytest.raises(InvalidInputError, match="has no coordinates"):
        FrameBlock(**{**b.__dict__, "point_roles": tuple(roles)})
    with pytest.raises(InvalidInputError, match="unknown robust loss"):
        RobustLoss.parse("tukee")


def test_self_calibration_per_camera():
    """Two cameras: only the second (wrong focal, true distortion unknown) is self-calibrated."""
    from dataclasses import replace

    true_dist = BrownDistortion(k1=-0.06)
    truth = make_block(seed=6, distortion=true_dist, n_points=900)
    b = truth.block
    cam_true = b.cameras[0]
    cam_wrong = FrameIntrinsics(1200, 900, 1025.0, 1025.0, 600.0, 450.0)
    idx = (np.arange(b.n_images) % 2).astype(np.int64)
    block = replace(b, cameras=(cam_true, cam_wrong), camera_index=idx)
    res = adjust_frame_block(
        block, FrameAdjustOptions(robust=RobustLoss.NONE, self_calibrate=(False, True))
    )
    assert res.cameras[0] == cam_true
    assert abs(res.cameras[1].fx_px - 1000.0) < 3.0
    assert abs(res.cameras[1].distortion.k1 - true_dist.k1) < 0.01
    with pytest.raises(InvalidInputError, match="2 cameras"):
        adjust_frame_block(block, FrameAdjustOptions(self_calibrate=(True,)))

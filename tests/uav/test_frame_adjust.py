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
    true_dist = BrownDistortion(k1=-0.08, k2=0.01)
    truth = make_block(seed=4, distortion=true_dist, n_points=900)
    start_cam = FrameIntrinsics(1200, 900, 1030.0, 1030.0, 600.0, 450.0)
    from dataclasses import replace

    block = replace(truth.block, cameras=(start_cam,))
    fixed = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE))
    calib = adjust_frame_block(
        block, FrameAdjustOptions(robust=RobustLoss.NONE, self_calibrate=True)
    )
    cam = calib.cameras[0]
    assert abs(cam.fx_px - 1000.0) < 2.0
    assert abs(cam.distortion.k1 - true_dist.k1) < 0.01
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
    assert np.abs(res.centre_enu - truth.centres).max() < 0.1
    assert np.nanmax(np.abs(res.gps_residual_enu)) < 0.1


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

"""Fisheye (equidistant Kannala–Brandt) frame cameras: the numpy model against OpenCV's
``cv2.fisheye``, the GTSAM ``Cal3Fisheye`` built-in factors against the numpy model, a simulated
fisheye block (observations made by OpenCV) adjusted back to truth, and COLMAP fisheye models
(read, write, and the pixel convention checked against pycolmap when it is installed)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import gtsam
import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.frame import (
    CalibrationModel,
    RobustLoss,
    calibration_from_intrinsics,
    calibration_model_for,
    intrinsics_from_calibration,
    project_with_intrinsics,
    projection_factor,
)
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.graphs.frame_block import FrameBlock, PointRole, triangulate_points
from blockgraph.io.colmap import (
    ColmapCamera,
    colmap_from_parts,
    parts_from_colmap,
    read_colmap_text,
    write_colmap_text,
)
from blockgraph.sensors.frame import (
    FisheyeDistortion,
    FrameCamera,
    FrameIntrinsics,
    world_from_cam_nadir,
)
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, Termination, adjust_frame_block
from tests.uav.blocks import FRAME

LENS = FisheyeDistortion(k1=-0.03, k2=0.006, k3=-0.002, k4=0.0004)
CAM = FrameIntrinsics(1200, 900, 520.0, 522.0, 598.7, 451.2, LENS)


def opencv_project(points_cam: np.ndarray, cam: FrameIntrinsics) -> np.ndarray:
    """``cv2.fisheye.projectPoints`` of camera-frame points ``(N, 3)`` (z > 0) -> ``(N, 2)`` px."""
    d = cam.distortion
    k = np.array([[cam.fx_px, 0.0, cam.cx_px], [0.0, cam.fy_px, cam.cy_px], [0.0, 0.0, 1.0]])
    out, _ = cv2.fisheye.projectPoints(
        points_cam.reshape(-1, 1, 3).astype(np.float64),
        np.zeros(3),
        np.zeros(3),
        k,
        np.array([d.k1, d.k2, d.k3, d.k4]),
    )
    return out.reshape(-1, 2)


def camera_points(rng: np.random.Generator, n: int, max_theta_deg: float = 75.0) -> np.ndarray:
    """Camera-frame points in front of the camera, off-axis angles up to ``max_theta_deg``."""
    theta = np.deg2rad(rng.uniform(0.0, max_theta_deg, n))
    phi = rng.uniform(0.0, 2 * np.pi, n)
    depth = rng.uniform(2.0, 50.0, n)
    return np.column_stack(
        [np.tan(theta) * np.cos(phi) * depth, np.tan(theta) * np.sin(phi) * depth, depth]
    )


# ---------------------------------------------------------------------- numpy model vs OpenCV
def test_fisheye_distortion_matches_opencv_and_inverts():
    rng = np.random.default_rng(0)
    pc = camera_points(rng, 2000)
    pc[0] = [0.0, 0.0, 5.0]  # on the optical axis
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    xd, yd, _ = LENS.distort(x, y)
    unit = FrameIntrinsics(1200, 900, 1.0, 1.0, 0.0, 0.0, LENS)
    np.testing.assert_allclose(np.column_stack([xd, yd]), opencv_project(pc, unit), atol=1e-12)
    xu, yu = LENS.undistort(xd, yd)
    np.testing.assert_allclose(xu, x, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(yu, y, rtol=1e-9, atol=1e-11)
    # OpenCV's own inverse agrees (it iterates to a looser tolerance).
    und = cv2.fisheye.undistortPoints(
        np.column_stack([xd, yd]).reshape(-1, 1, 2),
        np.eye(3),
        np.array([LENS.k1, LENS.k2, LENS.k3, LENS.k4]),
    ).reshape(-1, 2)
    np.testing.assert_allclose(und, np.column_stack([x, y]), rtol=1e-5, atol=1e-6)
    # Beyond 90 degrees off-axis (theta_d > theta_d(pi/2)) the inverse is NaN, not garbage.
    big, _ = LENS.distorted_angle(np.array([0.5 * np.pi + 0.2]))
    xn, _ = LENS.undistort(big, np.zeros(1))
    assert np.isnan(xn).all()


def test_fisheye_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    pc = camera_points(rng, 300)
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    x[0], y[0] = 0.0, 0.0
    _, _, jac = LENS.distort(x, y, jacobian=True)
    h = 1e-7
    for a, (dx, dy) in enumerate(((h, 0.0), (0.0, h))):
        xp, yp, _ = LENS.distort(x + dx, y + dy)
        xm, ym, _ = LENS.distort(x - dx, y - dy)
        num = np.column_stack([xp - xm, yp - ym]) / (2 * h)
        np.testing.assert_allclose(jac[:, :, a], num, rtol=1e-6, atol=1e-7)


def test_frame_camera_projection_matches_opencv_and_rays_invert_it():
    rng = np.random.default_rng(2)
    rot = world_from_cam_nadir(30.0, 2.0, -1.5)
    centre = np.array([10.0, -5.0, 80.0])
    cam = FrameCamera("f", CAM, FRAME, rot, centre)
    pc = camera_points(rng, 500, max_theta_deg=60.0)
    pts = pc @ rot.T + centre
    proj = cam.project_enu(pts, jacobian=True)
    assert proj.valid.all()
    uv = np.column_stack([proj.col, proj.row])
    np.testing.assert_allclose(uv, opencv_project(pc, CAM), atol=1e-8)
    uv2, _ = project_with_intrinsics(
        np.repeat(rot[None], len(pts), 0), np.tile(centre, (len(pts), 1)), pts, CAM
    )
    np.testing.assert_allclose(uv2, uv, atol=1e-9)
    d = cam.rays_enu_from_image(proj.col, proj.row)
    want = (pts - centre) / np.linalg.norm(pts - centre, axis=1, keepdims=True)
    np.testing.assert_allclose(d, want, atol=1e-10)
    # Jacobian d(col,row)/d(points_enu) against central differences.
    h = 1e-5
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        p1, p0 = cam.project_enu(pts + e), cam.project_enu(pts - e)
        num = np.column_stack([p1.col - p0.col, p1.row - p0.row]) / (2 * h)
        np.testing.assert_allclose(proj.jac_enu[:, :, a], num, rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------- GTSAM built-ins
def test_gtsam_cal3fisheye_factor_matches_numpy_projection():
    rng = np.random.default_rng(3)
    assert calibration_model_for(CAM) is CalibrationModel.FISHEYE
    cal = calibration_from_intrinsics(CAM, CalibrationModel.FISHEYE)
    assert isinstance(cal, gtsam.Cal3Fisheye)
    back = intrinsics_from_calibration(cal, CAM)
    assert back == CAM
    with pytest.raises(InvalidInputError, match="fisheye"):
        calibration_from_intrinsics(CAM, CalibrationModel.BROWN)
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    n = 40
    rots = [gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)) for _ in range(n)]
    cens = rng.normal(0, 5, (n, 3))
    pc = camera_points(rng, n, max_theta_deg=70.0)
    pts = np.array([r.matrix() @ p + c for r, p, c in zip(rots, pc, cens, strict=True)])
    uv, depth = project_with_intrinsics(np.array([r.matrix() for r in rots]), cens, pts, CAM)
    assert (depth > 0).all()
    for k in range(n):
        v = gtsam.Values()
        v.insert(1, gtsam.Pose3(rots[k], cens[k]))
        v.insert(2, pts[k])
        v.insert(3, cal)
        fixed = projection_factor(np.zeros(2), noise, 1, 2, cal)
        assert isinstance(fixed, gtsam.GenericProjectionFactorCal3Fisheye)
        est = projection_factor(np.zeros(2), noise, 1, 2, cal, calibration_key=3)
        assert isinstance(est, gtsam.GeneralSFMFactor2Cal3Fisheye)
        # GTSAM's error is predicted - measured.
        np.testing.assert_allclose(fixed.unwhitenedError(v), uv[k], atol=1e-8)
        np.testing.assert_allclose(est.unwhitenedError(v), uv[k], atol=1e-8)


# ---------------------------------------------------------------------- simulated fisheye block
def fisheye_block(seed: int = 0, cam: FrameIntrinsics = CAM, noise_px: float = 0.3):
    """A 3 x 6 nadir fisheye block at 60 m whose observations OpenCV computes; returns the block
    (perturbed start) and the true rotations, centres and points."""
    rng = np.random.default_rng(seed)
    alt = 60.0
    rots, cens = [], []
    for s in range(3):
        heading = 0.0 if s % 2 == 0 else 180.0
        for t in range(6):
            rots.append(world_from_cam_nadir(heading, rng.normal(0, 1.0), rng.normal(0, 1.0)))
            cens.append([s * 45.0, t * 18.0, alt + rng.normal(0, 0.3)])
    rot, cen = np.array(rots), np.array(cens)
    n_pts = 900
    xy = rng.uniform(cen[:, :2].min(0) - 60.0, cen[:, :2].max(0) + 60.0, size=(n_pts, 2))
    pts = np.column_stack([xy, 4.0 * np.sin(xy[:, 0] / 30.0) * np.cos(xy[:, 1] / 45.0)])
    ii, jj, uv = [], [], []
    for i in range(len(rot)):
        pc = (pts - cen[i]) @ rot[i]
        theta = np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2])
        front = np.flatnonzero((pc[:, 2] > 0) & (theta < np.deg2rad(70.0)))
        q = opencv_project(pc[front], cam)
        ok = cam.inside(q[:, 0], q[:, 1], margin_px=5.0)
        ii.append(np.full(ok.sum(), i))
        jj.append(front[ok])
        uv.append(q[ok])
    ii, jj, uv = np.concatenate(ii), np.concatenate(jj), np.vstack(uv)
    counts = np.bincount(jj, minlength=n_pts)
    order = np.flatnonzero(counts >= 3)
    rng.shuffle(order)
    roles = [PointRole.TIE] * n_pts
    for j in order[:4]:
        roles[j] = PointRole.GCP
    for j in order[4:10]:
        roles[j] = PointRole.CHECK
    control = np.full((n_pts, 3), np.nan)
    control[order[:10]] = pts[order[:10]]
    n_img = len(rot)
    gps = cen + rng.normal(0, 1, cen.shape) * np.array([0.02, 0.02, 0.03])
    drot = np.array([gtsam.Rot3.Expmap(np.deg2rad(rng.normal(0, 0.5, 3))).matrix() for _ in rot])
    block = FrameBlock(
        frame=FRAME, image_names=tuple(f"fish_{i:02d}.jpg" for i in range(n_img)), cameras=(cam,),
        camera_index=np.zeros(n_img, np.int64), world_from_cam_rotation=np.einsum("iab,ibc->iac", drot, rot),
        centre_enu=cen + rng.normal(0, 1.0, cen.shape), point_names=tuple(f"p{j}" for j in range(n_pts)),
        point_roles=tuple(roles), points_enu=pts + rng.normal(0, 1.0, pts.shape), control_enu=control,
        control_sigma_h_m=np.full(n_pts, 0.02), control_sigma_v_m=np.full(n_pts, 0.05), obs_image=ii,
        obs_point=jj, obs_uv_px=uv + rng.normal(0, noise_px, uv.shape), obs_sigma_px=np.ones(ii.size),
        gps_enu=gps, gps_sigma_h_m=np.full(n_img, 0.03), gps_sigma_v_m=np.full(n_img, 0.05),
    )  # fmt: skip
    return block, rot, cen, pts


def _rot_err_deg(a: np.ndarray, b: np.ndarray) -> float:
    d = np.einsum("iba,ibc->iac", a, b)
    return float(
        np.rad2deg(np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))).max()
    )


def test_simulated_fisheye_block_adjusts_back_to_truth():
    block, rot, cen, pts = fisheye_block()
    res = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE))
    assert res.termination is Termination.CONVERGED
    rms = float(np.sqrt(np.mean(np.sum(res.obs_residual_px[res.obs_used] ** 2, axis=1))))
    assert 0.35 < rms < 0.45  # 0.3 px noise per axis: sqrt(2) * 0.3 = 0.42 px per observation
    assert np.abs(res.centre_enu - cen).max() < 0.03  # GPS 2/3 cm noise, GCPs 2/5 cm sigma
    assert _rot_err_deg(res.world_from_cam_rotation, rot) < 0.03
    used = np.isfinite(res.points_enu).all(axis=1)
    assert np.median(np.linalg.norm(res.points_enu[used] - pts[used], axis=1)) < 0.06
    tri, _ = triangulate_points(block, res.world_from_cam_rotation, res.centre_enu, res.cameras)
    chk = block.check_mask
    assert np.sqrt(np.mean(np.sum((tri[chk] - pts[chk]) ** 2, axis=1))) < 0.12
    assert not res.obs_outlier.any()


def test_noise_free_fisheye_block_reaches_truth_exactly():
    """With exact observations (OpenCV's projection) and exact GPS, the Cal3Fisheye graph's
    optimum is the truth: any model mismatch with cv2.fisheye would show as a residual."""
    block, rot, cen, pts = fisheye_block(seed=2, noise_px=0.0)
    block = replace(block, gps_enu=cen)
    opts = FrameAdjustOptions(
        robust=RobustLoss.NONE, relative_error_tol=1e-12, absolute_error_tol=0.0
    )
    res = adjust_frame_block(block, opts)
    rms = float(np.sqrt(np.mean(np.sum(res.obs_residual_px[res.obs_used] ** 2, axis=1))))
    assert rms < 1e-4
    assert np.abs(res.centre_enu - cen).max() < 1e-4
    used = np.isfinite(res.points_enu).all(axis=1)
    assert np.abs(res.points_enu[used] - pts[used]).max() < 1e-3


def test_fisheye_self_calibration_recovers_the_lens():
    block0, rot, cen, _ = fisheye_block(seed=4)
    wrong = FrameIntrinsics(
        CAM.width_px, CAM.height_px, 505.0, 505.0, 590.0, 445.0, FisheyeDistortion()
    )
    block = replace(block0, cameras=(wrong,))
    res = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE, self_calibrate=True))
    k = res.cameras[0]
    assert isinstance(k.distortion, FisheyeDistortion)
    assert abs(k.fx_px - CAM.fx_px) < 1.0 and abs(k.fy_px - CAM.fy_px) < 1.0
    assert abs(k.cx_px - CAM.cx_px) < 1.0 and abs(k.cy_px - CAM.cy_px) < 1.0
    # The lens curve (not the individual, correlated coefficients) matches truth over the image.
    theta = np.linspace(0.0, np.deg2rad(70.0), 50)
    np.testing.assert_allclose(
        k.distortion.distorted_angle(theta)[0], LENS.distorted_angle(theta)[0], atol=2e-3
    )
    assert np.abs(res.centre_enu - cen).max() < 0.05


# ---------------------------------------------------------------------- COLMAP
CAMERAS = """# fisheye cameras
1 OPENCV_FISHEYE 1200 900 520.0 522.0 599.2 451.7 -0.03 0.006 -0.002 0.0004
2 SIMPLE_RADIAL_FISHEYE 640 480 300.0 320.0 240.0 0.05
3 RADIAL_FISHEYE 640 480 310.0 321.0 241.0 0.04 -0.01
"""


def test_colmap_fisheye_models_read_and_round_trip(tmp_path: Path):
    (tmp_path / "cameras.txt").write_text(CAMERAS)
    (tmp_path / "images.txt").write_text(
        "1 1 0 0 0 0 0 0 1 a.jpg\n600.0 450.0 1\n2 1 0 0 0 0.5 0 0 2 b.jpg\n10.5 20.5 -1\n"
        "3 1 0 0 0 0 0.5 0 3 c.jpg\n\n"
    )
    (tmp_path / "points3D.txt").write_text("1 0.1 -0.2 10.0 255 0 0 0.5 1 0\n")
    model = read_colmap_text(tmp_path)
    k1, k2, k3 = (model.cameras[c].intrinsics() for c in (1, 2, 3))
    assert k1 == FrameIntrinsics(1200, 900, 520.0, 522.0, 598.7, 451.2, LENS)  # COLMAP - 0.5
    assert k2 == FrameIntrinsics(640, 480, 300.0, 300.0, 319.5, 239.5, FisheyeDistortion(k1=0.05))
    assert k3 == FrameIntrinsics(
        640, 480, 310.0, 310.0, 320.5, 240.5, FisheyeDistortion(k1=0.04, k2=-0.01)
    )
    # Export: fisheye cameras are written as OPENCV_FISHEYE and read back identically.
    parts = parts_from_colmap(model)
    out = tmp_path / "out"
    write_colmap_text(colmap_from_parts(parts), out)
    text = (out / "cameras.txt").read_text()
    assert text.count("OPENCV_FISHEYE") == 3
    again = parts_from_colmap(read_colmap_text(out))
    assert again.cameras == parts.cameras
    np.testing.assert_allclose(again.obs_uv_px, parts.obs_uv_px, atol=1e-12)
    assert ColmapCamera.from_intrinsics(7, CAM).model == "OPENCV_FISHEYE"


def test_colmap_fisheye_convention_matches_pycolmap(tmp_path: Path):
    pycolmap = pytest.importorskip("pycolmap")
    block, *_ = fisheye_block(seed=5, noise_px=0.0)
    parts = FrameModelParts(
        block.image_names, block.cameras, block.camera_index, block.world_from_cam_rotation,
        block.centre_enu, block.point_names, block.points_enu, block.obs_image, block.obs_point,
        block.obs_uv_px,
    )  # fmt: skip
    write_colmap_text(colmap_from_parts(parts), tmp_path)
    rec = pycolmap.Reconstruction(str(tmp_path))
    cam = rec.cameras[1]
    assert cam.model.name == "OPENCV_FISHEYE"
    rng = np.random.default_rng(6)
    pc = camera_points(rng, 200, max_theta_deg=70.0)
    theirs = np.array([np.asarray(cam.img_from_cam(p)) for p in pc])
    ours = opencv_project(pc, CAM)
    # COLMAP pixels are blockgraph pixels + 0.5.
    np.testing.assert_allclose(theirs - 0.5, ours, atol=1e-6)


def test_fisheye_frame_camera_passes_the_sensor_contract():
    from tests.sensors.contract import check_sensor_contract

    rot = world_from_cam_nadir(10.0, 1.0, -2.0)
    cam = FrameCamera("f", CAM, FRAME, rot, np.array([0.0, 0.0, 120.0]), h_min_m=0.0, h_max_m=80.0)
    check_sensor_contract(cam, np.random.default_rng(0), tol_px=1e-6)


def test_fisheye_block_writes_its_report_and_colmap_model(tmp_path: Path):
    import json

    from blockgraph.analysis.frame_report import write_frame_outputs

    block, *_ = fisheye_block()
    res = adjust_frame_block(block, FrameAdjustOptions(robust=RobustLoss.NONE))
    report = write_frame_outputs(
        res, tmp_path / "out", "EPSG:4978", {"robust": "none"}, {"solve_s": 0.0}, plots=False
    )
    cam = report["cameras"][0]
    assert cam["distortion_model"] == "fisheye" and {"k1", "k2", "k3", "k4"} <= set(cam)
    assert (
        json.loads((tmp_path / "out" / "report.json").read_text())["cameras"][0]["k4"] == cam["k4"]
    )
    assert "OPENCV_FISHEYE" in (tmp_path / "out" / "colmap" / "cameras.txt").read_text()

"""Frame camera: projection truth, Brown distortion inversion, analytic Jacobian, contract."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.frame import (
    BrownDistortion,
    FrameCamera,
    FrameIntrinsics,
    world_from_cam_nadir,
)
from tests.sensors.contract import check_sensor_contract

FRAME = LocalFrame(8.5, 47.3, 400.0)


def make_camera(
    distortion: BrownDistortion | None = None, heading_deg: float = 30.0
) -> FrameCamera:
    k = FrameIntrinsics.ideal(4000, 3000, 3500.0, distortion)
    r = world_from_cam_nadir(heading_deg, roll_deg=2.0, pitch_deg=-1.0)
    return FrameCamera(
        "cam0", k, FRAME, r, np.array([10.0, 20.0, 150.0]), h_min_m=350.0, h_max_m=450.0
    )


DISTORTED = BrownDistortion(k1=-0.1, k2=0.05, k3=-0.01, p1=1e-3, p2=-5e-4)


@pytest.mark.parametrize("distortion", [None, DISTORTED])
def test_contract(distortion: BrownDistortion | None) -> None:
    check_sensor_contract(make_camera(distortion), np.random.default_rng(0), tol_px=1e-6)


def test_pinhole_projection_matches_collinearity_by_hand() -> None:
    cam = make_camera()
    rng = np.random.default_rng(1)
    pts_enu = np.column_stack(
        [rng.uniform(-50, 50, 100), rng.uniform(-50, 50, 100), rng.uniform(-10, 10, 100)]
    )
    proj = cam.project_enu(pts_enu)
    pc = (cam.world_from_cam_rotation.T @ (pts_enu - cam.centre_enu).T).T
    uvw = (cam.intrinsics.camera_matrix @ pc.T).T
    np.testing.assert_allclose(proj.col, uvw[:, 0] / uvw[:, 2], atol=1e-9)
    np.testing.assert_allclose(proj.row, uvw[:, 1] / uvw[:, 2], atol=1e-9)


def test_nadir_orientation_image_top_points_along_heading() -> None:
    # Flying north: a point north of the camera images above the centre (smaller row), east → right.
    k = FrameIntrinsics.ideal(1000, 800, 1000.0)
    cam = FrameCamera("n", k, FRAME, world_from_cam_nadir(0.0), np.array([0.0, 0.0, 100.0]))
    p = cam.project_enu(np.array([[0.0, 10.0, 0.0], [10.0, 0.0, 0.0]]))
    assert p.row[0] < k.cy_px and abs(p.col[0] - k.cx_px) < 1e-9
    assert p.col[1] > k.cx_px and abs(p.row[1] - k.cy_px) < 1e-9


def test_distortion_matches_opencv() -> None:
    cv2 = pytest.importorskip("cv2")
    cam = make_camera(DISTORTED)
    rng = np.random.default_rng(2)
    pts_enu = np.column_stack(
        [rng.uniform(-60, 60, 200), rng.uniform(-60, 60, 200), rng.uniform(-5, 5, 200)]
    )
    proj = cam.project_enu(pts_enu)
    rvec, _ = cv2.Rodrigues(cam.cam_from_world_rotation)
    tvec = -cam.cam_from_world_rotation @ cam.centre_enu
    d = DISTORTED
    uv, _ = cv2.projectPoints(
        pts_enu, rvec, tvec, cam.intrinsics.camera_matrix, np.array([d.k1, d.k2, d.p1, d.p2, d.k3])
    )
    ok = proj.valid
    np.testing.assert_allclose(proj.col[ok], uv[ok, 0, 0], atol=1e-6)
    np.testing.assert_allclose(proj.row[ok], uv[ok, 0, 1], atol=1e-6)


def test_jacobian_matches_finite_differences() -> None:
    cam = make_camera(DISTORTED)
    rng = np.random.default_rng(3)
    pts = np.column_stack(
        [rng.uniform(-40, 40, 300), rng.uniform(-40, 40, 300), rng.uniform(-5, 5, 300)]
    )
    jac = cam.project_enu(pts, jacobian=True).jac_enu
    assert jac is not None and jac.shape == (300, 2, 3)
    eps = 1e-4
    num = np.empty_like(jac)
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        pp, pm = cam.project_enu(pts + d), cam.project_enu(pts - d)
        num[:, 0, a] = (pp.col - pm.col) / (2 * eps)
        num[:, 1, a] = (pp.row - pm.row) / (2 * eps)
    np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-6)


def test_undistort_inverts_distort() -> None:
    rng = np.random.default_rng(4)
    x, y = rng.uniform(-0.6, 0.6, 1000), rng.uniform(-0.45, 0.45, 1000)
    xd, yd, _ = DISTORTED.distort(x, y)
    x2, y2 = DISTORTED.undistort(xd, yd)
    np.testing.assert_allclose(x2, x, atol=1e-12)
    np.testing.assert_allclose(y2, y, atol=1e-12)


def test_points_behind_camera_are_invalid() -> None:
    cam = make_camera()
    p = cam.project_enu(np.array([[0.0, 0.0, 500.0], [0.0, 0.0, 0.0]]))
    assert not p.valid[0] and np.isnan(p.col[0]) and p.valid[1]


def test_ground_from_image_lands_on_requested_height() -> None:
    cam = make_camera(DISTORTED)
    col, row = np.array([0.0, 1999.5, 3999.0]), np.array([0.0, 1499.5, 2999.0])
    lon, lat = cam.ground_from_image(col, row, 412.0)
    _, _, h = FRAME.geodetic_from_enu(FRAME.enu_from_geodetic(lon, lat, 412.0))
    np.testing.assert_allclose(h, 412.0, atol=1e-6)
    c2, r2 = cam.image_from_ground(lon, lat, 412.0)
    np.testing.assert_allclose(c2, col, atol=1e-6)
    np.testing.assert_allclose(r2, row, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"world_from_cam_rotation": np.diag([1.0, 1.0, -1.0])},  # reflection
        {"world_from_cam_rotation": np.eye(3) * 2},
        {"centre_enu": np.array([0.0, np.nan, 1.0])},
        {"centre_enu": np.zeros(2)},
        {"h_min_m": 10.0, "h_max_m": 0.0},
    ],
)
def test_invalid_camera_rejected(kwargs: dict) -> None:
    base = {
        "name": "x",
        "intrinsics": FrameIntrinsics.ideal(100, 100, 100.0),
        "frame": FRAME,
        "world_from_cam_rotation": np.eye(3),
        "centre_enu": np.zeros(3),
    }
    base.update(kwargs)
    with pytest.raises(InvalidInputError):
        FrameCamera(**base)


def test_invalid_intrinsics_rejected() -> None:
    with pytest.raises(InvalidInputError):
        FrameIntrinsics(100, 100, -1.0, 100.0, 50.0, 50.0)
    with pytest.raises(InvalidInputError):
        FrameIntrinsics(100.5, 100, 100.0, 100.0, 50.0, 50.0)
    with pytest.raises(InvalidInputError):
        BrownDistortion(k1=np.nan)

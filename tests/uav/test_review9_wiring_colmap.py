"""COLMAP pose convention pinned by a hand-computed case (not only by round trips).

COLMAP's ``images.txt`` stores ``cam_from_world``: ``x_cam = R(q)·X + t`` with ``q = (qw, qx,
qy, qz)`` a Hamilton quaternion, camera centre ``−Rᵀ t``, and pixel coordinates whose first pixel
centre is ``(0.5, 0.5)`` (blockgraph's internal one is ``(0, 0)``: internal = COLMAP − 0.5). A
reader that conjugated the quaternion and a writer that transposed the rotation would round-trip
exactly; the numbers below, worked out by hand, would not.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from blockgraph.factors.frame import intrinsics_vector, project_points
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.io.colmap import (
    colmap_from_parts,
    parts_from_colmap,
    read_colmap_text,
    write_colmap_text,
)
from blockgraph.sensors.frame import FrameIntrinsics

S = float(np.sqrt(0.5))
# PINHOLE fx fy cx cy; COLMAP's principal point (320, 240) is (319.5, 239.5) internally.
CAMERAS = "1 PINHOLE 640 480 600.0 600.0 320.0 240.0\n"
# 90° about the camera x axis: q = (cos 45°, sin 45°, 0, 0), t = (0.5, −1, 4). The keypoint
# (470, 140) in COLMAP pixels observes point 1.
IMAGES = f"1 {S!r} {S!r} 0 0 0.5 -1 4 1 a.jpg\n470.0 140.0 1\n"
POINTS = "1 1.0 2.0 0.0 255 0 0 0.1 1 0\n"

# By hand: R = Rx(90°) = [[1, 0, 0], [0, 0, −1], [0, 1, 0]] (y → z, z → −y).
R_CAM_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
T = np.array([0.5, -1.0, 4.0])
# Rᵀ t = (0.5, 4, 1), so the centre −Rᵀ t = (−0.5, −4, −1); check: R·C + t = 0.
CENTRE = np.array([-0.5, -4.0, -1.0])
# X = (1, 2, 0): R·X = (1, 0, 2), + t = (1.5, −1, 6); u = 600·1.5/6 + 319.5 = 469.5,
# v = 600·(−1)/6 + 239.5 = 139.5 internal, i.e. (470, 140) in COLMAP's pixels.
POINT = np.array([1.0, 2.0, 0.0])
UV_INTERNAL = np.array([469.5, 139.5])


def _write(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "cameras.txt").write_text(CAMERAS)
    (d / "images.txt").write_text(IMAGES)
    (d / "points3D.txt").write_text(POINTS)
    return d


def test_reader_pose_is_colmap_cam_from_world(tmp_path):
    m = read_colmap_text(_write(tmp_path))
    im = m.images[0]
    np.testing.assert_allclose(im.cam_from_world_rotation, R_CAM_FROM_WORLD, atol=1e-12)
    np.testing.assert_allclose(im.world_from_cam_rotation, R_CAM_FROM_WORLD.T, atol=1e-12)
    np.testing.assert_allclose(im.centre, CENTRE, atol=1e-12)
    np.testing.assert_allclose(R_CAM_FROM_WORLD @ CENTRE + T, 0.0)  # the hand values agree
    np.testing.assert_allclose(im.xys_px[0], UV_INTERNAL)

    parts = parts_from_colmap(m)
    np.testing.assert_allclose(parts.world_from_cam_rotation[0], R_CAM_FROM_WORLD.T, atol=1e-12)
    np.testing.assert_allclose(parts.centre[0], CENTRE, atol=1e-12)
    k = parts.cameras[0]
    assert (k.fx_px, k.fy_px, k.cx_px, k.cy_px) == (600.0, 600.0, 319.5, 239.5)
    uv, depth = project_points(
        parts.world_from_cam_rotation, parts.centre, POINT[None], intrinsics_vector(k)[None]
    )
    np.testing.assert_allclose(uv[0], UV_INTERNAL, atol=1e-12)
    np.testing.assert_allclose(depth[0], 6.0, atol=1e-12)
    np.testing.assert_allclose(parts.obs_uv_px[0], uv[0], atol=1e-12)


def test_writer_pose_is_colmap_cam_from_world(tmp_path):
    # Start from blockgraph's world_from_cam pose (built here, not read): the writer must emit
    # COLMAP's qvec and tvec.
    parts = FrameModelParts(
        ("a.jpg",),
        (FrameIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5),),
        np.array([0]),
        R_CAM_FROM_WORLD.T[None],
        CENTRE[None],
        ("1",),
        POINT[None],
        np.array([0]),
        np.array([0]),
        UV_INTERNAL[None],
    )
    model = colmap_from_parts(parts)
    np.testing.assert_allclose(model.images[0].qvec, [S, S, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(model.images[0].tvec, T, atol=1e-14)
    write_colmap_text(model, tmp_path / "out")
    line = (tmp_path / "out" / "images.txt").read_text().splitlines()[4].split()
    np.testing.assert_allclose([float(v) for v in line[1:8]], [S, S, 0, 0, *T], atol=1e-14)
    kp = (tmp_path / "out" / "images.txt").read_text().splitlines()[5].split()
    np.testing.assert_allclose([float(v) for v in kp[:2]], [470.0, 140.0])
    cam = (tmp_path / "out" / "cameras.txt").read_text().splitlines()[-1].split()
    np.testing.assert_allclose([float(v) for v in cam[4:]], [600.0, 600.0, 320.0, 240.0])


@pytest.mark.skipif(importlib.util.find_spec("pycolmap") is None, reason="pycolmap not installed")
def test_pycolmap_agrees(tmp_path):
    import pycolmap

    d = _write(tmp_path)
    rec = pycolmap.Reconstruction(str(d))
    im = rec.images[1]
    np.testing.assert_allclose(im.cam_from_world().matrix()[:, :3], R_CAM_FROM_WORLD, atol=1e-12)
    np.testing.assert_allclose(im.projection_center(), CENTRE, atol=1e-12)
    uv_colmap = np.asarray(im.project_point(POINT))
    np.testing.assert_allclose(uv_colmap - 0.5, UV_INTERNAL, atol=1e-9)
    ours = read_colmap_text(d).images[0]
    np.testing.assert_allclose(
        ours.cam_from_world_rotation, im.cam_from_world().matrix()[:, :3], atol=1e-12
    )

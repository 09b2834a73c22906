"""COLMAP text import/export: pixel convention, pose conversion, round trips, named errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.factors.frame import intrinsics_vector, project_points
from blockgraph.io.colmap import (
    colmap_from_parts,
    parts_from_colmap,
    quaternion_from_rotation,
    read_colmap_text,
    rotation_from_quaternion,
    write_colmap_text,
)

CAMERAS = """# Camera list
1 SIMPLE_RADIAL 640 480 500.0 320.0 240.0 -0.05
2 OPENCV 800 600 700.0 710.0 400.5 300.5 -0.1 0.01 0.001 -0.002
"""
# Image 1 looks down +z from the origin: identity rotation, t = 0.
IMAGES = """# Image list
1 1 0 0 0 0 0 0 1 a.jpg
320.0 240.0 1 100.5 50.5 -1
2 0.9998 0.02 0 0 0.1 0.0 0.0 2 b.jpg
400.0 300.0 1
"""
POINTS = """# 3D points
1 0.0 0.0 10.0 255 0 0 0.5 1 0 2 0
"""


def write(tmp: Path, cameras=CAMERAS, images=IMAGES, points=POINTS) -> Path:
    (tmp / "cameras.txt").write_text(cameras)
    (tmp / "images.txt").write_text(images)
    (tmp / "points3D.txt").write_text(points)
    return tmp


def test_pixel_convention_and_pose(tmp_path):
    m = read_colmap_text(write(tmp_path))
    k = m.cameras[1].intrinsics()
    # COLMAP's principal point 320.0 (corner-based) is 319.5 internally.
    assert (k.cx_px, k.cy_px) == (319.5, 239.5)
    assert m.images[0].xys_px[0].tolist() == [319.5, 239.5]
    # A point on the optical axis projects onto the principal point in both conventions.
    parts = parts_from_colmap(m)
    uv, _ = project_points(
        parts.world_from_cam_rotation[:1],
        parts.centre[:1],
        parts.points_xyz[:1],
        intrinsics_vector(k)[None],
    )
    np.testing.assert_allclose(uv[0], [k.cx_px, k.cy_px])
    np.testing.assert_allclose(parts.obs_uv_px[0], uv[0])
    assert parts.obs_image.tolist() == [0, 1] and parts.obs_point.tolist() == [0, 0]
    im = m.images[1]
    np.testing.assert_allclose(im.centre, -im.cam_from_world_rotation.T @ im.tvec)


def test_text_round_trip_is_exact(tmp_path):
    (tmp_path / "a").mkdir()
    src = write(tmp_path / "a")
    m1 = read_colmap_text(src)
    write_colmap_text(m1, tmp_path / "b")
    m2 = read_colmap_text(tmp_path / "b")
    assert m1.cameras == m2.cameras
    for a, b in zip(m1.images, m2.images, strict=True):
        assert a.name == b.name and a.camera_id == b.camera_id
        np.testing.assert_array_equal(a.qvec, b.qvec)
        np.testing.assert_array_equal(a.xys_px, b.xys_px)
        np.testing.assert_array_equal(a.point3d_ids, b.point3d_ids)
    np.testing.assert_array_equal(m1.points_xyz, m2.points_xyz)
    # Tracks rebuilt from images equal the original track.
    assert (tmp_path / "b" / "points3D.txt").read_text().splitlines()[-1].endswith("1 0 2 0")
    # Writing again gives identical bytes.
    write_colmap_text(m2, tmp_path / "c")
    for f in ("cameras.txt", "images.txt", "points3D.txt"):
        assert (tmp_path / "b" / f).read_text() == (tmp_path / "c" / f).read_text()


def test_block_round_trip(tmp_path):
    from tests.uav.blocks import make_block

    b = make_block(seed=2, n_points=100).block
    from blockgraph.graphs.frame_assembly import FrameModelParts

    parts = FrameModelParts(
        b.image_names,
        b.cameras,
        b.camera_index,
        b.world_from_cam_rotation,
        b.centre_enu,
        b.point_names,
        b.points_enu,
        b.obs_image,
        b.obs_point,
        b.obs_uv_px,
    )
    write_colmap_text(colmap_from_parts(parts), tmp_path)
    back = parts_from_colmap(read_colmap_text(tmp_path))
    np.testing.assert_allclose(back.world_from_cam_rotation, b.world_from_cam_rotation, atol=1e-12)
    np.testing.assert_allclose(back.centre, b.centre_enu, atol=1e-9)
    np.testing.assert_allclose(back.points_xyz, b.points_enu)
    order = np.lexsort((b.obs_point, b.obs_image))
    np.testing.assert_allclose(back.obs_uv_px, b.obs_uv_px[order], atol=1e-12)
    assert back.cameras[0].cx_px == b.cameras[0].cx_px


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(
            quaternion_from_rotation(rotation_from_quaternion(q)), q, atol=1e-12
        )


def test_named_errors(tmp_path):
    write(tmp_path, cameras="1 FISHEYE_XYZ 640 480 1 2 3\n")
    with pytest.raises(UnsupportedFormatError, match=r"cameras.txt, line 1, field 'MODEL'"):
        read_colmap_text(tmp_path)
    write(
        tmp_path,
        images=IMAGES.replace("2 0.9998 0.02 0 0 0.1 0.0 0.0 2", "2 0.9998 0.02 0 0 0.1 0.0 0.0 7"),
    )
    with pytest.raises(FileFormatError, match=r"images.txt, line 4, field 'CAMERA_ID'"):
        read_colmap_text(tmp_path)
    write(tmp_path, points="1 0.0 zero 10.0 255 0 0 0.5\n")
    with pytest.raises(FileFormatError, match=r"line 1, field 'Y'"):
        read_colmap_text(tmp_path)
    with pytest.raises(FileFormatError, match="missing cameras.txt"):
        read_colmap_text(tmp_path / "nowhere")

"""Review 10: a COLMAP keypoint far outside its camera's image is refused (file, line, field);
one outside but within an image width / height (an undistorted model's border) is read."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.graphs.frame_assembly import keypoint_slack_px
from blockgraph.io.colmap import read_colmap_text

CAMERAS = "1 PINHOLE 4000 3000 3000.0 3000.0 2000.0 1500.0\n"
POINTS = "1 0.0 0.0 10.0 255 0 0 0.5 1 0 2 0\n"


def _write(tmp, xy_a: str, xy_b: str = "2000.0 1500.0 1", cameras: str = CAMERAS):
    (tmp / "cameras.txt").write_text(cameras)
    (tmp / "images.txt").write_text(
        f"# images\n1 1 0 0 0 0 0 0 1 a.jpg\n{xy_a}\n2 1 0 0 0 1 0 0 1 b.jpg\n{xy_b}\n"
    )
    (tmp / "points3D.txt").write_text(POINTS)
    return tmp


def test_keypoint_far_outside_is_refused(tmp_path):
    with pytest.raises(FileFormatError) as err:
        read_colmap_text(_write(tmp_path, "10.0 20.0 -1 99999.0 741.8 1"))
    msg = str(err.value)
    assert err.value.line == 3 and err.value.field == "POINTS2D"
    assert "images.txt" in msg and "X 99999 far outside image (4000 x 3000)" in msg
    assert "'a.jpg'" in msg and "keypoint 1" in msg and "X -4000..8000, Y -3000..6000" in msg


def test_keypoint_row_more_than_one_height_outside_is_refused(tmp_path):
    with pytest.raises(FileFormatError, match=r"line 5.*Y -3001 far outside image \(4000 x 3000\)"):
        read_colmap_text(_write(tmp_path, "2000 1500 1", "3.0 -3001.0 1"))


def test_keypoints_on_the_border_and_within_one_image_size_are_read(tmp_path):
    m = read_colmap_text(_write(tmp_path, "0.0 3000.0 1 -3999.0 5999.0 1"))
    np.testing.assert_allclose(m.images[0].xys_px, [[-0.5, 2999.5], [-3999.5, 5998.5]])


def test_undistorted_model_border_keypoints_are_read_and_counted(tmp_path, caplog):
    # colmap image_undistorter (blank_pixels 0): a PINHOLE camera with a cropped image, corner
    # keypoints mapped 80-270 px outside it (k1 -0.05..-0.30 on 4000 x 3000). The reviewer's
    # repro had one at (-59.6, -81.3) of a 4218 x 3090 camera.
    cams = "1 PINHOLE 4218 3090 3000.0 3000.0 2109.0 1545.0\n"
    a = "-80.0 -95.5 1 -269.9 1500 1 2109 1545 -1"
    b = "4488.0 3300.0 1 2000 3360.0 1 4300.0 -120.0 1"
    with caplog.at_level(logging.INFO, logger="blockgraph.io.colmap"):
        m = read_colmap_text(_write(tmp_path, a, b, cameras=cams))
    np.testing.assert_allclose(m.images[0].xys_px[:2], [[-80.5, -96.0], [-270.4, 1499.5]])
    assert len(m.images[1].xys_px) == 3
    rec = [r for r in caplog.records if "outside their camera's image" in r.getMessage()]
    assert len(rec) == 1 and rec[0].levelno == logging.INFO
    msg = rec[0].getMessage()
    assert "images.txt: 5 keypoints of 2 images" in msg and "up to 270 px" in msg
    assert "undistorted" in msg


def test_distorted_camera_keypoints_outside_warn(tmp_path, caplog):
    cams = "1 SIMPLE_RADIAL 4000 3000 3000.0 2000.0 1500.0 -0.1\n"
    with caplog.at_level(logging.INFO, logger="blockgraph.io.colmap"):
        read_colmap_text(_write(tmp_path, "-150.0 20.0 1", cameras=cams))
    rec = [r for r in caplog.records if "outside their camera's image" in r.getMessage()]
    assert len(rec) == 1 and rec[0].levelno == logging.WARNING
    assert "1 keypoints of 1 images" in rec[0].getMessage()


def test_keypoints_inside_log_nothing(tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="blockgraph.io.colmap"):
        read_colmap_text(_write(tmp_path, "0.0 0.0 1 4000 3000 1"))
    assert not [r for r in caplog.records if "outside" in r.getMessage()]


def test_opensfm_tracks_slack_is_unchanged():
    assert keypoint_slack_px(4000, 3000) == 40.0  # 1 % of the larger side
    assert keypoint_slack_px(100, 80) == 2.0


def test_keypoint_without_3d_point_is_not_judged(tmp_path):
    # (an undistorted model's unused keypoints may lie anywhere beyond its cropped image)
    m = read_colmap_text(_write(tmp_path, "2000 1500 1 -99999.0 20.0 -1"))
    assert len(m.images[0].xys_px) == 2

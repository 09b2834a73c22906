"""Review 10: a COLMAP keypoint outside its camera's image is refused (file, line, field)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.graphs.frame_assembly import keypoint_slack_px
from blockgraph.io.colmap import read_colmap_text

CAMERAS = "1 PINHOLE 4000 3000 3000.0 3000.0 2000.0 1500.0\n"
POINTS = "1 0.0 0.0 10.0 255 0 0 0.5 1 0 2 0\n"


def _write(tmp, xy_a: str, xy_b: str = "2000.0 1500.0 1"):
    (tmp / "cameras.txt").write_text(CAMERAS)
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
    assert "images.txt" in msg and "X 99999 outside image (4000 x 3000)" in msg
    assert "'a.jpg'" in msg and "keypoint 1" in msg


def test_keypoint_row_outside_is_refused(tmp_path):
    with pytest.raises(FileFormatError, match=r"line 5.*Y -500 outside image \(4000 x 3000\)"):
        read_colmap_text(_write(tmp_path, "2000 1500 1", "3.0 -500.0 1"))


def test_keypoints_on_and_near_the_border_are_read(tmp_path):
    s = keypoint_slack_px(4000, 3000)
    assert s == 40.0  # the slack of OpenSfM's tracks: 1 % of the larger side
    m = read_colmap_text(_write(tmp_path, f"0.0 3000.0 1 {4000 + s - 1} {-s + 1} -1"))
    np.testing.assert_allclose(m.images[0].xys_px[0], [-0.5, 2999.5])


def test_keypoint_without_3d_point_is_not_judged(tmp_path):
    # (an undistorted model's unused keypoints may lie beyond its cropped image)
    m = read_colmap_text(_write(tmp_path, "2000 1500 1 -300.0 20.0 -1"))
    assert len(m.images[0].xys_px) == 2

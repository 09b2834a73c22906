"""`adjust frame` refuses GCP and check marks outside their image, naming the file, the line and
the image size, as `blockgraph update` does (review 9: a mark at row -20 was adjusted, with a
4.6 m check height error; one at col 5000.5 of a 4272 px photo ended in a "robust adjustment
rejected the control" that blamed another GCP)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from blockgraph.graphs.frame_assembly import (
    ControlPoints,
    FrameInputs,
    assemble_frame_block,
    mark_outside_image,
)
from blockgraph.graphs.observations import PointRole
from tests.cli.uav_session import uav_block_files


@pytest.fixture(scope="module")
def block_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return uav_block_files(tmp_path_factory.mktemp("marks"))[1]


def _with_mark(src: Path, dst: Path, line: int, col: str | None = None, row: str | None = None) -> Path:  # fmt: skip
    lines = src.read_text().splitlines()
    tok = lines[line - 1].split("\t")
    if col is not None:
        tok[3] = col
    if row is not None:
        tok[4] = row
    lines[line - 1] = "\t".join(tok)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def _adjust(d: Path, tmp: Path, *files: str) -> int:
    return main(["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"), *files,
                 "--no-plots", "--out", str(tmp / "out")])  # fmt: skip


@pytest.mark.parametrize(("col", "row"), [(None, "-20"), ("5000.5", None), ("-1.6", None)])
def test_gcp_mark_outside_its_image_is_refused_by_file_and_line(block_files, tmp_path, capsys, col, row):  # fmt: skip
    g = _with_mark(block_files / "gcp_list.txt", tmp_path / "g.txt", 3, col, row)
    assert _adjust(block_files, tmp_path, "--gcps", str(g)) == 2
    err = capsys.readouterr().err
    assert f"{g}, line 3: observation ('IMG_0003.JPG', 'gcp_001'): col " in err
    assert "lies outside image 'IMG_0003.JPG' (4000 x 3000 px: col in [-0.5, 3999.5], row in [-0.5, 2999.5], 0-based pixel centres)" in err  # fmt: skip
    assert "a mistyped coordinate, col/row swapped or the wrong image" in err
    assert not (tmp_path / "out").exists()


def test_check_mark_outside_is_refused_and_the_edge_slack_accepted(block_files, tmp_path, capsys):
    c = _with_mark(block_files / "check_list.txt", tmp_path / "c.txt", 2, row="3100")
    assert _adjust(block_files, tmp_path, "--checks", str(c)) == 2
    assert f"{c}, line 2: observation (" in capsys.readouterr().err
    # within MARK_SLACK_PX (1 px) of the image edge: accepted, as `blockgraph update` does
    c = _with_mark(block_files / "check_list.txt", tmp_path / "c2.txt", 2, col="4000.5", row="-1.5")
    assert _adjust(block_files, tmp_path, "--checks", str(c)) == 0


def test_mark_outside_words_and_the_api_without_lines():
    assert mark_outside_image("a.jpg", 3999.5, 2999.5, 4000, 3000) is None
    assert mark_outside_image("a.jpg", 4000.5, -1.5, 4000, 3000) is None
    assert "lies outside image 'a.jpg' (4000 x 3000 px" in str(mark_outside_image("a.jpg", 4000.6, 0, 4000, 3000))  # fmt: skip
    from tests.uav.blocks import make_block, tie_model_parts

    t = make_block(seed=9, n_strips=2, n_per_strip=4, n_points=80, n_gcp=3, n_check=0)
    b = t.block
    from blockgraph.frames.helmert import Similarity3

    parts = tie_model_parts(
        b, b.world_from_cam_rotation, b.centre_enu, b.points_enu, Similarity3.identity()
    )
    w = b.cameras[0].width_px
    lon, lat, h = b.frame.geodetic_from_enu(np.zeros((1, 3)))
    cp = ControlPoints(("g",), (PointRole.GCP,), np.array([[float(lon[0]), float(lat[0]), float(h[0])]]),
                       np.full(1, np.nan), np.full(1, np.nan), np.zeros(2, np.int64), b.image_names[:2],
                       np.array([[10.0, 10.0], [w + 5.0, 10.0]]))  # fmt: skip
    n = b.n_images
    with pytest.raises(InvalidInputError, match=rf"^observation \({b.image_names[1]!r}, 'g'\): col {w + 5}"):  # fmt: skip
        assemble_frame_block(FrameInputs(parts, None, np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan), cp))  # fmt: skip

"""Progress lines of ``blockgraph adjust frame`` (review 9, defect 3) and OpenCV's decoder
warnings kept off the console (defect 2).

Before: a 29-photo ``--images`` run printed nothing for 2 min 23 s (136 s of it matching); the
progress lines were log records seen only with ``-v``, and the last one said "matched 14 of 15
pairs". Now the features, matching, sub-pixel refinement, orientation and every solve stage say
how far they are on stderr (about every tenth, or 10 s, and a last line with the total), unless
``--quiet``. And a DJI TIFF no longer prints libtiff's ``TIFF_Warning ... tag 42112`` per photo.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from cv2.utils import logging as cv_logging

from blockgraph.cli.main import main
from blockgraph.features.initialise import match_images
from blockgraph.features.progress import Progress, reporting_to
from blockgraph.features.sift import read_gray
from blockgraph.sensors.frame import FrameIntrinsics
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, adjust_frame_block
from tests.cli.uav_session import uav_block_files
from tests.uav.blocks import make_block


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_lines_every_tenth_or_ten_seconds_and_a_last_line() -> None:
    lines: list[str] = []
    clock = _Clock()
    bar = Progress("matching", 15, "photo pairs", lines.append, clock=clock)
    for q in range(1, 15):  # 14 of 15 done, 2 s each: a line per tenth (every 1.5 pairs)
        clock.t += 2.0
        bar.update(q, f"{q} verified")
    assert lines[0] == "matching: 2/15 photo pairs, 2 verified (4.0 s)"
    assert [int(ln.split(": ")[1].split("/")[0]) for ln in lines] == [2, 3, 5, 6, 8, 9, 11, 12, 14]
    clock.t += 2.0
    bar.finish("15 verified")
    assert lines[-1] == "matching: 15/15 photo pairs, 15 verified (30.0 s)"  # (was 14 of 15)


def test_progress_throttled_for_fast_steps_and_by_time_for_slow_ones() -> None:
    lines: list[str] = []
    clock = _Clock()
    fast = Progress("features", 100, "photos", lines.append, clock=clock)
    for q in range(1, 100):
        clock.t += 0.005
        fast.update(q)
    fast.finish()
    assert lines == ["features: 100/100 photos (0.5 s)"]  # one line for half a second
    lines.clear()
    clock.t = 0.0
    slow = Progress("matching", 1000, "photo pairs", lines.append, clock=clock)
    for q in range(1, 50):  # 4.9 % of the work in 49 s: lines from the clock
        clock.t += 1.0
        slow.update(q)
    assert [ln.split(" (")[0] for ln in lines] == [
        "matching: 10/1000 photo pairs",
        "matching: 20/1000 photo pairs",
        "matching: 30/1000 photo pairs",
        "matching: 40/1000 photo pairs",
    ]


def test_progress_says_a_step_that_stopped_short_once() -> None:
    lines: list[str] = []
    clock = _Clock()
    bar = Progress("orientation", 29, "photos registered", lines.append, clock=clock)
    for q in (2, 12, 24):
        clock.t += 5.0
        bar.update(q)
    bar.finish(done=24)  # 5 photos left out: "24/29" was the last line already
    assert [ln.split(" (")[0] for ln in lines] == [  # (2/29: not a tenth, 5 s after the start)
        "orientation: 12/29 photos registered",
        "orientation: 24/29 photos registered",
    ]


def test_progress_silent_without_a_callback_and_found_in_the_context() -> None:
    Progress("x", 3, "items").finish()  # no callback: nothing, no error
    lines: list[str] = []
    with reporting_to(lines.append):
        Progress("x", 3, "items").finish()
    Progress("x", 3, "items").finish()
    assert len(lines) == 1 and lines[0].startswith("x: 3/3 items")


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    img = np.zeros((h, w), np.float32)
    for s in (3, 9, 27):
        n = rng.normal(0, 1, (h // s + 2, w // s + 2)).astype(np.float32)
        img += cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC) * s
    return ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)


def test_matching_reports_its_last_pair_and_every_step(caplog: pytest.LogCaptureFixture) -> None:
    big = _texture(np.random.default_rng(0), 420, 700)
    grays = [np.ascontiguousarray(big[10:410, x : x + 500]) for x in (0, 60, 120)]
    cam = FrameIntrinsics.ideal(500, 400, 500.0)
    lines: list[str] = []
    caplog.set_level(logging.INFO, logger="blockgraph.features.initialise")
    match_images(grays, ["a", "b", "c"], [cam] * 3, None, progress=lines.append)
    steps = [ln.split(":")[0] for ln in lines]
    assert steps == ["features", "matching", "sub-pixel refinement"], lines
    assert lines[0].startswith("features: 3/3 photos, ") and " keypoints (" in lines[0]
    assert lines[1].startswith("matching: 3/3 photo pairs, 3 verified (")
    # the -v log reaches the last pair too (was "matched 2 of 3 pairs" at most)
    assert "matched 3 of 3 pairs (3 verified)" in caplog.text


def test_adjust_frame_block_reports_each_stage() -> None:
    b = make_block(seed=2, n_strips=2, n_per_strip=4, n_points=200, n_gcp=5, n_check=0).block
    lines: list[str] = []
    res = adjust_frame_block(b, FrameAdjustOptions(), progress=lines.append)
    assert [ln.split(":")[0] for ln in lines] == [
        "solve stage 1/3 (none)",
        "solve stage 2/3 (huber)",
        "solve stage 3/3 (tukey)",
        "solve",
    ], lines
    assert f"{res.stages[0].iterations} iterations, cost " in lines[0]
    assert lines[-1].startswith(f"solve: converged after {res.iterations} iterations in ")


@pytest.fixture(scope="module")
def uav_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return uav_block_files(tmp_path_factory.mktemp("uav") / "in")[1]


@pytest.mark.parametrize("quiet", [False, True])
def test_cli_prints_progress_on_stderr_unless_quiet(
    uav_inputs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], quiet: bool
) -> None:
    d = uav_inputs
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--gcps", str(d / "gcp_list.txt"), "--no-plots", "--out", str(tmp_path / "o"),
            *(["--quiet"] if quiet else [])]  # fmt: skip
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "solve stage" not in out  # stdout keeps the summary line alone
    if quiet:
        assert "solve stage" not in err and "solve:" not in err, err
    else:
        assert "solve stage 1/3 (none): " in err and "solve stage 3/3 (tukey): " in err, err
        assert "\nsolve: converged after " in err, err


def _tiff_with_gdal_tag(path: Path) -> Path:
    from PIL import Image, TiffImagePlugin

    info = TiffImagePlugin.ImageFileDirectory_v2()
    info[42112] = "<GDALMetadata></GDALMetadata>"  # what libtiff calls an unknown field
    info.tagtype[42112] = 2
    Image.fromarray(np.full((20, 30), 128, np.uint8)).save(path, tiffinfo=info)
    return path


def test_reading_a_tiff_prints_no_opencv_warning(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    p = _tiff_with_gdal_tag(tmp_path / "dji.tif")
    before = cv_logging.getLogLevel()
    capfd.readouterr()
    assert read_gray(p).shape == (20, 30)
    out, err = capfd.readouterr()
    assert "TIFF_Warning" not in err and "WARN" not in err and "WARN" not in out, err
    assert cv_logging.getLogLevel() == before  # restored

"""EXIF reading: the size is the photo's as displayed (Orientation applied), as OpenCV decodes it."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from blockgraph.features.sift import read_gray
from blockgraph.io.exif import read_exif


def _jpeg(path: Path, orientation: object, w: int = 64, h: int = 48) -> Path:
    rng = np.random.default_rng(0)
    im = Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    exif = Image.Exif()
    exif[0x0112] = orientation
    exif[0x8769] = {0xA405: 28}  # FocalLengthIn35mmFilm
    im.save(path, exif=exif)
    return path


@pytest.mark.parametrize("orientation, size", [(1, (64, 48)), (3, (64, 48)), (6, (48, 64)), (8, (48, 64))])  # fmt: skip
def test_size_follows_exif_orientation_as_opencv_decodes(tmp_path: Path, orientation: int, size: tuple[int, int]) -> None:  # fmt: skip
    p = _jpeg(tmp_path / "a.jpg", orientation)
    e = read_exif(p)
    assert (e.width_px, e.height_px) == size and e.orientation == orientation
    assert read_gray(p).shape == (e.height_px, e.width_px)
    # the focal length in pixels does not depend on how the camera was held
    assert e.focal_px == pytest.approx(28 / 36 * 64)


@pytest.mark.parametrize("value", [0, 9, 65535])
def test_orientation_outside_1_to_8_is_taken_as_stored_with_a_warning(tmp_path: Path, value: object, caplog, monkeypatch) -> None:  # fmt: skip
    """Orientation 0 ("undefined", written by some cameras and tools) or another value outside 1..8
    is read as 1 — the size as stored, as OpenCV decodes it — with a warning naming the file
    (before: a FileFormatError refused the photo)."""
    import blockgraph.io.exif as exif_mod

    monkeypatch.setattr(exif_mod, "_warned", {})
    p = _jpeg(tmp_path / f"b{value}.jpg", value, w=64, h=48)
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.exif"):
        e = read_exif(p)
    assert (e.width_px, e.height_px) == (64, 48) and e.orientation == 1
    assert read_gray(p).shape == (e.height_px, e.width_px)
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(said) == 1 and str(p) in said[0] and "Orientation" in said[0] and "taken as 1" in said[0], said  # fmt: skip


def test_a_survey_of_orientation_0_photos_is_not_a_line_per_photo(tmp_path: Path, caplog, monkeypatch) -> None:  # fmt: skip
    import blockgraph.io.exif as exif_mod

    monkeypatch.setattr(exif_mod, "_warned", {})
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.exif"):
        for q in range(8):
            read_exif(_jpeg(tmp_path / f"s{q}.jpg", 0))
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(said) == 4 and "more photos of" in said[-1] and "not named further" in said[-1], said
    assert all("more photos" not in w for w in said[:3])

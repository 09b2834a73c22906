"""Review 10: docs/conventions.md and the frames/pixel.py docstring describe what the code does —
no CNES-grid reader in the package, PixelConvention used by no reader, OpenCV keypoints 0-based
at the pixel centre, names that exist, the real pyproj rule — and list the sign conventions."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "blockgraph"
CONVENTIONS = ROOT / "docs" / "conventions.md"


def _sources(folder: Path) -> dict[Path, str]:
    return {p: p.read_text(encoding="utf-8") for p in folder.rglob("*.py")}


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_no_reader_uses_pixel_convention_as_the_doc_says() -> None:
    for p, text in _sources(PKG / "io").items():
        assert "PixelConvention" not in text and "offset_to_internal" not in text, p
    doc = _flat(CONVENTIONS.read_text(encoding="utf-8"))
    assert "but no reader calls them" in doc
    import blockgraph.frames.pixel as pixel

    assert "are called by no reader" in _flat(pixel.__doc__ or "")


def test_cnes_grids_are_read_only_by_the_tests() -> None:
    for p, text in _sources(PKG).items():
        assert not re.search(r"def \w*(cnes|loc\w*_grid)", text, re.I), p
    doc = _flat(CONVENTIONS.read_text(encoding="utf-8"))
    assert "no reader in the package: only the tests read them" in doc
    assert (ROOT / "tests" / "io" / "physical_refs.py").is_file()


def test_opencv_is_listed_with_the_centre_at_zero() -> None:
    import blockgraph.frames.pixel as pixel

    doc = pixel.__doc__ or ""
    assert "keypoint centres in image corners" not in doc
    zero_row = doc[doc.index("internal, GDAL RPC") : doc.index("DIMAP v1/v2")]
    assert "OpenCV" in zero_row and "(0, 0)" in zero_row
    assert "| OpenCV (`KeyPoint.pt`, `calcOpticalFlowPyrLK`) | (0, 0) | none (`features/`) |" in CONVENTIONS.read_text(encoding="utf-8")  # fmt: skip


def test_opencv_puts_the_top_left_pixel_centre_at_zero() -> None:
    cv2 = pytest.importorskip("cv2")
    # a checkerboard corner on the boundary of rows/cols 49 and 50: 49.5 with centres at integers
    img = np.zeros((100, 100), np.uint8)
    img[:50, :50] = 255
    img[50:, 50:] = 255
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    c = cv2.cornerSubPix(cv2.GaussianBlur(img, (5, 5), 1.0), np.array([[[48.0, 48.0]]], np.float32), (5, 5), (-1, -1), crit)  # fmt: skip
    assert c.ravel() == pytest.approx([49.5, 49.5], abs=0.02)
    # a blob centred on pixel (col 100, row 90): SIFT keypoint there (precise upscale)
    yy, xx = np.mgrid[0:201, 0:221]
    blob = np.clip(255 * np.exp(-((xx - 100.0) ** 2 + (yy - 90.0) ** 2) / 32.0), 0, 255).astype(np.uint8)  # fmt: skip
    try:
        sift = cv2.SIFT_create(enable_precise_upscale=True)
    except (TypeError, cv2.error):
        pytest.skip("this OpenCV has no enable_precise_upscale")
    k = max(sift.detect(blob, None), key=lambda k: k.response)
    assert k.pt == pytest.approx((100.0, 90.0), abs=0.05)


def test_the_example_names_exist_in_the_code() -> None:
    doc = CONVENTIONS.read_text(encoding="utf-8")
    assert "line_time_s" not in doc
    code = "\n".join(_sources(PKG).values())
    for name in ("line_period_s", "time_ref_s", "times_s", "lon_deg", "sigma_px", "omega_deg"):
        assert f"`{name}`" in doc and re.search(rf"\b{name}\b", code), name


def test_the_pyproj_rule_is_the_code_s() -> None:
    for p, text in _sources(PKG).items():
        if re.search(r"^\s*(import pyproj|from pyproj)", text, re.M):
            assert p.parent == PKG / "frames", p
        if "TransformerGroup(" in text:
            assert p == PKG / "frames" / "map_crs.py", p
    doc = _flat(CONVENTIONS.read_text(encoding="utf-8"))
    assert "The one other pyproj object is `frames/map_crs.py`'s cached `TransformerGroup`" in doc
    assert "never used to transform points" in doc


def test_the_sign_conventions_are_listed() -> None:
    doc = CONVENTIONS.read_text(encoding="utf-8")
    section = doc.split("## Sign conventions", 1)[1].split("\n## ", 1)[0]
    assert "**measured − predicted** (px)" in section
    assert "`images.*.gps_residual_m`" in section and "**GPS − estimated** antenna position" in section  # fmt: skip
    assert "`check_table[].dE_m, dN_m, dH_m`" in section
    assert "**estimated (intersected) − surveyed**" in section
    assert "`dx_m, dy_m, dh_m`" in section and "**intersected − surveyed**" in section

"""Review 10: docs/realdata.md's tie counts are this OpenCV's (Ventoux 468, Réunion 1433 with
OpenCV 5.1.0; 453 / 1342 were an earlier OpenCV's) and say which version they are for;
docs/pushbroom.md's LRO NAC strip reaches −89.78° on its centre column (−87.47° and −87.19° are
its ends, not its range)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_realdata_names_the_opencv_version_of_its_counts() -> None:
    text = (ROOT / "docs" / "realdata.md").read_text(encoding="utf-8")
    assert "| 453 (2) |" not in text and "| 1342 (2) |" not in text
    assert "| Ventoux pair (real) | 468 (2) |" in text
    assert "| s2p La Réunion pair | 1433 (2) |" in text
    assert "re-measured 2026-12-14 with OpenCV 5.1.0" in _flat(text)
    assert "The tie counts depend on the OpenCV version" in _flat(text)


def test_pushbroom_doc_gives_the_lro_strip_s_ends_and_its_pole_passage() -> None:
    text = _flat((ROOT / "docs" / "pushbroom.md").read_text(encoding="utf-8"))
    assert "south-polar strip (−87.2 … −87.5°)" not in text
    assert "its ends lie at −87.47° and −87.19° latitude" in text
    assert "passes within 0.22° of the pole (−89.78° near row 3880, at h = 0" in text


def test_the_lro_nac_strip_latitudes(shared_data: Path) -> None:
    from blockgraph.io import read_physical_model

    m = read_physical_model(shared_data / "usgscsm_linescan_isd" / "toughLroNacLineScan.json")
    assert (m.n_cols, m.n_rows) == (2532, 8192)
    rows = np.arange(0.0, m.n_rows, 4.0)
    _, lat = m.ground_from_image(np.full(rows.size, (m.n_cols - 1) / 2), rows, np.zeros(rows.size))
    assert lat[0] == pytest.approx(-87.47, abs=0.005) and lat[-1] == pytest.approx(-87.19, abs=0.005)  # fmt: skip
    assert lat.min() == pytest.approx(-89.78, abs=0.005)
    assert abs(rows[np.argmin(lat)] - 3880) <= 8


def test_the_tie_counts_with_opencv_5_1(shared_data: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    if not cv2.__version__.startswith("5.1."):
        pytest.skip(f"docs/realdata.md's counts are OpenCV 5.1's, this is {cv2.__version__}")
    from blockgraph.features.satellite_matching import (
        SatelliteMatchOptions,
        match_image_pair,
        match_image_set,
    )
    from blockgraph.io.image import read_image_crop

    v = shared_data / "pleiades_shareloc" / "ventoux"
    a, b = (read_image_crop(v / f).pixels for f in ("left_image.tif", "right_image.tif"))
    assert len(match_image_pair(a, b, SatelliteMatchOptions())[0]) == 468
    d = shared_data / "pleiades_s2p" / "pair_reunion"
    crops = [read_image_crop(d / f).pixels for f in ("img_01.tif", "img_02.tif")]
    tracks = match_image_set(crops, SatelliteMatchOptions())
    assert int(tracks.track.max()) + 1 == 1433

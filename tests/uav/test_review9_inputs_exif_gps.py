"""Photos read for their EXIF GPS that have none are warned about — how many, the first few by
name — on the console and in report.json ``warnings`` (review 9: no notice for 0 of the 6 COPR
kite photos with ``--gps exif``, or 2 of 8 in a mixed folder). The SIFT initialiser is replaced by
a simulated model, as in test_cli_images_inputs."""

from __future__ import annotations

import json
import logging

import pytest

from blockgraph.cli.main import main
from tests.uav.blocks import make_block
from tests.uav.test_cli_images_inputs import _folder, _run
from tests.uav.test_frame_review8_exif_warning import _exif_gps_photo


@pytest.fixture(scope="module")
def truth():  # (the block of test_cli_images_inputs)
    return make_block(seed=9, n_strips=2, n_per_strip=6, n_points=300, n_gcp=4, n_check=3)


def _warnings(tmp_path):
    return json.loads((tmp_path / "out" / "report.json").read_text())["warnings"]


def test_gps_exif_with_photos_without_gps_is_warned_about(tmp_path, truth, monkeypatch, caplog):
    _folder(tmp_path, truth, monkeypatch)  # photos without EXIF GPS
    n = truth.block.n_images
    with caplog.at_level(logging.WARNING):
        assert _run(tmp_path, "--gps", "exif", "--gcps", str(tmp_path / "gcp_list.txt")) == 0
    text = (
        f"EXIF GPS: {n} of {n} photos have no GPS position in their EXIF (img_000.jpg, img_001.jpg,"
    )
    assert text in caplog.text and f"and {n - 5} more): the datum rests on the GCPs" in caplog.text
    assert [w for w in _warnings(tmp_path) if w.startswith(text)]


def test_a_mixed_folder_says_how_many_photos_have_no_gps(tmp_path, truth, monkeypatch, caplog):
    _folder(tmp_path, truth, monkeypatch)
    b = truth.block
    lon, lat, h = b.frame.geodetic_from_enu(b.gps_enu)
    for q in range(2, b.n_images):  # all but img_000 and img_001 have a GPS position
        _exif_gps_photo(tmp_path / "images" / b.image_names[q], float(lon[q]), float(lat[q]), float(h[q]))  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert (
            _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt")) == 0
        )  # EXIF read as no --gps
    text = f"EXIF GPS: 2 of {b.n_images} photos have no GPS position in their EXIF (img_000.jpg, img_001.jpg): they get no GPS prior"  # fmt: skip
    assert text in caplog.text and [w for w in _warnings(tmp_path) if w.startswith(text)]


def test_no_notice_for_a_gcp_only_folder_without_gps(tmp_path, truth, monkeypatch, caplog):
    _folder(tmp_path, truth, monkeypatch)
    with caplog.at_level(logging.WARNING):
        assert _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt")) == 0  # no --gps asked for
    assert "EXIF GPS:" not in caplog.text


def test_colmap_with_image_dir_names_photos_without_gps_and_missing_ones(tmp_path, truth, monkeypatch, caplog):  # fmt: skip
    _folder(tmp_path, truth, monkeypatch)
    b = truth.block
    (tmp_path / "images" / b.image_names[0]).unlink()
    argv = ["adjust", "frame", "--colmap", str(tmp_path / "model"), "--gps", "exif", "--image-dir", str(tmp_path / "images"),
            "--gcps", str(tmp_path / "gcp_list.txt"), "--no-plots", "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 0
    n = b.n_images
    assert f"--gps exif: 1 of the model's {n} photos are not in --image-dir {tmp_path / 'images'} (no GPS for them): img_000.jpg" in caplog.text  # fmt: skip
    assert f"EXIF GPS: {n - 1} of {n - 1} photos have no GPS position in their EXIF (img_001.jpg," in caplog.text  # fmt: skip
    assert [w for w in _warnings(tmp_path) if w.startswith("EXIF GPS:")]

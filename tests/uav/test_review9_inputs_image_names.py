"""Control marks whose image names carry a folder (`images/IMG_0037.jpg` in a gcp_list written
beside the photo folder, `IMG_0037.jpg` in the model) match the photos by file name when that
is unambiguous, said once; marks left out are warned about, with the name meant (review 9: every
mark silently dropped, only the generic "neither 3 GPS positions nor 3 GCPs" error)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.graphs.frame_assembly import match_image_names, name_hint
from tests.cli.uav_session import uav_block_files
from tests.uav.blocks import make_block
from tests.uav.test_cli_images_inputs import _folder, _run


@pytest.fixture(scope="module")
def truth():  # (the block of test_cli_images_inputs)
    return make_block(seed=9, n_strips=2, n_per_strip=6, n_points=300, n_gcp=4, n_check=3)


@pytest.fixture(scope="module")
def block_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return uav_block_files(tmp_path_factory.mktemp("names"))[1]


def _renamed(src: Path, dst: Path, old: str, new: str) -> Path:
    dst.write_text(src.read_text().replace(old, new))
    return dst


def test_folder_prefixed_names_match_by_file_name_said_once(block_files, tmp_path, caplog):
    g = _renamed(block_files / "gcp_list.txt", tmp_path / "g.txt", "\tIMG_", "\timages/IMG_")
    argv = ["adjust", "frame", "--colmap", str(block_files / "colmap"), "--gcps", str(g), "--no-plots",
            "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 0  # GCPs alone fix the datum: their marks are used
    err = caplog.text
    assert err.count("match the model's photos by file name only") == 1
    assert "'images/IMG_0002.JPG' -> 'IMG_0002.JPG'" in err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["gcps"]["count"] == 4
    assert any("by file name only" in w for w in rep["warnings"])


def test_marks_in_no_photo_of_the_model_are_named_in_the_warning_and_the_error(block_files, tmp_path, capsys, caplog):  # fmt: skip
    g = _renamed(block_files / "gcp_list.txt", tmp_path / "g.txt", "\tIMG_", "\tDSC_")
    argv = ["adjust", "frame", "--colmap", str(block_files / "colmap"), "--gcps", str(g), "--no-plots",
            "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 2
    err = caplog.text + capsys.readouterr().err
    assert "none of the" in err and "control marks is in a photo of the model" in err
    assert "'DSC_0002.JPG'" in err and "'IMG_0000.JPG'" in err  # theirs and the model's
    assert "control marks are in images the model does not hold, e.g. 'DSC_" in err


def test_names_in_another_case_and_folder_get_a_did_you_mean(block_files, tmp_path, caplog):
    g = _renamed(block_files / "gcp_list.txt", tmp_path / "g.txt", "\tIMG_0003.JPG", "\tphotos/img_0003.jpg")  # fmt: skip
    argv = ["adjust", "frame", "--colmap", str(block_files / "colmap"), "--gps", str(block_files / "gps.csv"),
            "--gcps", str(g), "--no-plots", "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 0
    assert "'photos/img_0003.jpg' (did you mean 'IMG_0003.JPG'?)" in caplog.text


def test_match_image_names_only_when_unambiguous():
    m, amb = match_image_names(
        ["images/a.jpg", "x/b.jpg", "y/b.jpg", "c.jpg", "d/c.jpg", "e.jpg"], ["a.jpg", "b.jpg", "c.jpg"]
    )  # fmt: skip
    assert m == {"images/a.jpg": "a.jpg"}
    assert amb == {"x/b.jpg": ["b.jpg"], "y/b.jpg": ["b.jpg"], "d/c.jpg": ["c.jpg"]}
    assert match_image_names(["IMG_1.jpg"], ["rgb/IMG_1.jpg"])[0] == {"IMG_1.jpg": "rgb/IMG_1.jpg"}
    assert match_image_names(["IMG_1.jpg"], ["l/IMG_1.jpg", "r/IMG_1.jpg"]) == ({}, {"IMG_1.jpg": ["l/IMG_1.jpg", "r/IMG_1.jpg"]})  # fmt: skip
    assert match_image_names(["C:\\\\survey\\\\a.jpg"], ["a.jpg"])[0] == {
        "C:\\\\survey\\\\a.jpg": "a.jpg"
    }
    assert name_hint("25.jpg", ["23.jpg", "24.jpg"]) is None  # a neighbour is not a typo
    assert name_hint("IMG_001.jpg", ["IMG_0001.jpg"]) == "'IMG_0001.jpg'"


def test_images_folder_counts_prefixed_gcp_names_before_matching(
    tmp_path, truth, monkeypatch, caplog
):
    calls = _folder(tmp_path, truth, monkeypatch)
    g = _renamed(tmp_path / "gcp_list.txt", tmp_path / "g2.txt", " img_", " images/img_")
    with caplog.at_level(logging.WARNING):
        assert _run(tmp_path, "--gcps", str(g)) == 0  # before: "0 GCPs are marked", no matching
    assert calls == [None] and "by file name only" in caplog.text


def test_same_file_name_in_another_folder_is_another_photo() -> None:
    """DJI restarts its numbering in each folder: 101MEDIA/DJI_0001.JPG is not 100MEDIA/DJI_0001.JPG
    (review 9: the marks were moved to the other folder's photo with only a warning)."""
    from blockgraph.graphs.frame_assembly import match_image_names, name_hint

    matched, ambiguous = match_image_names(["101MEDIA/DJI_0001.JPG", "images/IMG_1.jpg"],
                                           ["100MEDIA/DJI_0001.JPG", "IMG_1.jpg"])  # fmt: skip
    assert matched == {"images/IMG_1.jpg": "IMG_1.jpg"} and ambiguous == {}
    # unpadded photo numbers one digit apart are other photos, not typos
    assert name_hint("25.jpg", [f"{i}.jpg" for i in range(1, 25)]) is None
    assert name_hint("DJI_125.JPG", ["DJI_12.JPG", "DJI_15.JPG"]) is None
    assert name_hint("IMG_0031.jpgg", ["IMG_0031.jpg"]) == "'IMG_0031.jpg'"  # a letter typed twice
    assert name_hint("20.jpg", ["2.jpg"]) is None and name_hint("1025.jpg", ["125.jpg"]) is None

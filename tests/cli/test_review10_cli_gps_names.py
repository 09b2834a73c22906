"""Review 10: ``adjust frame --gps FILE`` none of whose rows names an image of the model (or of
the ``--images`` folder) is an error naming the file, its names and the model's
(``no_image_match_message``); before, a warning and then a run without GPS. A partial mismatch
keeps its warning (photos that did not register)."""

from __future__ import annotations

import logging
from pathlib import Path

from blockgraph.cli.main import main
from blockgraph.features.initialise import IMAGE_SUFFIXES
from tests.cli.uav_session import uav_block_files


def _renamed_gps(d: Path, tmp: Path, rename) -> Path:
    lines = (d / "gps.csv").read_text().splitlines()
    rows = [rename(ln.split(",", 1)[0]) + "," + ln.split(",", 1)[1] for ln in lines[1:]]
    gps = tmp / "gps_other.csv"
    gps.write_text("\n".join([lines[0], *rows]) + "\n")
    return gps


def test_colmap_gps_naming_no_image_of_the_model_is_an_error(tmp_path: Path, capsys) -> None:
    _, d = uav_block_files(tmp_path / "in")
    gps = _renamed_gps(d, tmp_path, lambda nm: "DSC_" + nm)
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps), "--gcps", str(d / "gcp_list.txt"),
            "--no-plots", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())
    n = len((d / "gps.csv").read_text().splitlines()) - 1
    assert f"error: --gps {gps}: none of the {n} GPS rows names a photo of the model" in err, err
    assert "'DSC_IMG_0000.JPG'" in err and "the model's" in err
    assert not (tmp_path / "out").exists()


def test_colmap_gps_differing_only_in_case_says_so(tmp_path: Path, capsys) -> None:
    _, d = uav_block_files(tmp_path / "in")
    gps = _renamed_gps(d, tmp_path, str.lower)
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps), "--no-plots",
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "differ from the model's only in case or extension" in err and "rename them" in err


def test_a_partial_mismatch_keeps_its_warning(tmp_path: Path, caplog) -> None:
    _, d = uav_block_files(tmp_path / "in")
    lines = (d / "gps.csv").read_text().splitlines()
    gps = tmp_path / "gps.csv"
    gps.write_text("\n".join([*lines, "DSC_9.JPG," + lines[-1].split(",", 1)[1]]) + "\n")
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps), "--no-plots",
            "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 0
    assert any(r.getMessage().startswith("1 of ") and "'DSC_9.JPG'" in r.getMessage() for r in caplog.records)  # fmt: skip


def test_images_gps_naming_no_photo_of_the_folder_fails_before_matching(tmp_path: Path, capsys) -> None:  # fmt: skip
    from PIL import Image

    photos = tmp_path / "photos"
    photos.mkdir()
    for k in range(3):
        Image.new("L", (8, 8)).save(photos / f"img_{k}.jpg")
    gps = tmp_path / "gps.csv"
    gps.write_text("image,x,y,z\n" + "".join(f"DSC_{k}.JPG,13.4,52.5,{40 + k}\n" for k in range(3)))
    argv = ["adjust", "frame", "--images", str(photos), "--gps", str(gps), "--no-plots", "--quiet",
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"--gps {gps}: none of the 3 GPS rows names a photo of the model" in err, err
    assert "'img_0.jpg'" in err  # the folder's photos
    assert "0 photos" not in err and ".jpg" in IMAGE_SUFFIXES

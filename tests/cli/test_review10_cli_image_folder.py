"""Review 10: an ``adjust frame --images`` folder without photos is refused as such, with the
accepted extensions (``IMAGE_SUFFIXES``) and what the folder holds; before, an empty folder said
"0 photos in DIR have a GPS position ... need 3 of either", as if the GPS were at fault."""

from __future__ import annotations

from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.features.initialise import IMAGE_SUFFIXES


def _run(folder: Path, tmp: Path, capsys, *extra: str) -> str:
    argv = [
        "adjust",
        "frame",
        "--images",
        str(folder),
        *extra,
        "--no-plots",
        "--out",
        str(tmp / "out"),
    ]
    assert main(argv) == 2
    assert not (tmp / "out").exists()
    return " ".join(capsys.readouterr().err.split())


@pytest.mark.parametrize("gps", [(), ("--gps", "exif")])
def test_an_empty_folder_is_no_images_with_the_accepted_extensions(tmp_path: Path, capsys, gps) -> None:  # fmt: skip
    d = tmp_path / "photos"
    d.mkdir()
    err = _run(d, tmp_path, capsys, *gps)
    assert f"error: adjust frame: no images in {d}: the photos must be files in it with the extension " in err  # fmt: skip
    assert ", ".join(IMAGE_SUFFIXES) + " (any case); it is empty" in err
    assert "GPS position" not in err and "datum" not in err


def test_a_gps_csv_does_not_hide_the_empty_folder(tmp_path: Path, capsys) -> None:
    d = tmp_path / "photos"
    d.mkdir()
    gps = tmp_path / "gps.csv"
    gps.write_text("image,x,y,z\na.jpg,13.4,52.5,40\n")
    assert f"no images in {d}:" in _run(d, tmp_path, capsys, "--gps", str(gps))


def test_other_files_and_subfolders_are_named(tmp_path: Path, capsys) -> None:
    d = tmp_path / "photos"
    (d / "raw").mkdir(parents=True)
    (d / "a.heic").write_bytes(b"")
    err = _run(d, tmp_path, capsys)
    assert "it holds 2 entries, none an image: a.heic, raw/ (subfolders are not searched)" in err


def test_one_photo_is_too_few(tmp_path: Path, capsys) -> None:
    from PIL import Image

    d = tmp_path / "photos"
    d.mkdir()
    Image.new("L", (8, 8)).save(d / "IMG_1.JPG")
    err = _run(d, tmp_path, capsys)
    assert f"--images {d} holds one image (IMG_1.JPG): a block needs at least 2 photos" in err

"""Review 10: a control file none of whose marks names an image of the model is an error naming
the file, its first names and the model's, with the case/extension difference when it is that
(before: a warning, then "GCPs: 0 pts" and exit 0). A partial mismatch keeps its warning."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError
from blockgraph.graphs.frame_assembly import no_image_match_message
from blockgraph.io.opensfm import read_opensfm_gcps
from tests.cli.uav_session import uav_block_files


@pytest.fixture(scope="module")
def block_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return uav_block_files(tmp_path_factory.mktemp("names10"))[1]


def _renamed(src: Path, dst: Path, old: str, new: str, count: int = -1) -> Path:
    dst.write_text(src.read_text().replace(old, new, count))
    return dst


def _argv(d: Path, out: Path, *extra: str) -> list[str]:
    return ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"), *extra,
            "--no-plots", "--quiet", "--out", str(out)]  # fmt: skip


def test_a_gcp_list_in_another_case_is_refused(block_files, tmp_path, capsys):
    g = _renamed(block_files / "gcp_list.txt", tmp_path / "g.txt", "\tIMG_", "\timg_")
    assert main(_argv(block_files, tmp_path / "o", "--gcps", str(g))) == 2  # (before: 0)
    err = capsys.readouterr().err
    assert f"{g}: none of the" in err and "control marks is in a photo of the model" in err
    assert "(did you mean 'IMG_" in err and "the model's 48 images are 'IMG_0000.JPG'" in err
    assert "differ from the model's only in case or extension" in err and "the case)" in err
    assert not (tmp_path / "o" / "report.json").exists()


def test_a_check_list_matching_nothing_is_refused_beside_good_gcps(block_files, tmp_path, capsys):
    c = _renamed(block_files / "check_list.txt", tmp_path / "c.txt", ".JPG", ".tif")
    argv = _argv(block_files, tmp_path / "o", "--gcps", str(block_files / "gcp_list.txt"), "--checks", str(c))  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{c}: none of the" in err and "gcp_list.txt: none" not in err
    assert "(e.g. 'IMG_" in err and ".tif' for 'IMG_" in err and "the extension)" in err


def test_a_partial_mismatch_is_still_a_warning(block_files, tmp_path, caplog):
    g = _renamed(block_files / "gcp_list.txt", tmp_path / "g.txt", "\tIMG_0002.JPG", "\tIMG_9999.JPG", 1)  # fmt: skip
    with caplog.at_level(logging.INFO):
        assert main(_argv(block_files, tmp_path / "o", "--gcps", str(g))) == 0
    assert "control observations are in images not in the model: ['IMG_9999.JPG']" in caplog.text
    assert json.loads((tmp_path / "o" / "report.json").read_text())["gcps"]["count"] == 4


def test_opensfm_gcp_observations_matching_no_shot_are_refused(tmp_path):
    p = tmp_path / "ground_control_points.json"
    pos = {"latitude": 52.5, "longitude": 13.4, "altitude": 40.0}
    obs = [{"shot_id": "02.JPG", "projection": [0.0, 0.0]}, {"shot_id": "03.JPG", "projection": [0.1, 0.0]}]  # fmt: skip
    p.write_text(json.dumps({"points": [{"id": "0", "position": pos, "observations": obs}]}))
    sizes = {n: (4000, 3000) for n in ("01.jpg", "02.jpg", "03.jpg")}
    with pytest.raises(FileFormatError) as err:
        read_opensfm_gcps(p, sizes)
    msg = str(err.value)
    assert str(p) in msg and "none of the 2 GCP observations is in a photo of the model" in msg
    assert "'02.JPG' (did you mean '02.jpg'?)" in msg and "'01.jpg', '02.jpg', '03.jpg'" in msg
    obs[1]["shot_id"] = "03.jpg"  # one matches: the other is left out with a warning
    p.write_text(json.dumps({"points": [{"id": "0", "position": pos, "observations": obs}]}))
    assert read_opensfm_gcps(p, sizes).obs_image == ("03.jpg",)


def test_the_message_names_a_plain_mismatch_without_a_hint():
    msg = no_image_match_message("GPS rows", ["DSC_1.JPG", "DSC_2.JPG"], ["IMG_1.JPG"], "names")
    assert msg.startswith("none of the 2 GPS rows names a photo of the model: all 2 GPS rows are")
    assert "'DSC_1.JPG', 'DSC_2.JPG' (2 images); the model's 1 images are 'IMG_1.JPG'" in msg
    assert "case or extension" not in msg

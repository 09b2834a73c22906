"""``adjust frame --images`` inputs (review): the GPS CSV's per-image sigmas, names that match
no photo (warned with the closest name), and checks that need no tie points run before matching.
The SIFT initialiser is replaced by a simulated model (it is tested in test_features/realdata)."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

import blockgraph.features.initialise as initialise
from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.frames.helmert import Similarity3
from blockgraph.graphs.frame_assembly import near_miss
from tests.uav.blocks import make_block, tie_model_parts
from tests.uav.test_cli_adjust_frame import _parser, _write_inputs

SIM = Similarity3(2.0, np.diag([1.0, -1.0, -1.0]), np.array([5.0, -3.0, 20.0]))


@pytest.fixture(scope="module")
def truth():
    return make_block(seed=9, n_strips=2, n_per_strip=6, n_points=300, n_gcp=4, n_check=3)


def _folder(tmp, truth, monkeypatch, matched=True):
    """Photo files named as the block's images (8 x 8 px, no EXIF) and a
    parts_from_images returning the block's tie points in an arbitrary model frame."""
    b = truth.block
    _write_inputs(tmp, truth, b, SIM)
    (tmp / "images").mkdir()
    from PIL import Image

    for nm in b.image_names:  # tiny photos without EXIF GPS
        Image.new("L", (8, 8)).save(tmp / "images" / nm)
    parts = tie_model_parts(b, b.world_from_cam_rotation, b.centre_enu, b.points_enu, SIM.inverse())
    calls = []

    def fake(image_dir, gps_csv=None, **kw):
        if not matched:
            raise AssertionError("matching ran although the inputs cannot work")
        calls.append(gps_csv)
        lonlath = np.full((b.n_images, 3), np.nan)  # the CSV's positions: read by the CLI too
        return parts, lonlath, {"n_registered": b.n_images, "unregistered": []}

    monkeypatch.setattr(initialise, "parts_from_images", fake)
    return calls


def _run(tmp, *extra):
    args = _parser().parse_args(
        ["adjust", "frame", "--images", str(tmp / "images"), *extra, "--no-plots", "--out", str(tmp / "out")]
    )  # fmt: skip
    return args.func(args)


def test_gps_csv_sigmas_are_used_with_images(tmp_path, truth, monkeypatch):
    calls = _folder(tmp_path, truth, monkeypatch)
    gps = tmp_path / "gps.csv"
    lines = gps.read_text().splitlines()
    gps.write_text("\n".join([lines[0]] + [ln.rsplit(",", 2)[0] + ",0.05,0.1" for ln in lines[1:]]))
    assert _run(tmp_path, "--gps", str(gps)) == 0
    assert calls == [gps]
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    for nm in truth.block.image_names:
        assert rep["images"][nm]["gps_sigma_m"] == {"h": 0.05, "v": 0.1}  # not 3 / 5 m defaults


def test_gps_names_without_extension_fail_before_matching(tmp_path, truth, monkeypatch):
    """A GPS file none of whose rows names a photo is an error naming the file and the near
    miss (review 10: it was a warning, then '0 photos have a GPS position')."""
    _folder(tmp_path, truth, monkeypatch, matched=False)
    gps = tmp_path / "gps.csv"
    gps.write_text(gps.read_text().replace(".jpg,", ","))
    with pytest.raises(InvalidInputError, match=r"--gps .*gps\.csv.*did you mean 'img_000\.jpg'"):
        _run(tmp_path, "--gps", str(gps))


def test_gcp_names_in_other_case_warn_and_fail_before_matching(
    tmp_path, truth, monkeypatch, caplog
):
    _folder(tmp_path, truth, monkeypatch, matched=False)
    gcp = tmp_path / "gcp_list.txt"
    gcp.write_text(gcp.read_text().replace(" img_", " IMG_"))
    with caplog.at_level(logging.WARNING), pytest.raises(UnderconstrainedError, match="0 GCPs"):
        _run(tmp_path, "--gcps", str(gcp))
    assert "'IMG_000.jpg' (did you mean 'img_000.jpg'?)" in caplog.text


def test_duplicate_gcp_and_check_names_fail_before_matching(tmp_path, truth, monkeypatch):
    _folder(tmp_path, truth, monkeypatch, matched=False)
    with pytest.raises(InvalidInputError, match="both --gcps"):
        _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt"), "--checks", str(tmp_path / "gcp_list.txt"))  # fmt: skip


def test_near_miss():
    names = ("IMG_0031.jpg", "IMG_0046.jpg")
    assert near_miss("img_0031.JPG", names) == "IMG_0031.jpg"
    assert near_miss("IMG_0031", names) == "IMG_0031.jpg"
    assert near_miss("IMG_0049.jpg", names) is None  # a photo the block does not hold

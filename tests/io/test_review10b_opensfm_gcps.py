"""Review of 8fc9d57: as OpenSfM's own reader (``altitude`` optional, a second mark of one point in
one shot warned about), a point without altitude is skipped with a warning naming it and its JSON
path, like one without a position (blockgraph's frame blocks take no horizontal-only GCP), and a
repeated mark in one shot is left out, the first kept, with a warning naming both JSON paths
(before: the whole file refused for either)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from tests.io.test_review10_opensfm_gcps import _obs, _read


def test_a_point_without_altitude_is_skipped_and_named(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.opensfm"):
        g = _read(tmp_path, edit=lambda d: d["points"][2]["position"].pop("altitude"))
    assert g.names == ("0",) and g.obs_image == ("01.jpg", "02.jpg")
    msg = [r.getMessage() for r in caplog.records if "without altitude" in r.getMessage()]
    assert len(msg) == 1 and "ground_control_points.json: 1 of 3 points" in msg[0]
    assert "'3' (points[2].position)" in msg[0] and "skipped" in msg[0]
    assert "1 of 3 points have no position" in caplog.text  # the other skip, as before


def test_a_point_without_altitude_still_has_its_latitude_checked(tmp_path):
    def edit(d):
        d["points"][2]["position"].pop("altitude")
        d["points"][2]["position"]["latitude"] = 95.0

    with pytest.raises(FileFormatError) as err:
        _read(tmp_path, edit=edit)
    assert err.value.field == "points[2].position.latitude"


def test_no_point_with_altitude_is_refused_saying_so(tmp_path):
    def edit(d):
        for q in (0, 2):
            d["points"][q]["position"].pop("altitude")

    with pytest.raises(FileFormatError, match=r"none of its 3 points has a position .*2 have one without altitude"):  # fmt: skip
        _read(tmp_path, edit=edit)


def test_a_second_mark_in_one_shot_is_left_out_the_first_kept(tmp_path, caplog):
    def edit(d):
        _obs(0, 1)(d).update(shot_id="01.jpg", projection=[0.3, 0.2])
        d["points"][0]["observations"].append({"shot_id": "02.jpg", "projection": [0.1, -0.05]})

    with caplog.at_level(logging.WARNING, logger="blockgraph.io.opensfm"):
        g = _read(tmp_path, edit=edit)
    assert g.obs_image == ("01.jpg", "02.jpg", "03.jpg")
    assert g.obs_field == ("points[0].observations[0]", "points[0].observations[2]", "points[2].observations[0]")  # fmt: skip
    np.testing.assert_allclose(g.obs_uv_px[0], [1999.5, 1499.5])  # the first mark, not the second
    msg = [r.getMessage() for r in caplog.records if "repeated marks" in r.getMessage()]
    assert len(msg) == 1 and "1 repeated marks of a GCP in one shot are left out" in msg[0]
    assert "points[0].observations[1] (GCP '0' in '01.jpg', first points[0].observations[0])" in msg[0]  # fmt: skip

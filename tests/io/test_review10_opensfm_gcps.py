"""Review 10: every field of an OpenSfM ground_control_points.json is checked, errors naming the
file and the JSON path (before: KeyError, TypeError, AttributeError, a numpy broadcast error,
'unhashable type', or a NaN altitude that failed later without the file). A missing altitude and a
second mark in one shot are warned about, as OpenSfM does: tests/io/test_review10b_opensfm_gcps.py."""

from __future__ import annotations

import copy
import json
import logging

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.opensfm import read_opensfm_gcps

SIZES = {"01.jpg": (4000, 3000), "02.jpg": (4000, 3000), "03.jpg": (4000, 3000)}
DOC = {
    "points": [
        {
            "id": "0",
            "position": {"latitude": 52.5, "longitude": 13.4, "altitude": 45.0},
            "observations": [
                {"shot_id": "01.jpg", "projection": [0.0, 0.0]},
                {"shot_id": "02.jpg", "projection": [0.1, -0.05]},
            ],
        },
        {"id": "1", "observations": [{"shot_id": "01.jpg", "projection": [0.2, 0.1]}]},
        {
            "id": "3",
            "position": {"latitude": 52.501, "longitude": 13.401, "altitude": 44.0},
            "observations": [{"shot_id": "03.jpg", "projection": [-0.2, 0.1]}],
        },
    ]
}


def _read(tmp_path, doc=None, edit=None):
    d = copy.deepcopy(DOC if doc is None else doc)
    if edit is not None:
        edit(d)
    p = tmp_path / "ground_control_points.json"
    p.write_text(json.dumps(d))  # (json writes NaN as NaN, as OpenSfM's Python does)
    return read_opensfm_gcps(p, SIZES)


def _obs(q, k):
    return lambda d: d["points"][q]["observations"][k]


def test_a_good_file_is_read_and_its_marks_name_their_json_path(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        g = _read(tmp_path)
    assert g.names == ("0", "3") and g.obs_image == ("01.jpg", "02.jpg", "03.jpg")
    np.testing.assert_allclose(g.obs_uv_px[0], [1999.5, 1499.5])
    assert (
        g.to_control()
        .where(2)
        .endswith(
            "ground_control_points.json, points[2].observations[0]: observation ('03.jpg', '3')"
        )
    )
    assert "1 of 3 points have no position" in caplog.text  # (not control: said, not silent)


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (lambda d: _obs(0, 1)(d).pop("projection"), "points[0].observations[1].projection", "lacks 'projection'"),
        (lambda d: _obs(0, 1)(d).pop("shot_id"), "points[0].observations[1].shot_id", "lacks 'shot_id'"),
        (lambda d: d["points"][0]["position"].update(latitude="abc"), "points[0].position.latitude", "'abc'"),
        (lambda d: d["points"][0]["position"].pop("latitude"), "points[0].position.latitude", "lacks 'latitude'"),
        (lambda d: d["points"][0]["position"].update(altitude=None), "points[0].position.altitude", "got None"),
        (lambda d: d["points"][2]["position"].update(altitude=float("nan")), "points[2].position.altitude", "nan"),
        (lambda d: d["points"][0]["position"].update(latitude=95.0), "points[0].position.latitude", "outside [-90, 90]"),
        (lambda d: d["points"][0].update(position=[52.5, 13.4, 45.0]), "points[0].position", "expected an object"),
        (lambda d: _obs(0, 1)(d).update(projection=[]), "points[0].observations[1].projection", "got []"),
        (lambda d: _obs(0, 1)(d).update(projection=[0.1, "x"]), "points[0].observations[1].projection[1]", "'x'"),
        (lambda d: _obs(0, 1)(d).update(projection=[0.1, float("inf")]), "points[0].observations[1].projection[1]", "inf"),
        (lambda d: _obs(0, 0)(d).update(projection=[5.0, 5.0]), "points[0].observations[0].projection", "outside image '01.jpg'"),
        (lambda d: d["points"][0].update(observations=None), "points[0].observations", "got None"),
        (lambda d: d["points"][0].update(observations="abc"), "points[0].observations", "got 'abc'"),
        (lambda d: d["points"][0].pop("observations"), "points[0].observations", "has no 'observations'"),
        (lambda d: d["points"][0]["observations"].append(3), "points[0].observations[2]", "got 3"),
        (lambda d: _obs(0, 0)(d).update(shot_id={}), "points[0].observations[0].shot_id", "got {}"),
        (lambda d: d["points"][2].update(id="0"), "points[2].id", "duplicate GCP id '0'"),
        (lambda d: d["points"][2].update(id=[1]), "points[2].id", "expected a GCP id"),
        (lambda d: d["points"].append("x"), "points[3]", "expected a GCP object"),
        (lambda d: d.update(points={"a": 1}), "points", "must be a list"),
        (lambda d: d.clear(), "points", "no GCPs in the file"),
        (lambda d: d.update(points=[]), "points", "no GCPs in the file"),
        (lambda d: d.update(points=[d["points"][1]]), "points", "no GCPs in the file: none of its 1 points has a position"),
    ],
)  # fmt: skip
def test_bad_fields_are_named(tmp_path, edit, field, words):
    with pytest.raises(FileFormatError) as err:
        _read(tmp_path, edit=edit)
    assert err.value.field == field and "ground_control_points.json" in str(err.value)
    assert words in str(err.value)


def test_not_an_object_is_refused(tmp_path):
    with pytest.raises(FileFormatError, match="expected a JSON object with 'points', got a list"):
        _read(tmp_path, doc=[])

"""Review 8: an ISD's ellipsoid is named after the body (its target name, else by its radii), not
after the spacecraft (before: 'Mars_Reconnaissance_Orbiter', 'LUNAR RECONNAISSANCE ORBITER' in
report.json images.*.ellipsoid)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.io import read_physical_model
from blockgraph.io.physical.usgscsm import body_name


@pytest.mark.parametrize(
    ("isd", "body", "a_m", "b_m"),
    [("ctxLineScan.json", "Mars", 3396190.0, 3376200.0),
     ("toughLroNacLineScan.json", "Moon", 1737400.0, 1737400.0)],
)  # fmt: skip
def test_real_isds_name_their_body(shared_data: Path, isd: str, body: str, a_m: float, b_m: float) -> None:  # fmt: skip
    e = read_physical_model(shared_data / "usgscsm_linescan_isd" / isd).ellipsoid
    assert (e.name, e.a_m, e.b_m) == (body, a_m, b_m)


def test_a_target_name_in_the_isd_wins(shared_data: Path, tmp_path: Path) -> None:
    doc = json.loads((shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json").read_text())
    doc["name_target"] = "MARS"
    path = tmp_path / "ctx_target.json"
    path.write_text(json.dumps(doc))
    assert read_physical_model(path).ellipsoid.name == "Mars"


def test_body_name_by_radii_and_unknown_bodies() -> None:
    platform = {"name_platform": "Mars_Reconnaissance_Orbiter"}
    assert body_name(platform, 3396190.0, 3376200.0) == "Mars"
    assert body_name(platform, 3396190.0, 3396190.0) == "Mars"  # ISIS's spherical Mars
    assert body_name({"name_platform": "LRO"}, 1737400.0, 1737400.0) == "Moon"
    assert body_name({"target_name": "Vesta"}, 286300.0, 223200.0) == "Vesta"
    assert body_name(platform, 252100.0, 248600.0) == "unknown body (a=252100.0 m, b=248600.0 m)"

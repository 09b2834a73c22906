"""Review 10: a GeoJSON mark outside its image is named by its feature (before: the file only)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.io.gcp_geojson import read_gcp_geojson

DATA = Path("/work/shared/data/orthority_testdata/rpc")


def _feature(q: int, fn: str, ji: list[float]) -> dict:
    return {"type": "Feature", "properties": {"id": f"g{q}", "filename": fn, "ji": ji},
            "geometry": {"type": "Point", "coordinates": [24.4 + q * 0.01, -33.65, 214.7]}}  # fmt: skip


def _write(path: Path, feats: list[dict]) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def test_rows_are_named_by_their_feature(tmp_path):
    f = _write(tmp_path / "g.geojson", [_feature(0, "a.tif", [1.0, 2.0]), _feature(1, "a.tif", [3.0, 4.0])])  # fmt: skip
    _, obs = read_gcp_geojson(f)
    assert obs.where(1) == f"{f}, features[1]: observation ('a', 'g1')"


@pytest.mark.skipif(not (DATA / "gcps.geojson").is_file(), reason="real data absent")
def test_a_mark_outside_its_image_names_the_feature(tmp_path, capsys):
    gcps = json.loads((DATA / "gcps.geojson").read_text())
    gcps["features"][2]["properties"]["ji"] = [1_000_000.0, 5.0]
    f = tmp_path / "gcps.geojson"
    f.write_text(json.dumps(gcps))
    argv = ["adjust", "satellite", "--rpc", str(DATA / "qb2_basic1b.tif"), "--points", str(f), "--no-plots", "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{f}, features[2]: observation ('qb2_basic1b', " in err and "lies outside image" in err

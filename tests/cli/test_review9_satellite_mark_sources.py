"""Messages about GCP marks name the file they came from (review 9, defect 7): a GeoJSON mark
whose `filename` matches no image named neither the file nor the feature; with an ASP .gcp input
the rejected-GCP warning told the user to check "obs.csv", and its errors named no line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError
from blockgraph.io.gcp_geojson import read_gcp_geojson
from blockgraph.io.tables import read_asp_gcp
from tests.satellite_files import one_scene_block_files

IMAGE = "zy3_p0_nad_s00"


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("one"))


def _gcp_marks(scene: Path) -> list[tuple[str, float, float, float, float, float]]:
    """(id, lon, lat, h, col, row) of the GCPs marked in IMAGE."""
    with (scene / "points.csv").open(newline="") as fh:
        pts = {r["id"]: r for r in csv.DictReader(fh) if r["role"] == "gcp"}
    with (scene / "obs.csv").open(newline="") as fh:
        obs = [r for r in csv.DictReader(fh) if r["image"] == IMAGE and r["point"] in pts]
    return [(o["point"], float(pts[o["point"]]["lon_deg"]), float(pts[o["point"]]["lat_deg"]),
             float(pts[o["point"]]["h_m"]), float(o["col"]), float(o["row"])) for o in obs]  # fmt: skip


def _argv(scene: Path, points: Path, out: Path, *extra: str) -> list[str]:
    return ["adjust", "satellite", "--rpc", str(scene / f"{IMAGE}_RPC.TXT"), "--points", str(points),
            "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip


def test_a_geojson_mark_of_no_image_names_the_file_and_feature(scene: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    marks = _gcp_marks(scene)
    feats = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat, h]},
              "properties": {"id": pid, "filename": f"{IMAGE}.tif", "ji": [c, r]}}
             for pid, lon, lat, h, c, r in marks]  # fmt: skip
    feats[2]["properties"]["filename"] = f"{IMAGE.upper()}.TIF"
    g = tmp_path / "gcps.geojson"
    g.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    assert main(_argv(scene, g, tmp_path / "o")) == 2
    err = capsys.readouterr().err
    assert f"{g}, field 'features[2].properties.filename': GCP {marks[2][0]!r}: its image file '{IMAGE.upper()}.TIF'" in err, err  # fmt: skip
    assert f"not one of the block's images {IMAGE} (did you mean {IMAGE!r}? names are case-sensitive)" in err  # fmt: skip
    # the reader alone reads any image name (the block is not known to it)
    assert read_gcp_geojson(g)[1].image[2] == IMAGE.upper()
    with pytest.raises(FileFormatError, match=r"features\[2\]\.properties\.filename"):
        read_gcp_geojson(g, image_names=[IMAGE])


def _asp(marks: list[tuple[str, float, float, float, float, float]], image: str, shift_px: float) -> str:  # fmt: skip
    return "".join(f"{pid} {lat!r} {lon!r} {h!r} 0.5 0.5 1.0 {image}.tif {c + (shift_px if q == 1 else 0.0)!r} {r!r} 0.3 0.3\n"
                   for q, (pid, lon, lat, h, c, r) in enumerate(marks))  # fmt: skip


def test_asp_gcp_marks_keep_their_file_and_line(scene: Path, tmp_path: Path, capsys) -> None:
    g = tmp_path / "gcps.gcp"
    g.write_text("# ASP GCPs\n" + _asp(_gcp_marks(scene), "other_image", 0.0))
    obs = read_asp_gcp(g)[1]
    assert obs.where(0).startswith(f"{g}, line 2: observation ('other_image', ")
    assert main(_argv(scene, g, tmp_path / "o")) == 2
    assert f"{g}, line 2: observation ('other_image', " in capsys.readouterr().err


def test_the_rejected_marks_warning_names_the_asp_file(scene: Path, tmp_path: Path) -> None:
    marks = _gcp_marks(scene)
    g = tmp_path / "gcps.gcp"
    g.write_text(_asp(marks, IMAGE, 100.0))  # the second GCP's mark 100 px off: Tukey rejects it
    out = tmp_path / "o"
    assert main(_argv(scene, g, out)) == 0
    rep = json.loads((out / "report.json").read_text())
    said = [w for w in rep["warnings"] if "rejected every image mark" in w]
    assert len(said) == 1 and marks[1][0] in said[0], rep["warnings"]
    assert f"check their marks in {g} (a wrong image" in said[0] and "obs.csv" not in said[0]

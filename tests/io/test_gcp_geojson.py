"""GCP marks in GeoJSON (orthority's gcps.geojson): read, used by `adjust satellite --points`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError
from blockgraph.io.gcp_geojson import is_gcp_geojson, read_gcp_geojson


def _feature(pid: str, fn: str, ji: list[float], lonlath: list[float], **props: float) -> dict:
    return {"type": "Feature", "properties": {"id": pid, "filename": fn, "ji": ji, **props},
            "geometry": {"type": "Point", "coordinates": lonlath}}  # fmt: skip


def _write(path: Path, feats: list[dict], **extra: object) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats, **extra}))
    return path


def test_marks_of_one_gcp_in_two_images(tmp_path: Path) -> None:
    f = _write(tmp_path / "g.geojson", [
        _feature("a", "scene1_RPC.TXT", [10.5, 20.0], [24.4, -33.6, 214.7], sigma_xy_m=0.2),
        _feature("a", "scene2.tif", [11.0, 21.0], [24.4, -33.6, 214.7], sigma_xy_m=0.2, sigma_px=0.3),
        _feature("b", "scene1_RPC.TXT", [30.0, 40.0], [24.5, -33.7, 100.0]),
    ])  # fmt: skip
    pts, obs = read_gcp_geojson(f, default_sigma_px=0.7)
    assert pts.ids == ("a", "b") and np.allclose(pts.h_m, [214.7, 100.0])
    assert (
        pts.sigma_xy_m[0] == 0.2 and np.isnan(pts.sigma_xy_m[1]) and np.isnan(pts.sigma_h_m).all()
    )
    assert obs.image == ("scene1", "scene2", "scene1") and obs.point == ("a", "a", "b")
    assert np.allclose(obs.col, [10.5, 11.0, 30.0]) and np.allclose(obs.sigma_px, [0.7, 0.3, 0.7])
    assert is_gcp_geojson(f)


@pytest.mark.parametrize(
    "feats, field, message",
    [
        (
            [_feature("a", "s.tif", [1.0, 2.0], [24.4, -33.6])],
            "features[0].geometry.coordinates",
            "needs its ellipsoidal height",
        ),  # fmt: skip
        (
            [_feature("a", "s.tif", [1.0], [24.4, -33.6, 1.0])],
            "features[0].properties.ji",
            "expected the mark",
        ),  # fmt: skip
        (
            [_feature("a", "s.tif", [1.0, 2.0], [-33.6, 200.0, 1.0])],
            "features[0].geometry.coordinates[1]",
            "latitude 200.0",
        ),  # fmt: skip
        (
            [
                _feature("a", "s.tif", [1.0, 2.0], [24.4, -33.6, 1.0]),
                _feature("a", "t.tif", [1.0, 2.0], [24.5, -33.6, 1.0]),
            ],  # fmt: skip
            "features[1].geometry",
            r"other coordinates or sigmas than in features\[0\]",
        ),
        (
            [
                _feature("a", "s.tif", [1.0, 2.0], [24.4, -33.6, 1.0]),
                _feature("a", "s.tif", [3.0, 2.0], [24.4, -33.6, 1.0]),
            ],  # fmt: skip
            "features[1]",
            "marked twice in image 's'",
        ),
        (
            [_feature("a", "s.tif", [1.0, 2.0], [24.4, -33.6, 1.0], sigma_px=-1.0)],
            "features[0].properties.sigma_px",
            "positive",
        ),  # fmt: skip
        ([], "features", "no features"),
    ],
)
def test_bad_features_are_named(
    tmp_path: Path, feats: list[dict], field: str, message: str
) -> None:
    f = _write(tmp_path / "bad.geojson", feats)
    with pytest.raises(FileFormatError, match=message) as info:
        read_gcp_geojson(f)
    assert info.value.field == field and info.value.path == f


def test_another_crs_is_refused(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "utm.geojson",
        [_feature("a", "s.tif", [1.0, 2.0], [465922.0, 6277000.0, 1.0])],  # fmt: skip
        crs={"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32734"}},
    )
    with pytest.raises(FileFormatError, match="only WGS84"):
        read_gcp_geojson(f)


def test_quickbird_crop_shift_from_the_orthority_gcps(shared_data: Path, tmp_path: Path) -> None:
    """Real QuickBird-2 crop + its 5 GCPs (SOURCE.md: raw residual mean (-2.98, -2.09) px, rms 0.10
    px after the shift)."""
    d = shared_data / "orthority_testdata" / "rpc"
    out = tmp_path / "qb"
    assert main(["adjust", "satellite", "--rpc", str(d / "qb2_basic1b.tif"), "--points", str(d / "gcps.geojson"),
                 "--bias", "shift", "--out", str(out), "--no-plots", "--quiet"]) == 0  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    a0, b0 = (rep["images"]["qb2_basic1b"]["parameters_px"][k] for k in ("a0", "b0"))
    assert abs(a0 - -2.98) < 0.01 and abs(b0 - -2.09) < 0.01, (a0, b0)
    assert rep["gcps"]["count"] == 5 and abs(rep["gcps"]["rmse_px"] - 0.10) < 0.01


def test_marks_without_an_id_are_grouped_by_their_coordinates(tmp_path: Path) -> None:
    """orthority's id is optional (review: "expected a GCP id, got None" refused such files)."""
    f = _write(tmp_path / "noid.geojson", [
        {**_feature("x", "a.tif", [1.0, 2.0], [24.4, -33.6, 10.0]), "properties": {"filename": "a.tif", "ji": [1.0, 2.0]}},
        {**_feature("x", "b.tif", [3.0, 4.0], [24.4, -33.6, 10.0]), "properties": {"filename": "b.tif", "ji": [3.0, 4.0], "id": ""}},
        {**_feature("x", "a.tif", [5.0, 6.0], [24.5, -33.6, 10.0]), "properties": {"filename": "a.tif", "ji": [5.0, 6.0], "id": None}},
    ])  # fmt: skip
    pts, obs = read_gcp_geojson(f)
    assert pts.ids == ("gcp_001", "gcp_002") and obs.point == ("gcp_001", "gcp_001", "gcp_002")


def test_an_epsg_4326_crs_member_is_read_longitude_first_and_said(tmp_path: Path, caplog) -> None:
    f = _write(tmp_path / "epsg.geojson", [_feature("a", "s.tif", [1.0, 2.0], [24.4, -33.6, 1.0])],
               crs={"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::4326"}})  # fmt: skip
    with caplog.at_level("WARNING", logger="blockgraph.io.gcp_geojson"):
        pts, _ = read_gcp_geojson(f)
    assert pts.lon_deg[0] == 24.4 and "taken as longitude, latitude" in caplog.text

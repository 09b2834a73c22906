"""Review 10: an image file name written on Windows (C:\\data\\qb2_basic1b.tif, in a GeoJSON of
GCP marks or an ASP .gcp) names image qb2_basic1b (before: 'C:\\data\\qb2_basic1b', not one of
the block's images)."""

from __future__ import annotations

import json
from pathlib import Path

from blockgraph.io.gcp_geojson import read_gcp_geojson
from blockgraph.io.tables import image_name_from_path, read_asp_gcp


def _feature(fn: str) -> dict:
    return {"type": "Feature", "properties": {"id": "g0", "filename": fn, "ji": [10.0, 20.0]},
            "geometry": {"type": "Point", "coordinates": [24.4, -33.65, 214.7]}}  # fmt: skip


def test_image_name_from_a_windows_path():
    assert image_name_from_path("C:\\data\\qb2_basic1b.tif") == "qb2_basic1b"
    assert image_name_from_path("..\\rpc\\foo_RPC.TXT") == "foo"
    assert image_name_from_path("dir/foo_RPC.TXT") == "foo"
    assert image_name_from_path(Path("/a/b/scene.tif")) == "scene"


def test_a_windows_filename_matches_its_image(tmp_path):
    f = tmp_path / "g.geojson"
    f.write_text(
        json.dumps(
            {"type": "FeatureCollection", "features": [_feature("C:\\data\\qb2_basic1b.tif")]}
        )
    )
    _, obs = read_gcp_geojson(f, image_names=["qb2_basic1b"])
    assert obs.image == ("qb2_basic1b",)


def test_an_asp_gcp_image_path_from_windows(tmp_path):
    p = tmp_path / "a.gcp"
    p.write_text("g1 47.3 8.5 499.5 1 1 1 D:\\sat\\scene_RPC.TXT 10 20 1 1\n")
    assert read_asp_gcp(p)[1].image == ("scene",)

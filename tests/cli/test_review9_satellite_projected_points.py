"""A points table in projected metres (UTM) is told to be converted to WGS84 degrees, and how
(review 9, defect 5): before, "latitude 4850073.971 outside [-90, 90] (lon before lat?)" — a hint
at the column order for a table in the wrong CRS — and "unknown column 'easting'"."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.gcp_geojson import read_gcp_geojson
from blockgraph.io.tables import read_asp_gcp, read_points_csv

HOW = "needs WGS84 longitude and latitude in degrees: convert projected coordinates first, e.g. with pyproj"  # fmt: skip


def test_utm_values_in_points_csv(tmp_path: Path) -> None:
    p = tmp_path / "points.csv"
    p.write_text("id,role,lon_deg,lat_deg,h_m\ng1,gcp,719021.408,4850073.971,33\n")
    with pytest.raises(FileFormatError) as exc:
        read_points_csv(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}, line 2, field 'lat_deg': longitude 719021.408 and latitude 4850073.971 are not degrees")  # fmt: skip
    assert "projected coordinates in metres (e.g. UTM easting, northing)" in msg
    assert f"points.csv {HOW}" in msg and "cs2cs" in msg and "lon before lat" not in msg


def test_a_small_northing_is_named_by_the_easting(tmp_path: Path) -> None:
    p = tmp_path / "points.csv"
    p.write_text(
        "id,role,lon_deg,lat_deg,h_m\ng1,gcp,500123.5,45.5,33\n"
    )  # a northing near the equator
    with pytest.raises(FileFormatError, match=r"field 'lon_deg': longitude 500123.5 and latitude 45.5 are not degrees"):  # fmt: skip
        read_points_csv(p)


def test_degrees_out_of_range_keep_the_order_hint(tmp_path: Path) -> None:
    p = tmp_path / "points.csv"
    p.write_text("id,role,lon_deg,lat_deg,h_m\ng1,gcp,43.77,131.72,33\n")  # lat, lon
    with pytest.raises(FileFormatError, match=r"latitude 131.72 outside \[-90, 90\] \(lon before lat\?\)"):  # fmt: skip
        read_points_csv(p)


def test_a_projected_header(tmp_path: Path) -> None:
    p = tmp_path / "points.csv"
    p.write_text("id,role,easting,northing,h_m\ng1,gcp,719021.408,4850073.971,33\n")
    with pytest.raises(FileFormatError) as exc:
        read_points_csv(p)
    msg = str(exc.value)
    assert f"{p}, line 1: columns ['easting', 'northing'] look like projected coordinates" in msg
    assert f"points.csv {HOW}" in msg


def test_asp_gcp_and_geojson_in_metres(tmp_path: Path) -> None:
    g = tmp_path / "a.gcp"
    g.write_text("1 4850073.971 719021.408 33 0.5 0.5 1.0 img.tif 10 20 1 1\n")
    with pytest.raises(FileFormatError, match=r"a.gcp, line 1, field 'lat_deg': longitude 719021.408 and latitude 4850073.971 are not degrees"):  # fmt: skip
        read_asp_gcp(g)
    feats = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [260702.07, 6273189.32, 214.7]},
              "properties": {"id": "g1", "filename": "qb.tif", "ji": [821.3, 62.3]}}]  # fmt: skip
    j = tmp_path / "g.geojson"
    j.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    with pytest.raises(FileFormatError) as exc:
        read_gcp_geojson(j)
    assert "features[0].geometry.coordinates[1]': longitude 260702.07 and latitude 6273189.32 are not degrees" in str(exc.value)  # fmt: skip
    assert f"GeoJSON (RFC 7946) {HOW}" in str(exc.value)

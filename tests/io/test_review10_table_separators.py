"""Review 10: tables separated by semicolons or tabs are refused as such (before: "unknown column
'id;role;...'"), and numbers with underscores, which Python's float reads (1_1047.835 as
11047.835), are refused with the file, line and field."""

from __future__ import annotations

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.colmap import read_colmap_text
from blockgraph.io.gps_csv import read_gps_csv
from blockgraph.io.odm_gcp import read_odm_gcp_list
from blockgraph.io.opensfm import read_opensfm_tracks
from blockgraph.io.tables import read_asp_gcp, read_observations_csv, read_points_csv

POINTS = "id,role,lon_deg,lat_deg,h_m\ng1,gcp,8.5,47.3,499.5\n"
OBS = "image,point,col,row\na,g1,100.5,200.5\n"
GPS = "image,x,y,z\nIMG_0000.JPG,8.549,47.369,499.323\n"
READERS = [("points.csv", POINTS, read_points_csv), ("obs.csv", OBS, read_observations_csv),
           ("gps.csv", GPS, read_gps_csv)]  # fmt: skip


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(("name", "text", "reader"), READERS, ids=[r[0] for r in READERS])
@pytest.mark.parametrize(("sep", "words"), [(";", "';' (semicolons)"), ("\t", "'\\t' (tabs)")])
def test_semicolons_and_tabs_are_named(tmp_path, name, text, reader, sep, words):
    p = _write(tmp_path, name, text.replace(",", sep))
    with pytest.raises(FileFormatError) as err:
        reader(p)
    msg = str(err.value)
    assert err.value.line == 1 and str(p) in msg
    assert f"comma-separated values expected; this file uses {words}" in msg
    assert "unknown column" not in msg
    if sep == ";":
        assert "decimal commas" in msg


def test_semicolons_with_decimal_commas(tmp_path):
    p = _write(tmp_path, "gps.csv", "image;x;y;z\nIMG_0000.JPG;8,549;47,369;499,323\n")
    with pytest.raises(FileFormatError, match=r"uses ';' .*decimal commas too, 47,369 for 47.369"):
        read_gps_csv(p)


@pytest.mark.parametrize(
    ("name", "text", "reader", "field"),
    [
        ("points.csv", POINTS.replace("499.5", "4_99.5"), read_points_csv, "h_m"),
        ("obs.csv", OBS.replace("100.5", "1_00.5"), read_observations_csv, "col"),
        ("gps.csv", GPS.replace("499.323", "4_99.323"), read_gps_csv, "z"),
        ("gcp_list.txt", "EPSG:32632\n465_997.9 5246369.1 394.3 3427.1 50.2 a.jpg g1\n", read_odm_gcp_list, "geo_x"),
        ("a.gcp", "g1 47.3 8.5 49_9.5 1 1 1 a.tif 10 20 1 1\n", read_asp_gcp, "h_m"),
    ],
)  # fmt: skip
def test_numbers_with_underscores_are_refused(tmp_path, name, text, reader, field):
    p = _write(tmp_path, name, text)
    with pytest.raises(FileFormatError) as err:
        reader(p)
    assert err.value.line == 2 - (name == "a.gcp") and err.value.field == field
    assert "got '" in str(err.value) and "underscore" in str(err.value)


def test_underscores_in_asp_image_blocks_colmap_and_tracks(tmp_path):
    with pytest.raises(
        FileFormatError, match="line 1: image block .* non-numeric value .*underscore"
    ):
        read_asp_gcp(_write(tmp_path, "b.gcp", "g1 47.3 8.5 499.5 1 1 1 a.tif 1_0 20 1 1\n"))
    with pytest.raises(FileFormatError, match=r"line 2, field 'x': .*'0.1_1'.*underscore"):
        read_opensfm_tracks(
            _write(tmp_path, "tracks.csv", "OPENSFM_TRACKS_VERSION_v2\na.jpg\t1\t1\t0.1_1\t0.1\t0.01\t1\t2\t3\t-1\t-1\n"),
            {"a.jpg": (400, 300)},
        )  # fmt: skip
    d = tmp_path / "m"
    d.mkdir()
    _write(d, "cameras.txt", "1 PINHOLE 640 480 500 500 320 240\n")
    _write(d, "points3D.txt", "1 0 0 10 255 0 0 0.5 1 0\n")
    _write(d, "images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1_00.0 240.0 1\n")
    with pytest.raises(FileFormatError, match=r"images.txt, line 2, field 'POINTS2D': .*'1_00.0'.*underscore"):  # fmt: skip
        read_colmap_text(d)
    _write(d, "images.txt", "1_0 1 0 0 0 0 0 0 1 a.jpg\n100.0 240.0 1\n")
    with pytest.raises(FileFormatError, match=r"line 1, field 'IMAGE_ID': expected int, got '1_0'"):
        read_colmap_text(d)

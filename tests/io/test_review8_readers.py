"""Malformed-input review 8 of the text readers: every bad file gives a FileFormatError naming the
file (and line / field), never a traceback or a silent acceptance.

Encodings (non-UTF-8 bytes, a byte-order mark), a folder given for a file, out-of-range
coordinates, empty tables, OpenSfM and COLMAP models with inconsistent ids, blockgraph's own output
points.csv given as input, and plain numbers in RPC messages.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError, InvalidInputError
from blockgraph.io import read_rpc, write_rpc_txt
from blockgraph.io.colmap import read_colmap_text
from blockgraph.io.gps_csv import read_gps_csv
from blockgraph.io.odm_gcp import read_odm_gcp_list
from blockgraph.io.opensfm import read_opensfm_reconstruction, read_opensfm_tracks
from blockgraph.io.tables import (
    read_asp_gcp,
    read_observations_csv,
    read_points_csv,
    read_strips_csv,
)
from tests.io.test_rpc_write import awkward_model

BOM = b"\xef\xbb\xbf"
POINTS = "id,role,lon_deg,lat_deg,h_m\ng1,gcp,10.5,45.25,300\ng2,check,10.6,45.3,310\n"
OBS = "image,point,col,row\nimg1,g1,10.5,20.5\n"
STRIPS = "image,strip\nimg1,s1\n"
ASP = "g1 45.25 10.5 300 1 1 2 img1.tif 10.5 20.5 1 1\n"
GPS = "image,x,y,z\na.jpg,10.5,45.25,500\nb.jpg,10.6,45.3,510\n"
GCP_LIST = "EPSG:32632\n465922.1 5011345.2 301.5 100.5 200.5 a.jpg g1\n"
CAMERAS = "# Camera list\n1 PINHOLE 640 480 500.0 500.0 320.0 240.0\n"
IMAGES = (
    "# Image list\n"
    "1 1 0 0 0 0 0 0 1 a.jpg\n"
    "320.0 240.0 1 100.5 50.5 -1\n"
    "2 1 0 0 0 0.1 0 0 1 b.jpg\n"
    "400.0 300.0 1\n"
)
POINTS3D = "# 3D points\n1 0.0 0.0 10.0 255 0 0 0.5 1 0 2 0\n"


def _reconstruction(**edits) -> list[dict]:
    r = {
        "cameras": {"cam": {"projection_type": "perspective", "width": 400, "height": 300,
                            "focal": 0.9, "k1": 0.0, "k2": 0.0}},
        "shots": {
            "a.jpg": {"camera": "cam", "rotation": [0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.0]},
            "b.jpg": {"camera": "cam", "rotation": [0.0, 0.0, 0.1], "translation": [1.0, 0.0, 0.0]},
        },
        "points": {"1": {"coordinates": [0.0, 0.0, 10.0]}},
        "reference_lla": {"latitude": 52.5, "longitude": 13.4, "altitude": 30.0},
    }  # fmt: skip
    for key, value in edits.items():
        *parents, last = key.split("/")
        d = r
        for k in parents:
            d = d[k]
        if value is None:
            del d[last]
        else:
            d[last] = value
    return [r]


def _write(path: Path, data: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        path.write_text(data, encoding="utf-8")
    else:
        path.write_bytes(data)
    return path


def _colmap(d: Path, cameras=CAMERAS, images=IMAGES, points=POINTS3D) -> Path:
    _write(d / "cameras.txt", cameras)
    _write(d / "images.txt", images)
    _write(d / "points3D.txt", points)
    return d


def _latin1(text: str) -> tuple[bytes, int]:
    """``text`` with 'é' (0xe9 in Latin-1) in the first data line, and that byte's offset."""
    first, rest = text.split("\n", 1)
    data = (first + "\n" + rest.replace("g1", "gé", 1).replace("a.jpg", "aé.jpg", 1)).encode(
        "latin-1"
    )
    return data, data.index(b"\xe9")


# ---------------------------------------------------------------------- 1. not UTF-8
TEXT_READERS: list[tuple[str, str, Callable[[Path], object]]] = [
    ("points.csv", POINTS, read_points_csv),
    ("obs.csv", OBS, read_observations_csv),
    ("strips.csv", STRIPS.replace("img1", "aé.jpg"), read_strips_csv),
    ("a.gcp", "# c\n" + ASP, read_asp_gcp),
    ("gps.csv", GPS, read_gps_csv),
    ("gcp_list.txt", GCP_LIST, read_odm_gcp_list),
    ("tracks.csv", "OPENSFM_TRACKS_VERSION_v2\na.jpg\t1\t1\t0.1\t0.1\t0.01\t1\t2\t3\t-1\t-1\n",
     lambda p: read_opensfm_tracks(p, {"a.jpg": (400, 300)})),
]  # fmt: skip


@pytest.mark.parametrize(("name", "text", "reader"), TEXT_READERS, ids=[t[0] for t in TEXT_READERS])
def test_latin1_file_is_refused_with_byte_and_offset(tmp_path, name, text, reader) -> None:
    data, at = _latin1(text)
    path = _write(tmp_path / name, data)
    line = data.count(b"\n", 0, at) + 1
    with pytest.raises(FileFormatError, match=rf"line {line}: not UTF-8 text \(byte 0xe9 at offset {at}\)") as exc:  # fmt: skip
        reader(path)
    assert exc.value.path == path


def test_latin1_colmap_and_opensfm_are_refused(tmp_path) -> None:
    d = _colmap(tmp_path / "m")
    _write(d / "images.txt", IMAGES.replace("a.jpg", "aé.jpg").encode("latin-1"))
    with pytest.raises(FileFormatError, match=r"images.txt, line 2: not UTF-8 text \(byte 0xe9"):
        read_colmap_text(d)
    p = _write(tmp_path / "reconstruction.json", json.dumps(_reconstruction()).replace("a.jpg", "aé.jpg").encode("latin-1"))  # fmt: skip
    with pytest.raises(
        FileFormatError, match=r"reconstruction.json, line 1: not UTF-8 text \(byte 0xe9"
    ):
        read_opensfm_reconstruction(p)


# ---------------------------------------------------------------------- 2. folders, missing files
FOLDER_READERS: list[tuple[str, Callable[[Path], object]]] = [
    ("points", read_points_csv),
    ("observations", read_observations_csv),
    ("strips", read_strips_csv),
    ("asp", read_asp_gcp),
    ("gps", read_gps_csv),
    ("gcp_list", read_odm_gcp_list),
    ("reconstruction", read_opensfm_reconstruction),
    ("tracks", lambda p: read_opensfm_tracks(p, {"a.jpg": (400, 300)})),
    ("rpc", read_rpc),
]


@pytest.mark.parametrize(("name", "reader"), FOLDER_READERS, ids=[t[0] for t in FOLDER_READERS])
def test_a_folder_for_a_file_is_named(tmp_path, name, reader) -> None:
    with pytest.raises(FileFormatError, match="is a folder, not a file") as exc:
        reader(tmp_path)
    assert exc.value.path == tmp_path


@pytest.mark.parametrize(("name", "reader"), FOLDER_READERS, ids=[t[0] for t in FOLDER_READERS])
def test_a_missing_file_is_a_file_format_error(tmp_path, name, reader) -> None:
    with pytest.raises(FileFormatError) as exc:
        reader(tmp_path / "nosuch.txt")
    assert isinstance(
        exc.value, InvalidInputError
    )  # existing `except InvalidInputError` still works
    assert exc.value.path == tmp_path / "nosuch.txt"


def test_colmap_model_given_as_a_file(tmp_path) -> None:
    with pytest.raises(FileFormatError, match="is a file, not a folder"):
        read_colmap_text(_write(tmp_path / "cameras.txt", CAMERAS))


def test_cli_points_folder_exits_2_naming_it(tmp_path, capsys) -> None:
    rpc = write_rpc_txt(awkward_model(3), tmp_path / "a_RPC.TXT")
    obs = _write(tmp_path / "obs.csv", OBS)
    folder = tmp_path / "demo"
    folder.mkdir()
    args = ["adjust", "satellite", "--rpc", str(rpc), "--points", str(folder),
            "--observations", str(obs), "--out", str(tmp_path / "out"), "--quiet"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{folder}: is a folder, not a file" in err and "Traceback" not in err


# ---------------------------------------------------------------------- 3. byte-order mark
def test_bom_is_accepted_everywhere(tmp_path) -> None:
    gps = read_gps_csv(_write(tmp_path / "gps.csv", BOM + GPS.encode()))
    assert gps.images == ("a.jpg", "b.jpg")
    gcps = read_odm_gcp_list(_write(tmp_path / "gcp_list.txt", BOM + GCP_LIST.encode()))
    assert gcps.crs == "EPSG:32632" and gcps.names == ("g1",)
    pts, obs = read_asp_gcp(_write(tmp_path / "a.gcp", BOM + ASP.encode()))
    assert pts.ids == ("g1",) and obs.point == ("g1",)
    d = tmp_path / "m"
    _write(d / "cameras.txt", BOM + CAMERAS.encode())
    _write(d / "images.txt", BOM + IMAGES.encode())
    _write(d / "points3D.txt", BOM + POINTS3D.encode())
    m = read_colmap_text(d)
    assert list(m.cameras) == [1] and [im.name for im in m.images] == ["a.jpg", "b.jpg"]
    rec = read_opensfm_reconstruction(
        _write(tmp_path / "r.json", BOM + json.dumps(_reconstruction()).encode())
    )
    assert rec.parts.image_names == ("a.jpg", "b.jpg")
    for name, text in (("points.csv", POINTS), ("obs.csv", OBS), ("strips.csv", STRIPS)):
        path = _write(tmp_path / name, BOM + text.encode())
        {"points.csv": read_points_csv, "obs.csv": read_observations_csv, "strips.csv": read_strips_csv}[name](path)  # fmt: skip


# ---------------------------------------------------------------------- 4. ranges
@pytest.mark.parametrize(
    ("row", "line_field", "message"),
    [
        ("c.jpg,10.5,147.36,500", "line 4, field 'y'", r"latitude 147.36 outside \[-90, 90\] \(EPSG:4979 takes x = lon, y = lat"),
        ("c.jpg,470,45.2,500", "line 4, field 'x'", r"longitude 470.0 outside \[-180, 180\]"),
        ("c.jpg,10.5,45.2,-6500000", "line 4, field 'z'", r"height -6500000.0 m is implausible .*\[-12 km, \+100 km\]"),
    ],
)  # fmt: skip
def test_gps_out_of_range(tmp_path, row, line_field, message) -> None:
    path = _write(tmp_path / "gps.csv", GPS + row + "\n")
    with pytest.raises(FileFormatError, match=rf"gps.csv, {line_field}: {message}"):
        read_gps_csv(path)


def test_gps_ranges_follow_the_crs(tmp_path) -> None:
    utm = "image,x,y,z\na.jpg,465922.1,5011345.2,500\n"
    assert read_gps_csv(_write(tmp_path / "u.csv", utm), "EPSG:32632").xyz_map[0, 0] == 465922.1
    with pytest.raises(
        FileFormatError, match="u.csv, line 2, field 'y': latitude 5011345.2 outside"
    ):
        read_gps_csv(tmp_path / "u.csv")  # UTM values read in the default EPSG:4979
    ecef = "image,x,y,z\na.jpg,4198944.6,0.0,4780233.2\n"
    assert read_gps_csv(_write(tmp_path / "e.csv", ecef), "EPSG:4978").xyz_map[0, 2] == 4780233.2
    with pytest.raises(FileFormatError, match="u.csv, line 2, field 'z': height 12000000.0 m"):
        read_gps_csv(_write(tmp_path / "u.csv", utm.replace(",500", ",12e6")), "EPSG:32632")


def test_gcp_list_geographic_header_with_utm_rows(tmp_path) -> None:
    path = _write(tmp_path / "gcp_list.txt", GCP_LIST.replace("EPSG:32632", "EPSG:4326"))
    with pytest.raises(FileFormatError, match=r"gcp_list.txt, line 2, field 'geo_y': latitude 5011345.2 outside \[-90, 90\] \(the projection line says 'EPSG:4326'"):  # fmt: skip
        read_odm_gcp_list(path)
    ok = read_odm_gcp_list(
        _write(tmp_path / "g.txt", "EPSG:4326\n10.5 45.25 300 100 200 a.jpg g1\n")
    )
    assert ok.xyz_map.tolist() == [[10.5, 45.25, 300.0]]
    with pytest.raises(
        FileFormatError, match=r"g.txt, line 2, field 'geo_z': height 150000.0 m is implausible"
    ):
        read_odm_gcp_list(_write(tmp_path / "g.txt", "EPSG:32632\n465922 5011345 150000 100 200 a.jpg g1\n"))  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (("10.5,45.25", "400,45.25"), "lon_deg", r"longitude 400.0 outside \[-180, 360\] \(lon before lat\?\)"),
        (("10.5,45.25", "-180.5,45.25"), "lon_deg", r"longitude -180.5 outside \[-180, 360\]"),
        (("10.5,45.25", "45.25,95.5"), "lat_deg", r"latitude 95.5 outside \[-90, 90\]"),
        ((",300", ",-20000"), "h_m", r"height -20000.0 m is implausible"),
    ],
)  # fmt: skip
def test_points_csv_out_of_range(tmp_path, edit, field, message) -> None:
    path = _write(tmp_path / "points.csv", POINTS.replace(*edit))
    with pytest.raises(FileFormatError, match=rf"points.csv, line 2, field '{field}': {message}"):
        read_points_csv(path)


def test_asp_gcp_out_of_range(tmp_path) -> None:
    with pytest.raises(FileFormatError, match=r"a.gcp, line 1, field 'lon_deg': longitude 400.5 outside \[-180, 360\]"):  # fmt: skip
        read_asp_gcp(_write(tmp_path / "a.gcp", ASP.replace(" 10.5 300", " 400.5 300")))
    with pytest.raises(FileFormatError, match=r"a.gcp, line 1, field 'h_m': height 300000.0 m"):
        read_asp_gcp(_write(tmp_path / "a.gcp", ASP.replace(" 300 ", " 300000 ")))


def test_planetary_east_longitudes_0_to_360_are_read(tmp_path) -> None:
    """Mars/Moon blocks (ISIS) give east longitudes in 0..360; geodetic -> ECEF is periodic, so
    200.5 is -159.5 (before review 8d: refused as "(lon before lat?)"). UAV GPS stays -180..180."""
    from blockgraph.frames.geodesy import ecef_from_geodetic

    pts = read_points_csv(_write(tmp_path / "points.csv", POINTS.replace("10.5,45.25", "200.5,45.25")))  # fmt: skip
    assert pts.lon_deg[0] == 200.5
    a, b = ecef_from_geodetic(200.5, 45.25, 300.0), ecef_from_geodetic(-159.5, 45.25, 300.0)
    assert np.allclose(a, b, atol=1e-6)
    gcp, _ = read_asp_gcp(_write(tmp_path / "a.gcp", ASP.replace(" 10.5 300", " 359.5 300")))
    assert float(gcp.lon_deg[0]) == 359.5
    with pytest.raises(FileFormatError, match=r"longitude 200.5 outside \[-180, 180\]"):
        read_gps_csv(_write(tmp_path / "gps.csv", GPS.replace("10.5,45.25", "200.5,45.25")))


def test_height_message_is_not_earth_only(tmp_path) -> None:
    with pytest.raises(FileFormatError, match=r"implausible for a point near a planet's surface"):
        read_points_csv(_write(tmp_path / "points.csv", POINTS.replace(",300", ",-20000")))


# ---------------------------------------------------------------------- 5. empty tables
def test_empty_tables_are_refused(tmp_path) -> None:
    with pytest.raises(FileFormatError, match="gcp_list.txt, line 2: no GCP rows"):
        read_odm_gcp_list(_write(tmp_path / "gcp_list.txt", "# survey\nEPSG:32632\n\n"))
    with pytest.raises(FileFormatError, match="gps.csv: no GPS rows"):
        read_gps_csv(_write(tmp_path / "gps.csv", "image,x,y,z\n\n"))


# ---------------------------------------------------------------------- 6. OpenSfM
def _rec(tmp_path: Path, **edits) -> Path:
    return _write(tmp_path / "reconstruction.json", json.dumps(_reconstruction(**edits)))


def test_opensfm_without_reference_lla_is_refused(tmp_path) -> None:
    path = _rec(tmp_path, reference_lla=None)
    with pytest.raises(FileFormatError, match=r"reconstruction.json, field 'reference_lla': reconstruction lacks 'reference_lla'"):  # fmt: skip
        read_opensfm_reconstruction(path)
    # older OpenSfM wrote the reference beside the reconstruction
    _write(tmp_path / "reference_lla.json", json.dumps({"latitude": 52.5, "longitude": 13.4, "altitude": 30.0}))  # fmt: skip
    frame = read_opensfm_reconstruction(path).frame
    assert (frame.lon0_deg, frame.lat0_deg, frame.h0_m) == (13.4, 52.5, 30.0)


@pytest.mark.parametrize(
    ("edits", "field", "message"),
    [
        ({"shots/a.jpg/camera": "nocam"}, "shots.a.jpg.camera", r"shot 'a.jpg': camera 'nocam' is not one of the reconstruction's cameras \['cam'\]"),
        ({"shots/a.jpg/translation": ["x", 0, 0]}, "shots.a.jpg.translation", r"shot 'a.jpg': shots.a.jpg.translation must be 3 finite numbers, got \['x', 0, 0\]"),
        ({"shots/b.jpg/rotation": [0, 0]}, "shots.b.jpg.rotation", r"must be 3 finite numbers, got \[0, 0\]"),
        ({"shots/b.jpg/rotation": None}, "shots.b.jpg.rotation", r"shot 'b.jpg' lacks 'rotation'"),
        ({"shots/b.jpg/gps_position": [1, 2]}, "shots.b.jpg.gps_position", "must be 3 finite numbers"),
        ({"reference_lla/latitude": 152.5}, "reference_lla.latitude", r"latitude 152.5 outside \[-90, 90\]"),
        ({"reference_lla/longitude": "east"}, "reference_lla.longitude", "expected a finite number, got 'east'"),
        ({"points/1/coordinates": [1, "y", 3]}, "points.1.coordinates", "point '1': points.1.coordinates must be 3 finite numbers"),
        ({"cameras/cam/focal": 0.0}, "cameras.cam", "camera 'cam': FrameIntrinsics: focal lengths must be positive"),
        ({"cameras/cam/width": "wide"}, "cameras.cam", "camera 'cam': a value is not a number"),
        ({"cameras/cam": {"projection_type": "brown", "width": 400, "height": 300, "focal_x": 1, "focal_y": 1,
                          "c_x": 0, "c_y": 0, "k1": 0, "k2": 0, "k3": 0.1, "p1": 0, "p2": 0}}, "k3", "brown k3=0.1 is not supported"),
    ],
)  # fmt: skip
def test_opensfm_bad_fields_name_file_shot_and_field(tmp_path, edits, field, message) -> None:
    path = _rec(tmp_path, **edits)
    with pytest.raises(
        FileFormatError, match=rf"reconstruction.json, field '{field}': .*{message}"
    ):
        read_opensfm_reconstruction(path)


SIZES = {"a.jpg": (400, 300), "b.jpg": (400, 300)}


def _row(image: str = "a.jpg", x: str = "0.1", y: str = "-0.1") -> str:
    return f"{image}\t7\t3\t{x}\t{y}\t0.01\t1\t2\t3\t-1\t-1\n"


def test_opensfm_tracks(tmp_path, caplog) -> None:
    head = "OPENSFM_TRACKS_VERSION_v2\n"
    ims, tids, uv = read_opensfm_tracks(_write(tmp_path / "t.csv", head + _row() + _row("b.jpg")), SIZES)  # fmt: skip
    assert ims == ("a.jpg", "b.jpg") and tids == ("7", "7")
    np.testing.assert_allclose(uv[0], [0.1 * 400 + 199.5, -0.1 * 400 + 149.5])
    with pytest.raises(FileFormatError, match=r"t.csv, line 3, field 'x': normalised x = 50.0 puts the keypoint at col 20199.5 px, outside image 'b.jpg' \(400 x 300 px\)"):  # fmt: skip
        read_opensfm_tracks(
            _write(tmp_path / "t.csv", head + _row() + _row("b.jpg", x="50")), SIZES
        )
    with pytest.raises(FileFormatError, match=r"t.csv, line 2, field 'y': expected a finite normalised coordinate, got 'nan'"):  # fmt: skip
        read_opensfm_tracks(_write(tmp_path / "t.csv", head + _row(y="nan")), SIZES)
    with pytest.raises(FileFormatError, match=r"t.csv, line 1: unknown tracks version 'OPENSFM_TRACKS_VERSION_v9'"):  # fmt: skip
        read_opensfm_tracks(
            _write(tmp_path / "t.csv", "OPENSFM_TRACKS_VERSION_v9\n" + _row()), SIZES
        )
    with pytest.raises(FileFormatError, match=r"t.csv: none of the 2 rows names an image of the reconstruction \(e.g. 'c.jpg', line 2"):  # fmt: skip
        read_opensfm_tracks(_write(tmp_path / "t.csv", head + _row("c.jpg") + _row("d.jpg")), SIZES)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.opensfm"):
        ims, _, _ = read_opensfm_tracks(_write(tmp_path / "t.csv", head + _row("c.jpg") + _row()), SIZES)  # fmt: skip
    assert ims == ("a.jpg",)
    assert "rows of 1 image(s) not in the reconstruction are skipped" in caplog.text and "'c.jpg' on line 2" in caplog.text  # fmt: skip
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.opensfm"):
        ims, _, _ = read_opensfm_tracks(_write(tmp_path / "t.csv", _row()), SIZES)  # OpenSfM's v0
    assert ims == ("a.jpg",) and "read as a version-0 file" in caplog.text


# ---------------------------------------------------------------------- 7. COLMAP
def test_colmap_zero_focal_names_file_and_line(tmp_path) -> None:
    d = _colmap(tmp_path, cameras=CAMERAS.replace("500.0 500.0", "0 500.0"))
    with pytest.raises(FileFormatError, match=r"cameras.txt, line 2, field 'PARAMS': camera 1 \(PINHOLE\): FrameIntrinsics: focal lengths must be positive"):  # fmt: skip
        read_colmap_text(d)


def test_colmap_duplicate_image_name_and_id(tmp_path) -> None:
    d = _colmap(tmp_path, images=IMAGES.replace("b.jpg", "a.jpg"))
    with pytest.raises(FileFormatError, match=r"images.txt, line 4, field 'NAME': duplicate image NAME 'a.jpg' \(first on line 2, IMAGE_ID 1\)"):  # fmt: skip
        read_colmap_text(d)
    d = _colmap(tmp_path, images=IMAGES.replace("2 1 0 0 0 0.1", "1 1 0 0 0 0.1"))
    with pytest.raises(FileFormatError, match=r"images.txt, line 4, field 'IMAGE_ID': duplicate IMAGE_ID 1 \(first on line 2\)"):  # fmt: skip
        read_colmap_text(d)
    d = _colmap(tmp_path, points=POINTS3D + "1 1 1 1 0 0 0 0.5\n")
    with pytest.raises(FileFormatError, match=r"points3D.txt, line 3, field 'POINT3D_ID': duplicate POINT3D_ID 1 \(first on line 2\)"):  # fmt: skip
        read_colmap_text(d)


def test_colmap_dangling_point3d_ids_are_warned_with_a_count(tmp_path, caplog) -> None:
    d = _colmap(tmp_path, images=IMAGES.replace("400.0 300.0 1", "400.0 300.0 1 5 5 99 6 6 98"))
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.colmap"):
        m = read_colmap_text(d)
    assert "2 keypoints of 1 images name a POINT3D_ID that" in caplog.text and "e.g. 99 in image 'b.jpg'" in caplog.text  # fmt: skip
    ii, jj, _ = m.observations()
    assert ii.tolist() == [0, 1] and jj.tolist() == [0, 0]  # -1 stays 'no point', 99/98 left out
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="blockgraph.io.colmap"):
        read_colmap_text(_colmap(tmp_path))
    assert "POINT3D_ID" not in caplog.text
    d = _colmap(tmp_path, images=IMAGES.replace("100.5 50.5 -1", "100.5 50.5 -3"))
    with pytest.raises(FileFormatError, match=r"images.txt, line 3, field 'POINTS2D': POINTS2D entry 1: POINT3D_ID '-3' is not an id"):  # fmt: skip
        read_colmap_text(d)


def test_colmap_truncated_images_txt(tmp_path) -> None:
    lines = IMAGES.splitlines(keepends=True)
    d = _colmap(tmp_path, images="".join(lines[:2] + lines[3:]))  # image 1 lost its POINTS2D line
    with pytest.raises(FileFormatError, match=r"images.txt, line 3: image 1 'a.jpg' \(line 2\) has no POINTS2D line: .* Line 3 is the next image's first line"):  # fmt: skip
        read_colmap_text(d)
    d = _colmap(tmp_path, images="".join(lines[:4]))  # the file ends after image 2's first line
    with pytest.raises(FileFormatError, match=r"images.txt, line 5: image 2 'b.jpg' \(line 4\) has no POINTS2D line"):  # fmt: skip
        read_colmap_text(d)


# ---------------------------------------------------------------------- 8. output points.csv
def test_blockgraph_output_points_csv_is_refused_with_an_explanation(tmp_path) -> None:
    out = "id,role,lon_deg,lat_deg,h_m,sigma_x_m,sigma_y_m,sigma_h_m\ng1,gcp,10.5,45.25,300,0.1,0.1,0.2\n"
    with pytest.raises(FileFormatError, match=r"points.csv, line 1: this is the points.csv that blockgraph adjust writes .*posterior sigmas.*sigma_xy_m,sigma_h_m"):  # fmt: skip
        read_points_csv(_write(tmp_path / "points.csv", out))


# ---------------------------------------------------------------------- 9. RPC numbers
def test_rpc_zero_denominator_constant_is_printed_plainly(tmp_path) -> None:
    path = write_rpc_txt(awkward_model(5), tmp_path / "a_RPC.TXT")
    text = "\n".join(
        "LINE_DEN_COEFF_1: 0.0" if ln.startswith("LINE_DEN_COEFF_1:") else ln
        for ln in path.read_text().splitlines()
    )
    path.write_text(text + "\n")
    with pytest.raises(InvalidInputError, match=r"its constant term is 0.0, so") as exc:
        read_rpc(path)
    assert "np.float64" not in str(exc.value)

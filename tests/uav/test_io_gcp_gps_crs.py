"""ODM gcp_list.txt, GPS CSV and map-CRS handling (UTM, TWD97, compound/geoid heights)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import FileFormatError, InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.map_crs import (
    enu_from_map,
    geodetic_from_map,
    has_geoid_heights,
    map_axes_from_enu_rotation,
    map_from_enu,
)
from blockgraph.graphs.observations import PointRole
from blockgraph.io.gps_csv import read_gps_csv, write_gps_csv
from blockgraph.io.odm_gcp import odm_projection_to_crs, read_odm_gcp_list, write_odm_gcp_list

GCP = """WGS84 UTM 33N
# comment
389000.0 5820000.0 40.0 100.0 200.0 a.jpg g1
389000.0 5820000.0 40.0 110.0 210.0 b.jpg g1 sigma_h_m=0.01 sigma_v_m=0.03
389100.0 5820050.0 41.5 300.0 400.0 b.jpg c1 role=check
389200.0\t5820100.0\t42.0\t500.0\t600.0\tc.jpg
"""


def test_read_odm_gcp_list(tmp_path):
    p = tmp_path / "gcp_list.txt"
    p.write_text(GCP)
    g = read_odm_gcp_list(p)
    assert g.crs == "EPSG:32633"
    assert g.names[:2] == ("g1", "c1") and g.names[2].startswith("gcp@389200.000")
    assert g.roles == (PointRole.GCP, PointRole.CHECK, PointRole.GCP)
    assert g.sigma_h_m[0] == 0.01 and np.isnan(g.sigma_h_m[1])
    assert g.obs_point.tolist() == [0, 0, 1, 2]
    # ODM pixels are already 0-based pixel-centre: no offset.
    assert g.obs_uv_px[0].tolist() == [100.0, 200.0]
    assert g.with_checks({"g1"}).roles[0] is PointRole.CHECK
    write_odm_gcp_list(g, tmp_path / "out.txt")
    g2 = read_odm_gcp_list(tmp_path / "out.txt")
    assert g2.names == g.names and g2.roles == g.roles
    np.testing.assert_array_equal(g2.xyz_map, g.xyz_map)
    np.testing.assert_array_equal(g2.sigma_h_m, g.sigma_h_m)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("+proj=nonsense\n", r"line 1, field 'projection'"),
        ("EPSG:32633\n1 2 3 4 5\n", r"line 2: expected 'geo_x"),
        ("EPSG:32633\n1 2 x 4 5 a.jpg\n", r"line 2, field 'geo_z'"),
        (
            "EPSG:32633\n1 2 3 4 5 a.jpg g sigma_h=1\n",
            r"line 2, field 'sigma_h'.*did you mean 'sigma_h_m'",
        ),
        # the coordinate that differs (before: always 'geo_x')
        (
            "EPSG:32633\n1 2 3 4 5 a.jpg g\n1 2 4 4 5 b.jpg g\n",
            r"line 3, field 'geo_z'.*\(1\.000, 2\.000, 4\.000\) here",
        ),
        ("EPSG:32633\n1 2 3 4 5 a.jpg g\n1 7 3 4 5 b.jpg g\n", r"line 3, field 'geo_y'"),
        ("EPSG:32633\n1 2 3 4 5 a.jpg g sigma_v_m=-1\n", r"field 'sigma_v_m'"),
        # another format where a gcp_list is expected (before: PROJ's "unrecognised projection '{'")
        ('{"points": []}\n', r"line 1: not an ODM gcp_list.txt but a JSON file \(OpenSfM"),
        ("name,x,y,z\ng1,1,2,3\n", r"line 1: not an ODM gcp_list.txt but a CSV file"),
    ],
)
def test_odm_gcp_named_errors(tmp_path, text, match):
    p = tmp_path / "g.txt"
    p.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        read_odm_gcp_list(p)


def test_projection_lines_with_commas_are_still_read(tmp_path):
    """The JSON / CSV detection runs only once PROJ refused the line (review: a +towgs84=...
    projection line was refused as "a CSV file")."""
    p = tmp_path / "g.txt"
    p.write_text("+proj=utm +zone=32 +ellps=intl +towgs84=-87,-98,-121,0,0,0,0 +units=m +no_defs\n"
                 "500000 5000000 100 10 20 a.jpg g1\n")  # fmt: skip
    g = read_odm_gcp_list(p)
    assert g.names == ("g1",) and "towgs84" in str(g.crs)


def test_odm_projection_forms():
    assert odm_projection_to_crs("WGS84 UTM 11N") == "EPSG:32611"
    assert odm_projection_to_crs("WGS84 UTM 21S") == "EPSG:32721"
    assert odm_projection_to_crs("EPSG:3826") == "EPSG:3826"


def test_gps_csv(tmp_path):
    p = tmp_path / "gps.csv"
    p.write_text(
        "image,x,y,z,sigma_h_m,sigma_v_m\na.jpg,13.4,52.5,80.0,0.05,\nb.jpg,13.41,52.5,81.0,,\n"
    )
    t = read_gps_csv(p)
    assert t.crs == "EPSG:4979" and t.images == ("a.jpg", "b.jpg")
    assert t.sigma_h_m[0] == 0.05 and np.isnan(t.sigma_v_m[0])
    write_gps_csv(t, tmp_path / "o.csv")
    t2 = read_gps_csv(tmp_path / "o.csv")
    np.testing.assert_array_equal(t2.xyz_map, t.xyz_map)
    p.write_text("image,lon,y,z\na.jpg,1,2,3\n")
    with pytest.raises(FileFormatError, match=r"line 1, field 'x'"):
        read_gps_csv(p)
    p.write_text("image,x,y,z\na.jpg,1,two,3\n")
    with pytest.raises(FileFormatError, match=r"line 2, field 'y'"):
        read_gps_csv(p)
    p.write_text("image,x,y,z\na.jpg,1,2,3\na.jpg,1,2,3\n")
    with pytest.raises(FileFormatError, match=r"line 3, field 'image'"):
        read_gps_csv(p)


def test_crs_round_trips_utm_twd97_ecef():
    frame = LocalFrame(121.0, 24.0, 100.0)
    enu = np.array([[0.0, 0.0, 0.0], [120.0, -80.0, 35.0], [-300.0, 250.0, -20.0]])
    for crs in ("EPSG:4979", "EPSG:32651", "EPSG:3826", "EPSG:4978"):
        m = map_from_enu(enu, crs, frame)
        np.testing.assert_allclose(enu_from_map(m, crs, frame), enu, atol=1e-6)
    # Horizontal-only projected CRS: heights are ellipsoidal and pass straight through.
    np.testing.assert_allclose(map_from_enu(enu[:1], "EPSG:3826", frame)[0, 2], 100.0, atol=1e-6)
    # TM2 (TWD97) at its central meridian: grid north = true north.
    np.testing.assert_allclose(
        map_axes_from_enu_rotation(enu[0], "EPSG:3826", frame), np.eye(3), atol=1e-6
    )
    r = map_axes_from_enu_rotation(enu[0], "EPSG:32651", frame)  # UTM 51N, 2° west of its meridian
    assert 0.005 < abs(np.arctan2(r[1, 0], r[0, 0])) < 0.02


def test_geoid_heights_need_grid_or_explicit_undulation():
    crs = "EPSG:32633+5773"
    assert has_geoid_heights(crs) and not has_geoid_heights("EPSG:32633")
    pts = np.array([[389000.0, 5820000.0, 40.0]])
    try:
        out = geodetic_from_map(pts, crs)
    except InvalidInputError as exc:  # offline: the EGM96 grid is not installed
        assert "geoid grid" in str(exc) and "egm96" in str(exc)
    else:  # the grid is installed: EGM96 undulation in Berlin is about +40 m
        assert 35 < out[0, 2] - 40.0 < 45
    out = geodetic_from_map(pts, crs, geoid_undulation_m=39.5)
    assert out[0, 2] == pytest.approx(79.5)
    np.testing.assert_allclose(out[0, :2], geodetic_from_map(pts, "EPSG:32633")[0, :2])


def test_geoid_grid_check_ignores_a_globally_enabled_proj_network():
    # srtm4 (imported by rpcm) enables PROJ's network globally; offline, a "remote" grid must
    # still count as missing rather than letting the transform return inf.
    from pyproj import network

    from blockgraph.frames import map_crs

    was = network.is_network_enabled()
    network.set_network_enabled(active=True)
    try:
        map_crs._offline_group.cache_clear()
        test_geoid_heights_need_grid_or_explicit_undulation()
        assert network.is_network_enabled()  # the check leaves the global setting as it was
    finally:
        network.set_network_enabled(active=was)
        map_crs._offline_group.cache_clear()

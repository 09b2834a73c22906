"""Coordinates that cannot be in the CRS they are read in — lon/lat degrees under a UTM header,
x and y swapped — are refused by the gcp_list and GPS CSV readers, naming the file's CRS line and
the CRS's area of use (review 9: g_hdr_mismatch.txt, EPSG:32611 with lon/lat values, gave
misleading datum warnings and "its marks were rejected")."""

from __future__ import annotations

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError
from blockgraph.io.gps_csv import read_gps_csv
from blockgraph.io.odm_gcp import implausible_map_coordinates, read_odm_gcp_list
from tests.cli.uav_session import uav_block_files

ROWS = ["{} {} 0.0 3609.4 2293.8 IMG_0037.jpg gcp02", "{} {} 0.0 589.7 1026.5 IMG_0121.jpg gcp02",
        "{} {} 1.0 3472.2 1000.6 IMG_0052.jpg gcp04"]  # fmt: skip
UTM = [(235269.88, 3811198.11), (235269.88, 3811198.11), (235262.54, 3811203.5)]
LONLAT = [(-119.880078529, 34.408366648), (-119.880078529, 34.408366648), (-119.880159959, 34.408413316)]  # fmt: skip


def _list(tmp_path, header, coords):
    p = tmp_path / "g.txt"
    p.write_text("\n".join([header, *(r.format(x, y) for r, (x, y) in zip(ROWS, coords, strict=True))]) + "\n")  # fmt: skip
    return p


def test_degrees_under_a_utm_header_name_the_crs_line(tmp_path):
    p = _list(tmp_path, "EPSG:32611", LONLAT)
    with pytest.raises(FileFormatError) as exc:
        read_odm_gcp_list(p)
    text = str(exc.value)
    assert text.startswith(f"{p}, line 2, field 'geo_x': x -119.8800785, y 34.40836665 are not plausible in the CRS of line 1 ('EPSG:32611'): they look like longitude / latitude degrees")  # fmt: skip
    assert "WGS 84 / UTM zone 11N, area of use lon -120..-114, lat 0..84: x 166021..833979" in text
    # a PROJ string that PROJ identifies is judged the same way
    with pytest.raises(FileFormatError, match="look like longitude / latitude degrees"):
        read_odm_gcp_list(_list(tmp_path, "+proj=utm +zone=11 +datum=WGS84 +units=m +no_defs", LONLAT))  # fmt: skip


def test_swapped_or_far_coordinates_are_refused_by_line(tmp_path):
    far = [UTM[0], UTM[1], (235262.54, 38112035.0)]  # a digit too many
    with pytest.raises(FileFormatError, match=r"line 4, field 'geo_x': x 235262.54, y 38112035 .*lie far outside the CRS's area of use"):  # fmt: skip
        read_odm_gcp_list(_list(tmp_path, "EPSG:32611", far))
    with pytest.raises(FileFormatError, match=r"line 2, .*x and y swapped"):
        read_odm_gcp_list(_list(tmp_path, "EPSG:32611", [(y, x) for x, y in UTM]))


@pytest.mark.parametrize(
    "header", ["EPSG:32611", "EPSG:32610", "EPSG:32611+5773", "+proj=tmerc +lat_0=34.4 +lon_0=-119.88 +x_0=0 +y_0=0"]
)  # fmt: skip
def test_plausible_coordinates_are_read(tmp_path, header):
    # the next zone (450 km off: the GPS check's to find) and a local CRS without an area of use
    coords = [(1.0, 2.0), (1.0, 2.0), (30.0, 60.0)] if "tmerc" in header else UTM
    assert len(read_odm_gcp_list(_list(tmp_path, header, coords)).names) == 2


def test_norway_in_utm33_is_plausible():
    import numpy as np

    # Finnmark (31 E, 70 N) in ETRS89 / UTM 33N, 13 degrees east of the zone, as Norway uses it
    assert implausible_map_coordinates(np.array([1_100_000.0]), np.array([7_900_000.0]), "EPSG:25833") is None  # fmt: skip


def test_gps_csv_degrees_under_a_projected_gps_crs(tmp_path, capsys):
    _, d = uav_block_files(tmp_path / "in")
    with pytest.raises(FileFormatError, match=r"gps\.csv, line 2, field 'x': x 8\.549045593, y 47\.36911187 are not plausible in EPSG:32632, the CRS the file is read in \(--gps-crs\): they look like longitude"):  # fmt: skip
        read_gps_csv(d / "gps.csv", "EPSG:32632")
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"), "--gps-crs", "EPSG:32632",
            "--gcps", str(d / "gcp_list.txt"), "--no-plots", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    assert "are not plausible in EPSG:32632" in capsys.readouterr().err

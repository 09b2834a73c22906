"""Review 10: the GPS CSV follows the table rules of points.csv: unknown columns are refused
(naming them and the known ones, with a did-you-mean), and so are rows with more fields than the
header (before: a misspelt sigma_h was ignored, the defaults used; a decimal comma in z,
47.369,499,323, read z = 499)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.gps_csv import read_gps_csv
from blockgraph.io.tables import read_points_csv

ROW = "IMG_0000.JPG,8.549,47.369,499.323"


def _gps(tmp_path, text):
    p = tmp_path / "gps.csv"
    p.write_text(text)
    return p


def test_misspelt_sigma_columns_are_refused_with_a_did_you_mean(tmp_path):
    p = _gps(tmp_path, f"image,x,y,z,sigma_h,sigma_v\n{ROW},1.0,2.0\n")
    with pytest.raises(FileFormatError) as err:
        read_gps_csv(p)
    msg = str(err.value)
    assert err.value.line == 1 and err.value.field == "sigma_h" and str(p) in msg
    assert "unknown columns 'sigma_h', 'sigma_v'" in msg and "did you mean 'sigma_h_m'?" in msg
    assert "['image', 'x', 'y', 'z'], optional ['sigma_h_m', 'sigma_v_m']" in msg


def test_other_columns_are_ignored_with_a_warning(tmp_path, caplog):
    """Review 10b: flight-log exports carry yaw, time, ... columns, which the review's first fix
    refused; they are ignored (a warning names them), and data rows ending in an empty cell
    under a header without one are read."""
    import logging

    with caplog.at_level(logging.WARNING):
        t = read_gps_csv(_gps(tmp_path, f"image,x,y,z,yaw_deg,time\n{ROW},12,10:01:02\n"))
    assert t.images == ("IMG_0000.JPG",) and "columns 'yaw_deg', 'time' ignored" in caplog.text
    t = read_gps_csv(_gps(tmp_path, f"image,x,y,z\n{ROW},\n"))
    assert t.images == ("IMG_0000.JPG",)


def test_a_decimal_comma_in_z_is_refused_not_cut(tmp_path):
    p = _gps(tmp_path, "image,x,y,z\nIMG_0000.JPG,8.549,47.369,499,323\n")
    with pytest.raises(FileFormatError, match=r"gps.csv, line 2: expected 4 values, got 5: more fields") as err:  # fmt: skip
        read_gps_csv(p)
    assert "decimal comma" in str(err.value)


def test_missing_x_names_the_unknown_columns(tmp_path):
    with pytest.raises(FileFormatError, match=r"field 'x': missing column 'x'.*'lon', 'lat' are unknown"):  # fmt: skip
        read_gps_csv(_gps(tmp_path, "image,lon,lat,z\nIMG_0000.JPG,8.5,47.3,499\n"))


def test_blockgraph_cameras_csv_is_not_a_gps_file(tmp_path):
    p = _gps(tmp_path, f"image,x,y,z,omega_deg,phi_deg,kappa_deg\n{ROW},0,0,0\n")
    with pytest.raises(FileFormatError, match="cameras.csv that blockgraph adjust frame writes"):
        read_gps_csv(p)


def test_a_trailing_comma_and_empty_sigmas_are_still_read(tmp_path):
    t = read_gps_csv(_gps(tmp_path, f"image,x,y,z,sigma_h_m,sigma_v_m,\n{ROW},,2.0,\n"))
    assert t.images == ("IMG_0000.JPG",) and np.isnan(t.sigma_h_m[0]) and t.sigma_v_m[0] == 2.0
    with pytest.raises(FileFormatError, match="line 2: expected 6 values, got 7: more fields"):
        read_gps_csv(_gps(tmp_path, f"image,x,y,z,sigma_h_m,sigma_v_m,\n{ROW},,2.0,5\n"))


def test_points_csv_says_the_same(tmp_path):
    p = tmp_path / "points.csv"
    p.write_text("id,role,lon_deg,lat_deg,h_m\ng1,gcp,8.5,47.3,499,32\n")
    with pytest.raises(FileFormatError, match=r"line 2: expected 5 values, got 6: more fields.*decimal comma"):  # fmt: skip
        read_points_csv(p)

"""Observation tables: round trips and named errors for bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import FileFormatError, InvalidInputError
from blockgraph.graphs.observations import PointRole
from blockgraph.io.tables import (
    image_name_from_path,
    read_asp_gcp,
    read_observations_csv,
    read_points_csv,
    read_strips_csv,
    write_observations_csv,
    write_points_csv,
)

POINTS = """id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m
g1,gcp,13.4000000000000001,52.5,41.25,0.3,
c1,check,13.41,52.51,40.0,,
t1,tie,,,,,
"""
OBS = """image,point,col,row,sigma_px
imgA,g1,100.25,200.5,0.5
imgA,t1,1.0e3,2e3,
imgB,g1,101.0,199.0,
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_points_and_observations_round_trip(tmp_path: Path) -> None:
    pts = read_points_csv(_write(tmp_path, "points.csv", POINTS))
    assert pts.ids == ("g1", "c1", "t1")
    assert pts.roles == (PointRole.GCP, PointRole.CHECK, PointRole.TIE)
    assert pts.has_coordinates.tolist() == [True, True, False]
    assert pts.sigma_xy_m[0] == 0.3 and np.isnan(pts.sigma_h_m[0])
    obs = read_observations_csv(_write(tmp_path, "obs.csv", OBS), default_sigma_px=0.7)
    assert obs.sigma_px.tolist() == [0.5, 0.7, 0.7]
    assert obs.image_names == ("imgA", "imgB")
    write_points_csv(tmp_path / "p2.csv", pts)
    write_observations_csv(tmp_path / "o2.csv", obs)
    pts2 = read_points_csv(tmp_path / "p2.csv")
    obs2 = read_observations_csv(tmp_path / "o2.csv")
    np.testing.assert_array_equal(pts2.lon_deg, pts.lon_deg)
    np.testing.assert_array_equal(obs2.col, obs.col)
    assert pts2.roles == pts.roles


def test_image_name_from_path() -> None:
    assert image_name_from_path("dir/foo_RPC.TXT") == "foo"
    assert image_name_from_path("foo.RPB") == "foo"
    assert image_name_from_path("po_1106371_pan_0000000_rpc.txt") == "po_1106371_pan_0000000"
    assert image_name_from_path("scene.tif") == "scene"


@pytest.mark.parametrize(
    ("name", "text", "line", "field", "match"),
    [
        ("points.csv", "", 1, None, "empty file"),
        ("points.csv", "id,role,lon_deg,lat_deg\n", 1, "h_m", "missing column"),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m,sigma_xy\n",
            1,
            "sigma_xy",
            "did you mean 'sigma_xy_m'",
        ),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m\ng1,gcp,1,2,x\n",
            2,
            "h_m",
            "expected a number",
        ),
        ("points.csv", "id,role,lon_deg,lat_deg,h_m\ng1,gcp,1,2,nan\n", 2, "h_m", "finite"),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m\ng1,gcp,1,2,3\ng1,tie,,,\n",
            3,
            "id",
            "duplicate point id",
        ),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m\ng1,control,1,2,3\n",
            2,
            "role",
            "unknown point role",
        ),
        ("points.csv", "id,role,lon_deg,lat_deg,h_m\ng1,gcp,,,\n", 2, "lon_deg", "empty"),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m\nt1,tie,1,,\n",
            2,
            "lat_deg",
            "all given or all empty",
        ),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m\ng1,gcp,52.5,113.4,3\n",
            2,
            "lat_deg",
            "lon before lat",
        ),
        (
            "points.csv",
            "id,role,lon_deg,lat_deg,h_m,sigma_h_m\ng1,gcp,1,2,3,-1\n",
            2,
            "sigma_h_m",
            "positive",
        ),
        ("points.csv", "id,role,lon_deg,lat_deg,h_m\ng1,gcp,1,2\n", 2, None, "expected 5 values"),
        ("obs.csv", "image,point,col\n", 1, "row", "missing column"),
        ("obs.csv", "image,point,col,row\na,p,1,2\na,p,3,4\n", 3, None, "duplicate observation"),
        ("obs.csv", "image,point,col,row\na,p,1,inf\n", 2, "row", "finite"),
        ("obs.csv", "image,point,col,row,sigma_px\na,p,1,2,0\n", 2, "sigma_px", "positive"),
        ("obs.csv", "image,point,col,row\n,p,1,2\n", 2, "image", "empty image"),
        ("obs.csv", "image,point,col,row\n", None, None, "no observations"),
    ],
)
def test_bad_tables_name_file_line_and_field(tmp_path, name, text, line, field, match) -> None:
    path = _write(tmp_path, name, text)
    reader = read_points_csv if name == "points.csv" else read_observations_csv
    with pytest.raises(FileFormatError, match=match) as info:
        reader(path)
    err = info.value
    assert err.path == path and str(path) in str(err)
    assert err.line == line
    if field is not None:
        assert err.field == field


def test_strips(tmp_path: Path) -> None:
    assert read_strips_csv(_write(tmp_path, "s.csv", "image,strip\na,s1\nb,s1\n")) == {
        "a": "s1",
        "b": "s1",
    }
    with pytest.raises(FileFormatError, match="listed twice"):
        read_strips_csv(_write(tmp_path, "s2.csv", "image,strip\na,s1\na,s2\n"))


def test_asp_gcp(tmp_path: Path) -> None:
    text = (
        "# id lat lon h sx sy sz img col row sc sr\n"
        "p1 52.5 13.4 40 0.5 0.5 1.0 imgA.tif 10 20 1 1 imgB_RPC.TXT 30 40 2 2\n"
    )
    pts, obs = read_asp_gcp(_write(tmp_path, "a.gcp", text))
    assert pts.lon_deg[0] == 13.4 and pts.lat_deg[0] == 52.5
    assert pts.sigma_xy_m[0] == pytest.approx(0.5) and pts.sigma_h_m[0] == 1.0
    assert obs.image == ("imgA", "imgB") and obs.sigma_px.tolist() == [1.0, 2.0]
    with pytest.raises(FileFormatError, match="latitude first") as info:
        read_asp_gcp(_write(tmp_path, "b.gcp", "p1 113.4 52.5 40 1 1 1\n"))
    assert info.value.line == 1
    with pytest.raises(FileFormatError, match="plus 5 per image"):
        read_asp_gcp(_write(tmp_path, "c.gcp", "p1 52 13 40 1 1 1 img 1 2\n"))


def test_ground_points_validation() -> None:
    from blockgraph.graphs.observations import GroundPoints

    with pytest.raises(InvalidInputError, match="has role gcp but no coordinates"):
        GroundPoints(("a",), (PointRole.GCP,), [np.nan], [np.nan], [np.nan], [np.nan], [np.nan])
    pts = GroundPoints(
        ("a", "b"),
        (PointRole.GCP, PointRole.GCP),
        [1, 2],
        [3, 4],
        [5, 6],
        [np.nan] * 2,
        [np.nan] * 2,
    )
    assert pts.with_roles({"b": PointRole.CHECK}).roles == (PointRole.GCP, PointRole.CHECK)
    with pytest.raises(InvalidInputError, match="did you mean 'b'"):
        pts.index_of(["bb"])


def test_gcp_subset_roles() -> None:
    from blockgraph.graphs.observations import GroundPoints

    nan = [np.nan] * 4
    pts = GroundPoints(("g1", "g2", "c1", "t1"), (PointRole.GCP, PointRole.GCP, PointRole.CHECK, PointRole.TIE),
                       [1, 2, 3, np.nan], [1, 2, 3, np.nan], [1, 2, 3, np.nan], nan, nan)  # fmt: skip
    assert pts.with_gcp_subset(None) is pts
    sub = pts.with_gcp_subset(["g2", "c1"])
    assert sub.role_of() == {
        "g1": PointRole.CHECK,
        "g2": PointRole.GCP,
        "c1": PointRole.GCP,
        "t1": PointRole.TIE,
    }
    with pytest.raises(InvalidInputError, match="'t1' has no coordinates"):
        pts.with_gcp_subset(["t1"])

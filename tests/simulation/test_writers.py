"""Writers: files read back through blockgraph.io (and pyproj) reproduce the block exactly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.frames.crs import GEODETIC_3D, transform_points
from blockgraph.graphs.observations import PointRole
from blockgraph.io import read_rpc
from blockgraph.io.tables import read_observations_csv, read_points_csv, read_strips_csv
from blockgraph.simulation.satellite import (
    ObservationSpec,
    SatelliteBlock,
    SatelliteView,
    Zy3BlockSpec,
    simulate_zy3_block,
)
from blockgraph.simulation.uav import FlightPlan, UavBlock, UavSpec, simulate_uav_block
from blockgraph.simulation.writers import utm_crs_for, write_satellite_block, write_uav_block


@pytest.fixture(scope="module")
def sat() -> SatelliteBlock:
    spec = Zy3BlockSpec(scenes_per_pass=(1, 2), views=(SatelliteView.NADIR,), terrain_spacing_m=500.0,
                        observations=ObservationSpec(n_gcp=15, n_check=5, n_tie=60, tie_blunder_fraction=0.1))  # fmt: skip
    return simulate_zy3_block(spec, seed=2)


@pytest.fixture(scope="module")
def uav() -> UavBlock:
    return simulate_uav_block(
        UavSpec(plan=FlightPlan(width_m=100.0, length_m=120.0), n_tie=150, gps_jump_fraction=0.1),
        seed=4,
    )


def test_satellite_block_round_trip(sat: SatelliteBlock, tmp_path: Path) -> None:
    write_satellite_block(sat, tmp_path)
    for s in sat.scenes:
        rpc = read_rpc(tmp_path / f"{s.name}_RPC.TXT")
        for f in ("col_num", "col_den", "row_num", "row_den"):
            np.testing.assert_array_equal(getattr(rpc, f), getattr(s.rpc, f))
        assert (rpc.lon_off, rpc.col_scale, rpc.h_scale) == (
            s.rpc.lon_off,
            s.rpc.col_scale,
            s.rpc.h_scale,
        )
    pts = read_points_csv(tmp_path / "points.csv")
    assert pts.ids == tuple(sat.points.ids.tolist())
    ctrl = sat.points.roles != "tie"
    np.testing.assert_array_equal(pts.lon_deg[ctrl], sat.points.surveyed_lon_deg[ctrl])
    np.testing.assert_array_equal(pts.h_m[ctrl], sat.points.surveyed_h_m[ctrl])
    assert np.isnan(pts.lon_deg[~ctrl]).all() and pts.roles[-1] is PointRole.TIE
    header = (tmp_path / "points.csv").read_text().splitlines()[0]
    assert header == "id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m"
    obs = read_observations_csv(tmp_path / "obs.csv")
    assert len(obs) == sat.observations.size
    np.testing.assert_array_equal(obs.col, sat.observations.col_px)
    np.testing.assert_array_equal(obs.sigma_px, sat.observations.sigma_px)
    assert obs.image[0] == sat.image_names[sat.observations.image_index[0]]
    assert read_strips_csv(tmp_path / "strips.csv") == sat.strips
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["seed"] == 2 and len(truth["scenes"]) == len(sat.scenes)
    np.testing.assert_array_equal(truth["observations"]["rpc_bias_col_px"], sat.rpc_bias_col_px)
    np.testing.assert_array_equal(truth["points"]["lon_deg"], sat.points.lon_deg)
    assert sum(truth["observations"]["is_blunder"]) == 6
    assert truth["scenes"][0]["bias_affine_col_px"] == sat.scenes[0].bias_affine_col_px.tolist()


def test_uav_block_files(uav: UavBlock, tmp_path: Path) -> None:
    write_uav_block(uav, tmp_path)
    lines = (tmp_path / "gcp_list.txt").read_text().splitlines()
    crs = utm_crs_for(uav.frame.lon0_deg, uav.frame.lat0_deg)
    assert lines[0] == crs == "EPSG:32632"
    rows = [ln.split() for ln in lines[1:]]
    gcp_obs = uav.points.roles[uav.observations.point_index] == "gcp"
    assert len(rows) == gcp_obs.sum() and all(len(r) == 7 for r in rows)
    xyz = np.array([[float(v) for v in r[:3]] for r in rows])
    geo = transform_points(crs, GEODETIC_3D, xyz)
    j = uav.points.ids.tolist().index(rows[0][6])
    np.testing.assert_allclose(
        geo[0],
        [
            uav.points.surveyed_lon_deg[j],
            uav.points.surveyed_lat_deg[j],
            uav.points.surveyed_h_m[j],
        ],
        rtol=0,
        atol=1e-8,
    )
    k = np.flatnonzero(gcp_obs)[0]
    assert (
        float(rows[0][3]) == uav.observations.col_px[k]
        and rows[0][5] == uav.image_names[uav.observations.image_index[k]]
    )
    chk = (tmp_path / "check_list.txt").read_text().splitlines()
    assert chk[0] == crs and all(r.split()[6].startswith("chk_") for r in chk[1:])
    gps = (tmp_path / "gps.csv").read_text().splitlines()
    assert gps[0] == "image,x,y,z,sigma_h_m,sigma_v_m" and len(gps) == len(uav.cameras) + 1
    name, x, y, z, sh, sv = gps[1].split(",")
    lon, lat, h = uav.frame.geodetic_from_enu(uav.gps_enu[:1])
    assert name == uav.image_names[0] and (float(x), float(y), float(z)) == (lon[0], lat[0], h[0])
    assert float(sh) == uav.spec.gps_sigma_h_m
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["cameras"]["gps_outlier"] == uav.gps_outlier.tolist()
    np.testing.assert_array_equal(truth["cameras"]["centre_enu"], uav.centres_enu)

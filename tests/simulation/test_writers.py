"""Writers: files read back through blockgraph.io (and pyproj) reproduce the block exactly."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.frames.crs import GEODETIC_3D, transform_points
from blockgraph.graphs.observations import PointRole
from blockgraph.io import read_dem, read_rpc
from blockgraph.io.colmap import read_colmap_text
from blockgraph.io.gps_csv import read_gps_csv
from blockgraph.io.odm_gcp import read_odm_gcp_list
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
    if importlib.util.find_spec("rasterio") is not None:  # dem.tif needs the [raster] extra
        dem = read_dem(tmp_path / "dem.tif")
        np.testing.assert_array_equal(dem.heights_m, sat.terrain.dem.heights_m)
        assert (dem.lon0_deg, dem.lat0_deg, dem.dlat_deg) == (
            sat.terrain.dem.lon0_deg,
            sat.terrain.dem.lat0_deg,
            sat.terrain.dem.dlat_deg,
        )
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["seed"] == 2 and len(truth["scenes"]) == len(sat.scenes)
    np.testing.assert_array_equal(truth["observations"]["rpc_bias_col_px"], sat.rpc_bias_col_px)
    np.testing.assert_array_equal(truth["points"]["lon_deg"], sat.points.lon_deg)
    assert sum(truth["observations"]["is_blunder"]) == 6
    assert truth["scenes"][0]["bias_affine_col_px"] == sat.scenes[0].bias_affine_col_px.tolist()


def test_uav_block_files(uav: UavBlock, tmp_path: Path) -> None:
    write_uav_block(uav, tmp_path)
    crs = utm_crs_for(uav.frame.lon0_deg, uav.frame.lat0_deg)
    assert crs == "EPSG:32632"
    assert (tmp_path / "gcp_list.txt").read_text().splitlines()[0] == crs
    pts, obs = uav.points, uav.observations
    for fname, role in (("gcp_list.txt", PointRole.GCP), ("check_list.txt", PointRole.CHECK)):
        g = read_odm_gcp_list(tmp_path / fname)
        assert set(g.roles) == {role}
        is_role = pts.roles[obs.point_index] == role.value
        assert len(g.obs_image) == is_role.sum()
        geo = transform_points(g.crs, GEODETIC_3D, g.xyz_map)
        j = np.array([pts.ids.tolist().index(n) for n in g.names])
        np.testing.assert_allclose(geo[:, 0], pts.surveyed_lon_deg[j], rtol=0, atol=1e-9)
        np.testing.assert_allclose(geo[:, 2], pts.surveyed_h_m[j], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(g.sigma_h_m, pts.sigma_xy_m[j])
        np.testing.assert_array_equal(g.sigma_v_m, pts.sigma_h_m[j])
        k = np.flatnonzero(is_role)
        np.testing.assert_array_equal(np.sort(g.obs_uv_px[:, 0]), np.sort(obs.col_px[k]))
    gps = read_gps_csv(tmp_path / "gps.csv")
    assert gps.images == uav.image_names
    lon, lat, h = uav.frame.geodetic_from_enu(uav.gps_enu)
    np.testing.assert_array_equal(gps.xyz_map, np.column_stack([lon, lat, h]))
    assert (gps.sigma_h_m == uav.spec.gps_sigma_h_m).all() and (
        gps.sigma_v_m == uav.spec.gps_sigma_v_m
    ).all()
    model = read_colmap_text(tmp_path / "colmap")
    assert len(model.images) == len(uav.cameras) and model.images[0].name == uav.image_names[0]
    np.testing.assert_allclose(model.images[3].centre, uav.centres_enu[3], atol=1e-9)
    assert model.cameras[1].intrinsics() == uav.intrinsics
    ii, jj, uv = model.observations()
    tie_obs = pts.roles[obs.point_index] == "tie"
    assert ii.size == tie_obs.sum()
    np.testing.assert_allclose(np.sort(uv[:, 0]), np.sort(obs.col_px[tie_obs]), atol=1e-9)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["cameras"]["gps_outlier"] == uav.gps_outlier.tolist()
    np.testing.assert_array_equal(truth["cameras"]["centre_enu"], uav.centres_enu)

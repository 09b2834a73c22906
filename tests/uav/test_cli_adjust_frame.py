"""End to end: COLMAP model in an arbitrary frame + GPS CSV + ODM GCP/check files -> CLI outputs."""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np
import pytest

from blockgraph.cli.adjust_frame import register
from blockgraph.frames.helmert import Similarity3
from blockgraph.frames.map_crs import map_from_enu
from blockgraph.frames.opk import world_from_cam_from_opk
from blockgraph.io.colmap import colmap_from_parts, read_colmap_text, write_colmap_text
from tests.uav.blocks import add_blunders, make_block, tie_model_parts

UTM = "EPSG:32633"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="command"))
    return ap


def _write_inputs(tmp, truth, block, similarity: Similarity3):
    """COLMAP model of ``block``'s (perturbed) state in a model frame = similarity^-1(ENU)."""
    b = block
    parts = tie_model_parts(
        b, b.world_from_cam_rotation, b.centre_enu, b.points_enu, similarity.inverse()
    )
    write_colmap_text(colmap_from_parts(parts), tmp / "model")
    lonlath = np.column_stack(b.frame.geodetic_from_enu(b.gps_enu))
    with (tmp / "gps.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "x", "y", "z", "sigma_h_m", "sigma_v_m"])
        for name, (lon, lat, h), sh, sv in zip(
            b.image_names, lonlath, b.gps_sigma_h_m, b.gps_sigma_v_m, strict=True
        ):
            w.writerow(
                [name, repr(float(lon)), repr(float(lat)), repr(float(h)), float(sh), float(sv)]
            )
    utm = map_from_enu(b.control_enu[b.control_mask], UTM, b.frame)
    ctrl = np.flatnonzero(b.control_mask)
    row_of = {j: q for q, j in enumerate(ctrl)}
    for fname, mask in (("gcp_list.txt", b.gcp_mask), ("checks.txt", b.check_mask)):
        lines = ["WGS84 UTM 33N"]
        for k in np.flatnonzero(mask[b.obs_point]):
            j = int(b.obs_point[k])
            vals = " ".join(repr(float(v)) for v in (*utm[row_of[j]], *b.obs_uv_px[k]))
            lines.append(f"{vals} {b.image_names[b.obs_image[k]]} {b.point_names[j]}")
        (tmp / fname).write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("blunders", [False, True])
def test_cli_colmap_gps_gcps(tmp_path, blunders):
    truth = make_block(seed=7)
    block = truth.block
    jump = np.zeros(block.n_images, bool)
    if blunders:
        block, _, jump = add_blunders(truth, seed=8)
    sim = Similarity3(
        4.0,
        world_from_cam_from_opk(10.0, -20.0, 70.0)[0] @ np.diag([1.0, -1.0, -1.0]),
        np.array([30.0, -12.0, 5.0]),
    )
    _write_inputs(tmp_path, truth, block, sim)
    out = tmp_path / "out"
    args = _parser().parse_args(
        ["adjust", "frame", "--colmap", str(tmp_path / "model"), "--gps", str(tmp_path / "gps.csv"),
         "--gcps", str(tmp_path / "gcp_list.txt"), "--checks", str(tmp_path / "checks.txt"), "--out", str(out)]
    )  # fmt: skip
    assert args.func(args) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["options"]["image_sigma_px"] == 1.0 and rep["options"]["gcp_sigma_h_m"] == 0.02
    assert rep["options"]["crs"] == "EPSG:32633" and rep["options"]["robust"] == "tukey"
    assert rep["georeferencing"]["helmert"]["from"] == "gps"
    assert rep["georeferencing"]["helmert"]["scale"] == pytest.approx(4.0, rel=0.02)
    c = rep["checkpoints"]
    assert c["count"] == 8 and c["rmse_3d_m"] < 0.15 and c["rmse_px"] < 1.5
    for key in ("rmse_col_px", "rmse_row_px", "rmse_x_m", "rmse_y_m", "rmse_plane_m", "rmse_h_m"):
        assert key in c and key in rep["gcps"]
    for key in ("termination", "iterations", "initial_cost", "final_cost", "outliers", "timing"):
        assert key in rep
    gps_flags = [rep["images"][n].get("gps_outlier", False) for n in block.image_names]
    assert gps_flags == jump.tolist()
    # cameras.csv in UTM matches the true centres.
    rows = list(csv.DictReader((out / "cameras.csv").read_text().splitlines()))
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    np.testing.assert_allclose(xyz, map_from_enu(truth.centres, UTM, block.frame), atol=0.15)
    opk = np.array(
        [[float(r["omega_deg"]), float(r["phi_deg"]), float(r["kappa_deg"])] for r in rows]
    )
    assert np.abs(opk[:, :2]).max() < 5.0  # near-nadir
    # The exported COLMAP model is in UTM and reprojects its own observations.
    m = read_colmap_text(out / "colmap")
    np.testing.assert_allclose(np.array([im.centre for im in m.images]), xyz, atol=1e-6)
    res = list(csv.DictReader((out / "residuals.csv").read_text().splitlines()))
    assert {r["role"] for r in res} == {"tie", "gcp", "check"}
    assert (out / "residuals.png").stat().st_size > 10_000


def test_cli_dem_of_difference_from_adjusted_points(tmp_path):
    """Pre-event DTM = true terrain lowered by 1 m (UTM GeoTIFF): the adjusted tie points gridded
    on it show +1 m of accumulation in every cell they fill."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import Affine

    from blockgraph.frames.map_crs import enu_from_map

    truth = make_block(seed=7)
    block = truth.block
    sim = Similarity3(1.0, np.eye(3), np.zeros(3))
    _write_inputs(tmp_path, truth, block, sim)
    # DTM grid covering the block in UTM.
    utm_pts = map_from_enu(truth.points, UTM, block.frame)
    x0, y0 = np.floor(utm_pts[:, 0].min()) - 5, np.ceil(utm_pts[:, 1].max()) + 5
    cell = 5.0
    cols = int((utm_pts[:, 0].max() + 5 - x0) / cell) + 1
    rows = int((y0 - utm_pts[:, 1].min() + 5) / cell) + 1
    cx = x0 + (np.arange(cols) + 0.5) * cell
    cy = y0 - (np.arange(rows) + 0.5) * cell
    gx, gy = np.meshgrid(cx, cy)
    enu = enu_from_map(
        np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]), UTM, block.frame
    )
    z = (
        5.0 * np.sin(enu[:, 0] / 40.0) * np.cos(enu[:, 1] / 55.0)
    )  # the terrain of tests/uav/blocks.py
    h = map_from_enu(np.column_stack([enu[:, :2], z]), UTM, block.frame)[:, 2]
    with rasterio.open(
        tmp_path / "pre.tif", "w", driver="GTiff", dtype="float64", count=1, width=cols, height=rows,
        crs=UTM, transform=Affine(cell, 0.0, x0, 0.0, -cell, y0), nodata=np.nan,
    ) as ds:  # fmt: skip
        ds.write((h - 1.0).reshape(rows, cols), 1)
    out = tmp_path / "out"
    args = _parser().parse_args(
        ["adjust", "frame", "--colmap", str(tmp_path / "model"), "--gps", str(tmp_path / "gps.csv"),
         "--gcps", str(tmp_path / "gcp_list.txt"), "--pre-dtm", str(tmp_path / "pre.tif"), "--out", str(out)]
    )  # fmt: skip
    assert args.func(args) == 0
    dod = json.loads((out / "report.json").read_text())["dem_of_difference"]
    filled = dod["valid_area_m2"] / cell**2
    assert filled > 100
    # The mean change over the filled cells is +1 m (terrain curvature inside a 5 m cell ~ cm).
    assert dod["net_volume_m3"] / dod["valid_area_m2"] == pytest.approx(1.0, abs=0.05)
    assert dod["loss_volume_m3"] < 0.02 * dod["gain_volume_m3"]
    assert (out / "dod.png").stat().st_size > 5000


@pytest.mark.parametrize("crs", ["EPSG:4978", "EPSG:4979"])
def test_cli_output_crs_ecef_and_geodetic(tmp_path, crs):
    from blockgraph.frames.geodesy import ecef_from_geodetic

    truth = make_block(seed=9)
    block = truth.block
    _write_inputs(tmp_path, truth, block, Similarity3(2.0, np.eye(3), np.array([1.0, 2.0, 3.0])))
    out = tmp_path / "out"
    args = _parser().parse_args(
        ["adjust", "frame", "--colmap", str(tmp_path / "model"), "--gps", str(tmp_path / "gps.csv"),
         "--gcps", str(tmp_path / "gcp_list.txt"), "--crs", crs, "--no-plots", "--out", str(out)]
    )  # fmt: skip
    assert args.func(args) == 0
    rows = list(csv.DictReader((out / "cameras.csv").read_text().splitlines()))
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    lon, lat, h = block.frame.geodetic_from_enu(truth.centres)
    if crs == "EPSG:4978":
        np.testing.assert_allclose(xyz, ecef_from_geodetic(lon, lat, h), atol=0.15)
    else:
        np.testing.assert_allclose(xyz[:, :2], np.column_stack([lon, lat]), atol=2e-6)
        np.testing.assert_allclose(xyz[:, 2], h, atol=0.15)
    assert json.loads((out / "report.json").read_text())["output_crs"] == crs

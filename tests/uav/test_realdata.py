"""Real data (../shared/data): OpenSfM Berlin, orthority NGI aerial frames, ODM COPR kite block."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from blockgraph.analysis.frame_report import frame_accuracy
from blockgraph.cli.adjust_frame import register
from blockgraph.factors.frame import intrinsics_vector, project_points
from blockgraph.frames.crs import transform_points
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.map_crs import enu_from_map, map_axes_from_enu_rotation, map_from_enu
from blockgraph.frames.opk import opk_from_world_from_cam, world_from_cam_from_opk
from blockgraph.graphs.frame_assembly import FrameInputs, assemble_frame_block
from blockgraph.graphs.frame_block import FrameBlock, PointRole, triangulate_points
from blockgraph.io.opensfm import (
    read_opensfm_gcps,
    read_opensfm_reconstruction,
    read_opensfm_tracks,
)
from blockgraph.sensors.frame import FrameIntrinsics
from blockgraph.solvers.frame_adjust import adjust_frame_block, evaluate_block

LO25 = "+proj=tmerc +lat_0=0 +lon_0=25 +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"


def test_opensfm_berlin_against_reference(shared_data):
    d = shared_data / "opensfm_berlin"
    rec = read_opensfm_reconstruction(d / "reconstruction_example.json")
    rec = rec.with_tracks(*read_opensfm_tracks(d / "tracks_example.csv", rec.image_sizes()))
    p = rec.parts
    assert p.image_names == ("01.jpg", "02.jpg", "03.jpg") and p.obs_image.size == 3082
    # Our reading of OpenSfM's conventions reproduces its own reconstruction: median 0.80 px.
    q = np.repeat(intrinsics_vector(p.cameras[0])[None], p.obs_image.size, 0)
    uv, _ = project_points(
        p.world_from_cam_rotation[p.obs_image], p.centre[p.obs_image], p.points_xyz[p.obs_point], q
    )
    ref_err = np.linalg.norm(uv - p.obs_uv_px, axis=1)
    assert np.median(ref_err) < 1.0
    gcps = read_opensfm_gcps(d / "ground_control_points.json", rec.image_sizes())
    assert gcps.names == ("0", "3")  # point "1" has no position
    lon, lat, h = rec.frame.geodetic_from_enu(rec.gps_enu)
    inputs = FrameInputs(
        p,
        rec.frame,
        np.column_stack([lon, lat, h]),
        rec.gps_dop_m,
        2 * rec.gps_dop_m,
        gcps.as_checks().to_control(),
    )
    block, info = assemble_frame_block(inputs)
    assert "helmert" not in info  # an OpenSfM model is already georeferenced
    res = adjust_frame_block(block)
    inl = res.obs_used & ~res.obs_outlier
    rms = float(np.sqrt(np.mean(np.sum(res.obs_residual_px[inl] ** 2, axis=1))))
    ref_rms = float(np.sqrt(np.mean(ref_err[inl[: ref_err.size]] ** 2)))
    assert rms < 1.2 and rms < ref_rms
    assert inl.mean() > 0.9
    # Three nearly collinear GPS fixes of 5 m: centres stay within 2 m of OpenSfM's.
    assert np.linalg.norm(res.centre_enu - block.centre_enu, axis=1).max() < 2.0
    acc = frame_accuracy(res)
    assert acc.checkpoints.count == 2  # GCPs as checks: reported (they disagree with GPS by ~20 m)


def _ngi(shared_data):
    d = shared_data / "orthority_testdata" / "ngi"
    rows = [ln.split() for ln in (d / "camera_pos_ori.txt").read_text().splitlines() if ln.strip()]
    names = [r[0] for r in rows]
    xyz = np.array([[float(v) for v in r[1:4]] for r in rows])
    opk = np.array([[float(v) for v in r[4:7]] for r in rows])
    # 120 mm lens, 0.144 mm pixels after the x12 down-sampling (SOURCE.md), principal point at the centre.
    cam = FrameIntrinsics.ideal(640, 1152, 120.0 / 0.144)
    ll = transform_points(LO25, "EPSG:4979", xyz)
    frame = LocalFrame(float(ll[:, 0].mean()), float(ll[:, 1].mean()), 300.0)
    cen = enu_from_map(xyz, LO25, frame)
    r_map = world_from_cam_from_opk(opk[:, 0], opk[:, 1], opk[:, 2])
    rot = np.array(
        [map_axes_from_enu_rotation(c, LO25, frame).T @ r for c, r in zip(cen, r_map, strict=True)]
    )
    return d, names, cam, frame, cen, rot, opk


@pytest.mark.slow
def test_ngi_aerial_block_recovers_published_eo(shared_data):
    """4 DMC frames: SIFT tie points + GPS-like centre priors (published centres + 2 m noise);
    the orientation is recovered from a 1 degree perturbed start and compared with the published EO."""
    import rasterio

    from blockgraph.features.initialise import match_images
    from blockgraph.features.sift import read_gray

    d, names, cam, frame, cen, rot, opk = _ngi(shared_data)
    grays = [read_gray(d / f"{n}.tif") for n in names]
    tracks, stats = match_images(grays, names, [cam] * 4, None)
    assert tracks.n_tracks > 500
    rng = np.random.default_rng(0)
    import gtsam

    rot0 = np.array(
        [gtsam.Rot3.Expmap(np.deg2rad(rng.normal(0, 1.0, 3))).matrix() @ r for r in rot]
    )
    n, j = 4, tracks.n_tracks
    block = FrameBlock(
        frame=frame, image_names=tuple(names), cameras=(cam,), camera_index=np.zeros(n, np.int64),
        world_from_cam_rotation=rot0, centre_enu=cen + rng.normal(0, 20.0, cen.shape),
        point_names=tuple(f"t{q}" for q in range(j)), point_roles=(PointRole.TIE,) * j, points_enu=np.zeros((j, 3)),
        control_enu=np.full((j, 3), np.nan), control_sigma_h_m=np.full(j, np.nan), control_sigma_v_m=np.full(j, np.nan),
        obs_image=tracks.image, obs_point=tracks.track, obs_uv_px=tracks.uv_px, obs_sigma_px=np.ones(tracks.track.size),
        gps_enu=cen + rng.normal(0, 2.0, cen.shape), gps_sigma_h_m=np.full(n, 2.0), gps_sigma_v_m=np.full(n, 2.0),
    )  # fmt: skip
    # Published EO reprojects the tie points to 0.1 px median: the OPK convention is right.
    pts, _ = triangulate_points(block, rot, cen)
    e = np.linalg.norm(evaluate_block(block, rot, cen, pts, (cam,))[0], axis=1)
    assert np.nanmedian(e) < 0.2
    tri0, _ = triangulate_points(block)
    block = block.with_poses(rot0, block.centre_enu, np.nan_to_num(tri0))
    res = adjust_frame_block(block)
    r_map = np.array(
        [
            map_axes_from_enu_rotation(c, LO25, frame) @ r
            for c, r in zip(res.centre_enu, res.world_from_cam_rotation, strict=True)
        ]
    )
    d_opk = opk_from_world_from_cam(r_map) - opk
    d_opk = (d_opk + 180) % 360 - 180
    # Measured: omega/phi within 0.06 deg, kappa 0.06-0.12 deg (a common block rotation that
    # four 2 m GPS priors 2.6-4.2 km apart cannot fix better).
    assert np.abs(d_opk[:, :2]).max() < 0.1 and np.abs(d_opk).max() < 0.2  # degrees
    assert np.linalg.norm(res.centre_enu - cen, axis=1).max() < 6.0
    good = np.isfinite(res.points_enu).all(axis=1)
    pm = map_from_enu(res.points_enu[good], LO25, frame)
    with rasterio.open(d / "dem.tif") as ds:
        z = np.array([v[0] for v in ds.sample(pm[:, :2])])
    dz = pm[:, 2] - z  # EO and DEM share the EGM2008 datum; the ENU round trip keeps it
    assert abs(np.nanmedian(dz)) < 5.0


@pytest.mark.slow
def test_odm_copr_kap_gcp_only_block(shared_data, tmp_path):
    """6 kite frames, no GPS: SIFT tie points, Helmert from GCPs, gcp04 as check point. The GCPs
    come from a hand-held GPS (metres) with Z = 0: sigmas 3 m / 50 m."""
    d = shared_data / "odm_copr_kap"
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="command"))
    args = ap.parse_args(
        ["adjust", "frame", "--images", str(d / "images"), "--gcps", str(d / "gcp_list.txt"), "--check-names", "gcp04",
         "--gcp-sigma-h", "3", "--gcp-sigma-v", "50", "--no-plots", "--out", str(tmp_path)]
    )  # fmt: skip
    assert args.func(args) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["matching"]["n_registered"] == 6
    assert rep["georeferencing"]["helmert"]["from"] == "gcp"
    assert rep["tie_points"]["rmse_px"] < 1.0
    assert rep["checkpoints"]["count"] == 1 and rep["checkpoints"]["rmse_plane_m"] < 3.0
    # gcp04 and gcp00 share one pixel in IMG_0031 upstream: the robust intersection drops it.
    assert {"image": "IMG_0031.jpg", "point": "gcp04", "kind": "intersection"} in rep["outliers"]
    # The folder is a session, but its datum (4 nearly collinear hand-held GCPs, sigma 50 m
    # vertical, no GPS) is too weak for iSAM2's undamped factorisation (measured: indeterminate
    # near image 0): the session names it, and `blockgraph update` re-solves in batch instead
    from blockgraph.cli.main import main
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.solvers.frame_session import open_frame_session

    with pytest.raises(UnderconstrainedError, match=r"indeterminate near (image|point) '.+'.*re-solve in batch"):  # fmt: skip
        open_frame_session(tmp_path)
    assert main(["update", str(tmp_path), "--gcps", str(d / "gcp_list.txt"), "--no-plots"]) == 0
    up = json.loads((tmp_path / "report.json").read_text())
    assert up["update"]["fallback"]["to"] == "batch" and up["update"]["new_gcps"] == ["gcp04"]
    assert up["gcps"]["count"] == rep["gcps"]["count"] + 1 and up["checkpoints"]["count"] == 0
    assert len(list((tmp_path / "history").glob("*.json"))) == 1
    # the list marks the GCPs in photos the 6-frame block does not hold: left out, and listed
    assert "IMG_0049.jpg" in up["update"]["marks_in_other_images"]


@pytest.mark.slow
def test_opensfm_lund_tie_points_weak_gps(shared_data, tmp_path):
    """29 hand-held photos with ~10 m EXIF GPS: SIFT tie points, GPS Helmert, Tukey adjustment.
    Measured: 29 of 29 images registered at every keypoint shift 0-0.4 px (before review 10, from
    the model's wide-angle points only: 24, 15, 15, 24 at 0, 0.1, 0.25, 0.4 px), tie RMSE 0.68 px,
    GPS plane RMSE 4.8 m, no GPS flagged."""
    d = shared_data / "opensfm_lund"
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="command"))
    args = ap.parse_args(
        ["adjust", "frame", "--images", str(d / "images"), "--gps", "exif", "--gps-sigma-h", "10",
         "--gps-sigma-v", "15", "--no-plots", "--out", str(tmp_path)]
    )  # fmt: skip
    assert args.func(args) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["matching"]["n_registered"] >= 27
    assert rep["georeferencing"]["helmert"]["from"] == "gps"
    assert rep["tie_points"]["rmse_px"] < 1.0
    assert rep["gps"]["rmse_plane_m"] < 10.0
    assert sum(o["kind"] == "image" for o in rep["outliers"]) < 0.1 * rep["n_observations"]

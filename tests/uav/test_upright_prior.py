"""Orientation prior for a Helmert from nearly collinear positions (frame_assembly).

Three street photos with EXIF GPS nearly on a line came out upside down (OpenSfM Berlin, 171 deg
from OpenSfM's solution): the Helmert leaves the rotation about the line to the noise. The prior
(photos upright: image x horizontal, looking down-forward) fixes that angle; a well-spread datum
is untouched.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from numpy.typing import ArrayLike

from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.helmert import Similarity3
from blockgraph.frames.opk import world_from_cam_from_opk
from blockgraph.graphs.frame_assembly import (
    FrameInputs,
    assemble_frame_block,
    collinear_axis,
    robust_helmert,
    upright_rotation_about_line,
)
from blockgraph.sensors.frame import world_from_cam_nadir
from blockgraph.solvers.frame_adjust import adjust_frame_block
from tests.uav.blocks import make_block, tie_model_parts

UP = np.array([0.0, 0.0, 1.0])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) between ``a (N, 3, 3)`` and ``b (N, 3, 3)``."""
    tr = np.einsum("nab,nab->n", a, b)
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


def _about(axis: ArrayLike, angle_deg: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    t = np.radians(angle_deg)
    return np.eye(3) + np.sin(t) * k + (1.0 - np.cos(t)) * (k @ k)


def _street_cameras(n: int, pitch_up_deg: float, seed: int = 0) -> np.ndarray:
    """Upright street photos walking north, looking north (x east, y down), pitched up a little,
    with 1-2 deg of yaw / roll noise."""
    rng = np.random.default_rng(seed)
    base = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # x E, y down, z N
    out = []
    for _ in range(n):
        pitch = _about([1.0, 0.0, 0.0], pitch_up_deg + rng.normal(0, 2.0))  # about east: z up
        yaw = _about(UP, rng.normal(0, 10.0))
        roll = _about(base[:, 2], rng.normal(0, 1.0))
        out.append(yaw @ pitch @ roll @ base)
    return np.array(out)


@pytest.mark.parametrize("start_deg", [180.0, 90.0, -120.0, 15.0])
@pytest.mark.parametrize(
    "kind, axis",
    [
        ("nadir", [0.0, 1.0, 0.0]),  # a UAV strip flown north, image width across track
        ("street", [0.0, 1.0, 0.0]),  # photos walking north, looking north
        ("street", [0.0, 0.8, 0.6]),  # the same with GPS heights rising 37 deg along the line
    ],
)
def test_prior_recovers_upright_cameras_from_any_roll(kind, axis, start_deg):
    rng = np.random.default_rng(3)
    if kind == "nadir":
        truth = np.array([world_from_cam_nadir(0.0, *rng.normal(0, 1.0, 2)) for _ in range(8)])
    else:
        truth = _street_cameras(8, pitch_up_deg=20.0)
    u = np.asarray(axis) / np.linalg.norm(axis)
    rolled = np.einsum("ab,nbc->nac", _about(u, start_deg), truth)
    up = upright_rotation_about_line(rolled, u, np.zeros(3))
    assert up.criterion == "x_horizontal"
    fixed = np.einsum("ab,nbc->nac", up.rotation, rolled)
    err = _angle_deg(fixed, truth)
    assert err.max() < 3.0, err  # the truth's 1-2 deg roll noise
    assert abs(abs(up.angle_rad) - np.radians(abs(start_deg))) < np.radians(3.0)
    assert up.x_tilt_rms_deg_after <= up.x_tilt_rms_deg_before + 1e-9
    assert up.yz_up_after < 0.0
    sim = up.similarity  # a rotation about the line: points on it stay put
    assert np.allclose(sim.apply(np.array([3.0 * u, -7.0 * u])), [3.0 * u, -7.0 * u])


def test_prior_degenerate_lines(caplog):
    # x axes along the line (a nadir strip with the image width along track): "x horizontal"
    # cannot fix the angle; the cameras' mean (y + z) is pointed down.
    truth = np.array([world_from_cam_nadir(90.0) for _ in range(4)])  # x axes point south
    rolled = np.einsum("ab,nbc->nac", _about([0.0, 1.0, 0.0], 150.0), truth)
    up = upright_rotation_about_line(rolled, np.array([0.0, 1.0, 0.0]), np.zeros(3))
    assert up.criterion == "down_forward"
    fixed = np.einsum("ab,nbc->nac", up.rotation, rolled)
    yz = (fixed[:, :, 1] + fixed[:, :, 2]) @ UP / np.sqrt(2.0)
    assert np.allclose(yz, -1.0)  # y and z both 45 deg below the horizon
    assert _angle_deg(fixed, truth).max() == pytest.approx(45.0, abs=0.1)
    # A vertical line: the rotation about it is a heading; left alone.
    up = upright_rotation_about_line(truth, UP, np.zeros(3))
    assert up.criterion == "none" and up.angle_rad == 0.0


def test_collinear_axis_uses_the_weak_datum_test():
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.1, 0.0], [20.0, -0.1, 0.3], [30.0, 0.0, 0.0]])
    axis, spread = collinear_axis(pts, np.full(4, 3.0))
    assert abs(axis[0]) > 0.999 and spread < 0.2
    assert collinear_axis(pts, np.full(4, 0.05)) is None  # spread > 2 sigma: a fine datum
    assert collinear_axis(pts[:2], np.full(2, 3.0)) is None


def _parts_and_gps(truth, model_from_enu: Similarity3, gps_enu: np.ndarray):
    b = truth.block
    parts = tie_model_parts(b, truth.rotations, truth.centres, truth.points, model_from_enu)
    lonlath = np.column_stack(b.frame.geodetic_from_enu(gps_enu))
    return parts, lonlath


def _truth_in(frame: LocalFrame, truth) -> np.ndarray:
    """The true rotations in the assembled block's ENU frame (a few hundred metres away)."""
    f0 = truth.block.frame
    r = frame.enu_from_ecef_rotation @ f0.enu_from_ecef_rotation.T
    return np.einsum("ab,nbc->nac", r, truth.rotations)


MODEL = Similarity3(0.2, world_from_cam_from_opk(30.0, -50.0, 120.0)[0], np.array([4.0, -2.0, 1.0]))


def test_collinear_gps_flipped_model_ends_upright(caplog):
    """A single UAV strip with 3 m GPS: the GPS happens to fit the block turned 180 deg about the
    strip (its lateral noise mirrors the true 0.5 m wobble), so the plain Helmert puts the
    cameras upside down; the prior turns them back and the adjustment keeps them there."""
    truth = make_block(seed=5, n_strips=1, n_per_strip=10, n_points=400, n_gcp=0, n_check=0)
    cen = truth.centres
    _, _, vt = np.linalg.svd(cen - cen.mean(axis=0))
    flip = Similarity3(
        1.0, _about(vt[0], 180.0), cen.mean(axis=0) - _about(vt[0], 180.0) @ cen.mean(axis=0)
    )
    rng = np.random.default_rng(11)
    gps = flip.apply(cen) + rng.normal(0, 0.05, cen.shape)
    parts, lonlath = _parts_and_gps(truth, MODEL.inverse(), gps)
    n = len(parts.image_names)
    inputs = FrameInputs(parts, None, lonlath, np.full(n, 3.0), np.full(n, 5.0))
    # Premise: the Helmert alone is upside down.
    frame = LocalFrame(*lonlath.mean(axis=0))
    tgt = frame.enu_from_geodetic(*lonlath.T)
    h, _, _ = robust_helmert(parts.centre, tgt, np.tile([3.0, 3.0, 5.0], (n, 1)))
    true_rot = _truth_in(frame, truth)
    assert _angle_deg(h.apply_rotation(parts.world_from_cam_rotation), true_rot).min() > 170.0
    with caplog.at_level(logging.WARNING, logger="blockgraph.graphs.frame_assembly"):
        block, info = assemble_frame_block(inputs)
    assert "orientation prior 'horizontal'" in caplog.text and "turned" in caplog.text
    assert _angle_deg(block.world_from_cam_rotation, _truth_in(block.frame, truth)).max() < 2.0
    prior = info["helmert"]["orientation_prior"]
    assert prior["criterion"] == "x_horizontal" and abs(abs(prior["angle_deg"]) - 180.0) < 6.0
    assert prior["yz_up_before"] > 0.5 and prior["yz_up_after"] < -0.5
    assert prior["x_tilt_rms_deg_after"] < 2.0
    # The Helmert keys keep their meaning: the transform applied, and its RMS on the GPS.
    for key in (
        "from",
        "scale",
        "rotation",
        "translation_m",
        "n_points",
        "n_rejected",
        "rms_m",
        "rejected",
    ):
        assert key in info["helmert"]
    used = Similarity3(
        info["helmert"]["scale"],
        np.array(info["helmert"]["rotation"]),
        np.array(info["helmert"]["translation_m"]),
    )
    assert np.allclose(used.apply(parts.centre), block.centre_enu)
    assert info["helmert"]["rms_m"] < 1.0  # the GPS, rotated 180 deg about its line, still fits
    json.dumps(info)  # goes to report.json as is
    res = adjust_frame_block(block)
    assert _angle_deg(res.world_from_cam_rotation, _truth_in(block.frame, truth)).max() < 2.0


def test_well_spread_gps_leaves_the_helmert_alone():
    truth = make_block(seed=6, n_gcp=0, n_check=0)  # 4 strips: GPS well spread
    rng = np.random.default_rng(2)
    gps = truth.centres + rng.normal(0, 1.0, truth.centres.shape)
    parts, lonlath = _parts_and_gps(truth, MODEL.inverse(), gps)
    n = len(parts.image_names)
    block, info = assemble_frame_block(
        FrameInputs(parts, None, lonlath, np.full(n, 3.0), np.full(n, 5.0))
    )
    assert info["helmert"]["orientation_prior"] is None
    tgt = block.frame.enu_from_geodetic(*lonlath.T)
    h, _, rms = robust_helmert(parts.centre, tgt, np.tile([3.0, 3.0, 5.0], (n, 1)))
    assert np.array_equal(
        block.world_from_cam_rotation, h.apply_rotation(parts.world_from_cam_rotation)
    )
    assert np.array_equal(block.centre_enu, h.apply(parts.centre))
    assert info["helmert"]["rms_m"] == rms


@pytest.fixture(scope="module")
def berlin_images(shared_data):
    from blockgraph.features.initialise import parts_from_images
    from blockgraph.io.opensfm import read_opensfm_reconstruction

    d = shared_data / "opensfm_berlin"
    parts, gps_lonlath, _ = parts_from_images(d / "images")
    rec = read_opensfm_reconstruction(d / "reconstruction_example.json")
    ref = dict(zip(rec.parts.image_names, rec.parts.world_from_cam_rotation, strict=True))
    return parts, gps_lonlath, ref


def _berlin_errors(parts, gps_lonlath, ref):
    n = len(parts.image_names)
    block, info = assemble_frame_block(
        FrameInputs(parts, None, gps_lonlath, np.full(n, np.nan), np.full(n, np.nan))
    )
    res = adjust_frame_block(block)
    # The reference's ENU frame has the same origin lon/lat (its height differs): same axes.
    ref_rot = np.array([ref[nm] for nm in block.image_names])
    return _angle_deg(res.world_from_cam_rotation, ref_rot), res, ref_rot, info


@pytest.mark.slow
def test_berlin_exif_gps_cameras_upright(berlin_images):
    """``adjust frame --images berlin --gps exif``: 3 EXIF GPS fixes nearly on a line (spread 2.1 m
    across it, sigma 3 m). Measured: the Helmert alone put the cameras 164 deg from OpenSfM's
    solution and the adjustment ended 171 deg away (image up pointing down); with the prior the
    adjusted cameras are 31.5-32.3 deg away, image up pointing up. The rest is the EXIF altitudes
    (27, 30, 39 m for photos taken at one street level) tilting the GPS line 34 deg, which the
    rotation about the line cannot undo; with their mean height for all three it is 8.6-8.8 deg,
    as close as the adjustment of OpenSfM's own model with these GPS (7.2 deg)."""
    parts, gps_lonlath, ref = berlin_images
    err, res, ref_rot, info = _berlin_errors(parts, gps_lonlath, ref)
    prior = info["helmert"]["orientation_prior"]
    assert prior is not None and prior["criterion"] == "x_horizontal"
    assert prior["yz_up_after"] < prior["yz_up_before"]
    assert err.max() < 40.0, err
    image_up = -res.world_from_cam_rotation[:, :, 1] @ UP
    assert (image_up > 0.3).all(), image_up  # reference 0.86-0.95; was -0.93 to -0.99
    flat = gps_lonlath.copy()
    flat[:, 2] = flat[:, 2].mean()
    err_flat, *_ = _berlin_errors(parts, flat, ref)
    assert err_flat.max() < 12.0, err_flat


@pytest.mark.slow
def test_copr_kite_block_on_collinear_gcps_is_level(shared_data):
    """6 kite frames georeferenced from 3 hand-held GCPs (sigma 3 m, Z = 0 with sigma 50 m) that are
    nearly collinear (1.8 m across the line): the plain Helmert left the block turned 46 deg about
    it — the beach's tie points tilted 51 deg, the near-nadir cameras 46 deg off nadir — with the
    same costs and check residual. The prior levels it: measured tie-point plane tilt 2.3 deg,
    camera z·up -0.97 to -0.99, check point gcp04 1.35 m in plane (1.33 m without the prior)."""
    from blockgraph.features.initialise import parts_from_images
    from blockgraph.graphs.frame_assembly import FrameDefaults
    from blockgraph.io.odm_gcp import read_odm_gcp_list

    d = shared_data / "odm_copr_kap"
    parts, gps_lonlath, _ = parts_from_images(d / "images")
    gcps = read_odm_gcp_list(d / "gcp_list.txt").with_checks({"gcp04"})
    n = len(parts.image_names)
    inputs = FrameInputs(
        parts, None, gps_lonlath, np.full(n, np.nan), np.full(n, np.nan), gcps.to_control()
    )
    block, info = assemble_frame_block(inputs, FrameDefaults(gcp_sigma_h_m=3.0, gcp_sigma_v_m=50.0))
    prior = info["helmert"]["orientation_prior"]
    assert info["helmert"]["from"] == "gcp" and prior["criterion"] == "x_horizontal"
    res = adjust_frame_block(block)
    tie = block.tie_mask & np.isfinite(res.points_enu).all(axis=1)
    pts = res.points_enu[tie]
    dist = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    pts = pts[dist < np.percentile(dist, 90)]
    normal = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][2]
    assert np.degrees(np.arccos(abs(normal[2]))) < 6.0  # was 51 deg
    assert (
        res.world_from_cam_rotation[:, :, 2] @ UP < -0.9
    ).all()  # near nadir; was -0.63 to -0.75

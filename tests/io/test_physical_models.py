"""Rigorous models read from real vendor files, checked against independent references.

* Pleiades DIMAP v1: against the file's own Global_RFM (evaluated with rpcm) and CNES's
  localisation grid of the same physical model;
* WorldView-1 (DG XML): against the RPB in the same file (rpcm);
* usgscsm ISDs (Mars CTX, LRO NAC): no independent reference is installable here; checked for
  self-consistency and plausibility (footprint, GSD), see docs/pushbroom.md.

Measured figures are recorded in docs/pushbroom.md; the bounds below are the issue's (median) plus
a stated bound on the max a little above what was measured.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import UnsupportedFormatError
from blockgraph.frames.geodesy import ecef_from_geodetic
from blockgraph.io.physical import (
    DimapAttitudeSource,
    read_dg_physical,
    read_dimap_physical,
    read_physical_model,
    read_usgscsm_isd,
)
from tests.io.physical_refs import compare_with_cnes_grid, compare_with_rpc, dimap_v1_global_rfm
from tests.sensors.contract import check_sensor_contract

PLEIADES = ["PHRDIMAP_P1BP--2018122638935449CP.XML", "PHRDIMAP_P1BP--2017030824934340CP.XML"]
WORLDVIEW = ["rpc_WV1.xml", "rpc_WV3.xml"]
ISDS = ["ctxLineScan.json", "toughLroNacLineScan.json"]


def _pleiades(shared_data: Path, name: str) -> Path:
    return shared_data / "pleiades_shareloc" / "physical_model" / name


@pytest.mark.parametrize("name", PLEIADES)
def test_pleiades_physical_model_matches_its_own_rfm(shared_data: Path, name: str) -> None:
    path = _pleiades(shared_data, name)
    model = read_dimap_physical(path)
    rfm = dimap_v1_global_rfm(path)
    r = compare_with_rpc(model, rfm, rfm.alt_offset - rfm.alt_scale, rfm.alt_offset + rfm.alt_scale)
    # Issue bound: median <= 0.3 px / 0.5 m. Measured: <= 0.005 px median, <= 0.011 px max.
    assert r["px_median"] <= 0.3 and r["m_median"] <= 0.5, r
    assert r["px_max"] <= 0.05 and r["m_max"] <= 0.05, r


def test_pleiades_physical_model_matches_the_cnes_grid(shared_data: Path) -> None:
    folder = shared_data / "pleiades_shareloc" / "physical_model"
    model = read_dimap_physical(folder / PLEIADES[0])
    r = compare_with_cnes_grid(model, folder / "GRID_P1BP--2018122638935449CP.tif")
    assert r["nodes"] == 65 * 65 * 9
    # Measured: 0.0002 m median and max, 0.0004 px: the grid is this model.
    assert r["px_median"] <= 0.3 and r["m_median"] <= 0.5, r
    assert r["px_max"] <= 0.01 and r["m_max"] <= 0.01, r


def test_pleiades_sampled_attitudes_differ_from_the_product_model(shared_data: Path) -> None:
    # The Corrected_Attitudes samples (slerp) are not what CNES's grid/RFM use: ~1 px median,
    # up to ~4.5 px, because the product's attitude is a cubic fit through them.
    folder = shared_data / "pleiades_shareloc" / "physical_model"
    model = read_dimap_physical(folder / PLEIADES[0], DimapAttitudeSource.CORRECTED_ATTITUDES)
    r = compare_with_cnes_grid(model, folder / "GRID_P1BP--2018122638935449CP.tif")
    assert 0.3 < r["px_median"] < 2.0 and r["px_max"] < 6.0, r


@pytest.mark.parametrize("name", WORLDVIEW)
def test_worldview_rigorous_model_matches_its_rpc(shared_data: Path, name: str) -> None:
    import rpcm

    path = shared_data / "rpc_samples_rpcm" / name
    model = read_dg_physical(path)
    rpc = rpcm.rpc_from_rpc_file(str(path))
    r = compare_with_rpc(model, rpc, rpc.alt_offset - rpc.alt_scale, rpc.alt_offset + rpc.alt_scale)
    # Measured: WV1 0.13 px median / 0.51 max; "WV3" (a WV01 Stereo1B) 0.24 / 0.30.
    assert r["px_median"] <= 0.3, r
    assert r["px_max"] <= 0.75, r


def test_worldview_needs_aberration_and_refraction(shared_data: Path) -> None:
    import rpcm

    path = shared_data / "rpc_samples_rpcm" / WORLDVIEW[0]
    rpc = rpcm.rpc_from_rpc_file(str(path))
    h = (rpc.alt_offset - rpc.alt_scale, rpc.alt_offset + rpc.alt_scale)
    plain = compare_with_rpc(
        read_dg_physical(path, velocity_aberration=False, atmospheric_refraction=False),
        rpc,
        *h,
        n=500,
    )
    no_refr = compare_with_rpc(read_dg_physical(path, atmospheric_refraction=False), rpc, *h, n=500)
    # v/c ~ 2.5e-5 rad is ~25 px at 0.55 m GSD; refraction at 23 deg off nadir ~2 px.
    assert plain["px_median"] > 15.0 and 1.0 < no_refr["px_median"] < 4.0, (plain, no_refr)


def _all_real_paths(shared_data: Path) -> list[Path]:
    return (
        [_pleiades(shared_data, n) for n in PLEIADES]
        + [shared_data / "rpc_samples_rpcm" / n for n in WORLDVIEW]
        + [shared_data / "usgscsm_linescan_isd" / n for n in ISDS]
    )


def test_every_real_model_round_trips(shared_data: Path) -> None:
    rng = np.random.default_rng(11)
    for path in _all_real_paths(shared_data):
        model = read_physical_model(path)
        check_sensor_contract(model, rng, tol_px=1e-6)
        # Also far from the centre: image corners at the height extremes.
        e = model.extent()
        col = np.array([0.0, model.n_cols - 1.0, 0.0, model.n_cols - 1.0])
        row = np.array([0.0, 0.0, model.n_rows - 1.0, model.n_rows - 1.0])
        for h in (e.h_min_m, e.h_max_m):
            lon, lat = model.ground_from_image(col, row, np.full(4, h))
            c, r = model.image_from_ground(lon, lat, np.full(4, h))
            assert np.hypot(c - col, r - row).max() < 1e-6, path.name


def test_dispatcher_recognises_each_format(shared_data: Path) -> None:
    a = read_physical_model(_pleiades(shared_data, PLEIADES[0]))
    b = read_physical_model(shared_data / "rpc_samples_rpcm" / WORLDVIEW[0])
    c = read_physical_model(shared_data / "usgscsm_linescan_isd" / ISDS[0])
    assert (a.n_cols, a.n_rows) == (40000, 38248) and not a.velocity_aberration
    assert (
        (b.n_cols, b.n_rows) == (35180, 26828)
        and b.velocity_aberration
        and b.atmospheric_refraction
    )
    assert (c.n_cols, c.n_rows) == (5000, 11264) and c.ellipsoid.a_m == 3396190.0
    with pytest.raises(UnsupportedFormatError):
        read_physical_model(shared_data / "rpc_samples_rpcm" / "rpc_WV2.xml")  # RPB only
    with pytest.raises(UnsupportedFormatError):
        read_physical_model(shared_data / "rpc_samples_rpcm" / "JAX_068_001_RGB.json")


def test_usgscsm_isds_are_plausible(shared_data: Path) -> None:
    ctx = read_usgscsm_isd(shared_data / "usgscsm_linescan_isd" / ISDS[0])
    assert ctx.ellipsoid.b_m == 3376200.0
    # The CTX image covers Jezero crater (18.4 N, 77.5 E): it must project inside the image.
    c, r = ctx.image_from_ground([77.45], [18.40], [-2500.0])
    assert 0 <= c[0] < ctx.n_cols and 0 <= r[0] < ctx.n_rows
    # ~6 m CTX pixels.
    p = ctx.ground_from_image_ecef([2500.0, 2501.0, 2500.0], [5632.0, 5632.0, 5633.0], [0.0] * 3)
    assert 5.0 < np.linalg.norm(p[1] - p[0]) < 7.5 and 5.0 < np.linalg.norm(p[2] - p[0]) < 7.5
    nac = read_usgscsm_isd(shared_data / "usgscsm_linescan_isd" / ISDS[1])
    assert nac.ellipsoid.a_m == nac.ellipsoid.b_m == 1737400.0
    lon, lat = nac.ground_from_image([1266.0], [4096.0], [0.0])
    assert lat[0] < -86.0  # a south-polar strip
    s = nac.camera_position_ecef([4096.0])[0]
    d = nac.look_vectors_ecef([1266.0], [4096.0])[0]
    assert np.degrees(np.arccos(np.dot(d, -s / np.linalg.norm(s)))) < 3.0  # near-nadir NAC
    # The ray hits the Moon from the spacecraft's side.
    g = ecef_from_geodetic(lon, lat, 0.0, nac.ellipsoid)[0]
    assert np.dot(g - s, d) > 0


def _usgscsm_const_velocity_isd() -> dict:
    """usgscsm's ``constVelocityLineScan`` test ISD, rebuilt from its parameters (16 x 16 px,
    a 10 m sphere seen from 1 km, 20 m/s), with the tables one step longer at both ends so that
    line 0 is covered without extrapolation."""
    times = [999.0 + 0.2 * k for k in range(11)]
    n = len(times)
    body_q = [0.0, -0.707106781186547, 0.0, 0.707106781186547]
    return {
        "name_model": "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL",
        "center_ephemeris_time": 1000.0,
        "starting_ephemeris_time": 999.2,
        "line_scan_rate": [[0.5, -0.85, 0.1]],
        "detector_sample_summing": 1,
        "detector_line_summing": 1,
        "focal2pixel_lines": [0.0, -10.0, 0.0],
        "focal2pixel_samples": [0.0, 0.0, 10.0],
        "focal_length_model": {"focal_length": 50},
        "image_lines": 16,
        "image_samples": 16,
        "detector_center": {"line": 0.5, "sample": 8.0},
        "starting_detector_line": 1,
        "starting_detector_sample": 0,
        "interpolation_method": "lagrange",
        "optical_distortion": {"radial": {"coefficients": [0.0, 0.0, 0.0]}},
        "radii": {"semimajor": 0.01, "semiminor": 0.01, "unit": "km"},
        "reference_height": {"maxheight": 1, "minheight": -1, "unit": "m"},
        "instrument_position": {
            "ephemeris_times": times,
            "positions": [[0.02 * (t - 1000.0), 0.0, -1.0] for t in times],
            "velocities": [[0.02, 0.0, 0.0]] * n,
            "reference_frame": 1,
        },
        "instrument_pointing": {
            "ephemeris_times": times,
            "quaternions": [[0.0, 0.0, 0.0, 1.0]] * n,
            "constant_rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1],
        },
        "body_rotation": {"ephemeris_times": times, "quaternions": [body_q] * n},
    }


def test_usgscsm_conventions_reproduce_usgscsm_unit_tests(tmp_path: Path) -> None:
    import json

    path = tmp_path / "constVelocityLineScan.json"
    path.write_text(json.dumps(_usgscsm_const_velocity_isd()))
    m = read_usgscsm_isd(path)
    # usgscsm LineScanCameraTests "Center": CSM (line 8, sample 8) at height 0.
    p = m.ground_from_image_ecef([7.5], [7.5], [0.0])[0]
    assert np.allclose(p, [9.999995, 0.0, 0.00999999500], atol=1e-9), p
    # "OffBody": CSM (line 0, sample 4) misses the body; usgscsm returns the ray's closest
    # approach to the body centre.
    s = m.camera_position_ecef([-0.5])[0]
    d = m.look_vectors_ecef([3.5], [-0.5])[0]
    closest = s - np.dot(s, d) * d
    assert np.allclose(closest, [0.04799688020, -7.99961602495, 16.00004799688], atol=1e-8), closest


@pytest.mark.parametrize("name", [PLEIADES[0], WORLDVIEW[0]])
def test_attitude_perturbation_is_recovered_on_real_models(shared_data: Path, name: str) -> None:
    # Issue 4's real-data scenario in miniature: GCPs imaged by a perturbed model, recovered by
    # Gauss-Newton on the correction parameters with the model's own correction Jacobian.
    path = (
        _pleiades(shared_data, name)
        if name in PLEIADES
        else shared_data / "rpc_samples_rpcm" / name
    )
    model = read_physical_model(path)
    truth = model.identity_correction(attitude_order=1).with_vector(
        np.r_[3e-6, -5e-6, 2e-5, 1e-6, 2e-6, -4e-6, 0, 0, 0, 0]
    )
    rng = np.random.default_rng(13)
    col = rng.uniform(0, model.n_cols, 30)
    row = rng.uniform(0, model.n_rows, 30)
    h = rng.uniform(0.0, 500.0, 30)
    gcp = model.with_correction(truth).ground_from_image_ecef(col, row, h)
    est = model.identity_correction(attitude_order=1)
    free = slice(0, 6)  # attitude offsets and drifts; no position terms (along-track ~ pitch)
    for _ in range(4):
        m = model.with_correction(est)
        c, r = m.image_from_ecef(gcp)
        res = np.concatenate([col - c, row - r])
        jac = m.jacobian_image_from_correction(gcp, c, r)[:, :, free]
        a = np.concatenate([jac[:, 0, :], jac[:, 1, :]])
        step = np.linalg.lstsq(a, res, rcond=None)[0]
        v = est.to_vector()
        v[free] += step
        est = est.with_vector(v)
    assert np.abs(est.to_vector()[free] - truth.to_vector()[free]).max() < 1e-9
    c, r = model.with_correction(est).image_from_ecef(gcp)
    assert np.hypot(c - col, r - row).max() < 1e-4

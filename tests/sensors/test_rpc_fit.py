"""RPC fitting: exact self-reproduction, fits to rigorous models, check grid, invalid input."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.io import read_physical_model
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.frame import FrameCamera, FrameIntrinsics, world_from_cam_nadir
from blockgraph.sensors.pushbroom import synthetic
from blockgraph.sensors.rpc.fit import fit_grid, fit_rpc, fit_rpc_to_correspondences
from tests.sensors.rpc_factory import synthetic_rpc


def random_ground_in(model, n: int, rng: np.random.Generator):
    e = model.extent()
    col = rng.uniform(e.col_min, e.col_max, n)
    row = rng.uniform(e.row_min, e.row_max, n)
    h = rng.uniform(e.h_min_m, e.h_max_m, n)
    lon, lat = model.ground_from_image(col, row, h)
    return lon, lat, h


@pytest.mark.parametrize("curvature", [1e-4, 1e-3, 3e-3])
def test_fit_to_rpc_reproduces_it(curvature: float) -> None:
    rng = np.random.default_rng(7)
    src = synthetic_rpc(rng, curvature=curvature)
    res = fit_rpc(src)
    assert res.fit_max_px <= 1e-6 and res.check_max_px <= 1e-6
    # Independent random points anywhere in the 3-D domain, not only on the grids.
    lon, lat, h = random_ground_in(src, 5000, rng)
    c0, r0 = src.image_from_ground(lon, lat, h)
    c1, r1 = res.rpc.image_from_ground(lon, lat, h)
    assert np.hypot(c1 - c0, r1 - r0).max() <= 1e-6
    assert res.rpc.name == src.name


def test_fit_to_pinhole_camera_is_sub_centipixel() -> None:
    # A distortion-free camera is a projective map in ENU; a cubic RPC in lon/lat/h fits it closely.
    frame = LocalFrame(8.5, 47.3, 400.0)
    cam = FrameCamera(
        "pinhole", FrameIntrinsics.ideal(4000, 3000, 8000.0), frame,
        world_from_cam_nadir(30.0, 3.0, -2.0), np.array([0.0, 0.0, 1500.0]), h_min_m=300.0, h_max_m=500.0,
    )  # fmt: skip
    res = fit_rpc(cam)
    assert res.check_rms_px < 0.01 and res.fit_rms_px < 0.01


def test_check_grid_is_offset_from_fit_grid() -> None:
    src = synthetic_rpc(np.random.default_rng(1))
    e = src.extent()
    heights = np.linspace(e.h_min_m, e.h_max_m, 5)
    g = fit_grid(src, e, 7, 6, heights)
    c = fit_grid(src, e, 7, 6, 0.5 * (heights[1:] + heights[:-1]), offset_half_step=True)
    assert g.size == 7 * 6 * 5 and c.size == 6 * 5 * 4
    assert (
        not np.isin(c.col, g.col).any()
        and not np.isin(c.row, g.row).any()
        and not np.isin(c.h_m, g.h_m).any()
    )
    res = fit_rpc(src, n_xy=(7, 6), n_h=5)
    assert res.n_fit_points == g.size and res.n_check_points == c.size


def test_regularisation_keeps_sparse_fit_stable() -> None:
    # 5x5x4 = 100 points for 39 unknowns per axis: heavy regularisation still fits a smooth model.
    src = synthetic_rpc(np.random.default_rng(2), curvature=1e-4)
    res = fit_rpc(src, n_xy=5, n_h=4, regularisation=1e-8)
    assert res.check_rms_px < 0.05
    assert np.abs(res.rpc.col_den[1:]).max() < 0.1


def test_fit_to_correspondences_uses_given_extent() -> None:
    src = synthetic_rpc(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    lon, lat, h = random_ground_in(src, 2000, rng)
    col, row = src.image_from_ground(lon, lat, h)
    ext = src.extent()
    rpc, iters, lam = fit_rpc_to_correspondences(
        lon, lat, h, col, row, image_extent=ext, name="refit"
    )
    assert rpc.col_off == pytest.approx(src.col_off) and rpc.row_scale == pytest.approx(
        src.row_scale
    )
    c2, r2 = rpc.image_from_ground(lon, lat, h)
    assert np.hypot(c2 - col, r2 - row).max() < 1e-6 and iters >= 1 and lam == 1e-14


def test_invalid_input() -> None:
    src = synthetic_rpc(np.random.default_rng(5))
    with pytest.raises(InvalidInputError):
        fit_rpc(src, n_xy=2)
    with pytest.raises(InvalidInputError):
        fit_rpc(src, n_h=3)
    with pytest.raises(InvalidInputError):
        fit_rpc(src, regularisation=-1.0)
    flat = ImageExtent(0, 100, 0, 100, 50.0, 50.0)
    with pytest.raises(InvalidInputError):
        fit_rpc(src, extent=flat)
    with pytest.raises(InvalidInputError):
        fit_rpc_to_correspondences(
            np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(10)
        )
    x = np.linspace(0, 1, 100)
    with pytest.raises(InvalidInputError, match="height"):
        fit_rpc_to_correspondences(x, x[::-1], np.zeros(100), x, x)


@pytest.mark.parametrize("view_pitch_deg", [0.0, 22.0, -22.0])
def test_fit_to_synthetic_pushbroom_is_below_a_centipixel(view_pitch_deg: float) -> None:
    orbit = synthetic.CircularOrbit.over(110.0, 35.0, 505e3, 97.4)
    model = synthetic.synthetic_pushbroom(
        orbit, lon_deg=110.0, lat_deg=35.0, h_m=800.0, n_cols=24000, n_rows=12000,
        gsd_m=2.1 if view_pitch_deg == 0 else 3.5, view_pitch_deg=view_pitch_deg, name="zy3",
    )  # fmt: skip
    e = model.extent()
    res = fit_rpc(
        model, extent=ImageExtent(e.col_min, e.col_max, e.row_min, e.row_max, -200.0, 2500.0)
    )
    assert res.fit_rms_px <= 0.01 and res.check_rms_px <= 0.01
    assert res.check_max_px <= 0.01  # measured ~3e-7 px
    # Random points anywhere in the 3-D domain agree too.
    rng = np.random.default_rng(8)
    col, row, h = (
        rng.uniform(0, 23999, 3000),
        rng.uniform(0, 11999, 3000),
        rng.uniform(-200.0, 2500.0, 3000),
    )
    lon, lat = model.ground_from_image(col, row, h)
    c, r = res.rpc.image_from_ground(lon, lat, h)
    assert np.hypot(c - col, r - row).max() <= 0.01


def test_fit_to_kompsat_like_scene_full_height_range() -> None:
    model = synthetic.kompsat3a_like_scene(127.0, 37.5, view_roll_deg=10.0)
    res = fit_rpc(model)  # the model's own height range, -500 .. 9000 m
    assert res.check_rms_px <= 0.01 and res.check_max_px <= 0.01


PLEIADES = ("PHRDIMAP_P1BP--2017030824934340CP.XML", "PHRDIMAP_P1BP--2018122638935449CP.XML")


@pytest.mark.parametrize("fname", PLEIADES)
def test_fit_to_real_pleiades_physical_model(shared_data, fname: str) -> None:
    model = read_physical_model(shared_data / "pleiades_shareloc" / "physical_model" / fname)
    e = model.extent()
    for h_min, h_max in ((-500.0, 9000.0), (0.0, 2000.0)):
        res = fit_rpc(
            model, extent=ImageExtent(e.col_min, e.col_max, e.row_min, e.row_max, h_min, h_max)
        )
        # Measured: 2e-5 .. 3e-4 px RMS, max <= 2e-3 px.
        assert res.fit_rms_px <= 0.01 and res.check_rms_px <= 0.01
        assert res.check_max_px <= 0.01


def test_fit_to_jittered_pushbroom_damps_the_denominator() -> None:
    # Attitude jitter (1 µrad ≈ 0.24 px at 2.1 m from 505 km) is not rational-cubic: a free
    # denominator would grow poles; the fit raises the regularisation and stays at the jitter level.
    orbit = synthetic.CircularOrbit.over(110.0, 35.0, 505e3, 97.4)
    jitter = synthetic.AttitudeJitter.random(np.random.default_rng(1), amplitude_rad=1e-6)
    model = synthetic.synthetic_pushbroom(
        orbit, lon_deg=110.0, lat_deg=35.0, h_m=800.0, n_cols=24000, n_rows=12000, gsd_m=2.1, jitter=jitter,
    )  # fmt: skip
    e = model.extent()
    res = fit_rpc(
        model,
        extent=ImageExtent(e.col_min, e.col_max, e.row_min, e.row_max, 0.0, 2000.0),
        n_xy=11,
        n_h=5,
    )
    assert res.regularisation > 1e-14
    assert res.check_rms_px < 0.5 and res.check_max_px < 1.0  # measured 0.23 / 0.33 px
    assert np.abs(res.rpc.col_den[1:]).max() < 0.1 and np.abs(res.rpc.row_den[1:]).max() < 0.1

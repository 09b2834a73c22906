"""Image-space corrections of RPCs and their write-back into RPC00B coefficients."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.sensors.rpc.correction import CorrectedRpc, rpc_with_image_affine, write_back
from tests.sensors.contract import check_sensor_contract
from tests.sensors.rpc_factory import synthetic_rpc

AFFINE = np.array([[12.5, 3e-4, -2e-4], [-7.25, 1.5e-4, 4e-4]])


def _ground(model, rng, n=500):
    return (
        model.lon_off + model.lon_scale * rng.uniform(-1, 1, n),
        model.lat_off + model.lat_scale * rng.uniform(-1, 1, n),
        model.h_off + model.h_scale * rng.uniform(-1, 1, n),
    )


def test_shift_and_self_drift_are_exact_for_any_denominators() -> None:
    rng = np.random.default_rng(1)
    rpc = synthetic_rpc(rng)
    aff = np.array([[3.0, 2e-4, 0.0], [-1.5, 0.0, -3e-4]])
    wb = write_back(CorrectedRpc.from_affine(rpc, aff))
    assert wb.exact and wb.max_error_px < 1e-8


def test_full_affine_is_exact_with_a_shared_denominator() -> None:
    rng = np.random.default_rng(2)
    rpc = synthetic_rpc(rng)
    rpc = rpc.replace(row_den=rpc.col_den)
    assert rpc_with_image_affine(rpc, AFFINE) is not None
    model = CorrectedRpc.from_affine(rpc, AFFINE)
    wb = write_back(model)
    assert wb.exact and wb.max_error_px < 1e-8
    lon, lat, h = _ground(rpc, rng)
    c1, r1 = model.image_from_ground(lon, lat, h)
    c2, r2 = wb.rpc.image_from_ground(lon, lat, h)
    assert np.max(np.hypot(c2 - c1, r2 - r1)) < 1e-8


def test_affine_with_different_denominators_is_refitted_within_a_hundredth_of_a_pixel() -> None:
    rng = np.random.default_rng(3)
    rpc = synthetic_rpc(rng)
    assert rpc_with_image_affine(rpc, AFFINE) is None
    wb = write_back(CorrectedRpc.from_affine(rpc, AFFINE))
    assert not wb.exact
    assert wb.max_error_px <= 0.01


def test_nonlinear_bias_is_refitted_and_corrected_model_passes_the_contract() -> None:
    rng = np.random.default_rng(4)
    rpc = synthetic_rpc(rng)
    s = rpc.col_scale

    def poly2(col, row):
        u, v = (col - rpc.col_off) / s, (row - rpc.row_off) / s
        return 4.0 + 1.5 * u * v + 0.8 * u * u, -2.0 + 0.5 * v * v

    model = CorrectedRpc(rpc, poly2)
    check_sensor_contract(model, rng)
    wb = write_back(model)
    assert not wb.exact and wb.max_error_px <= 0.01


@pytest.mark.parametrize("singular", [np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 0.0]])])
def test_degenerate_affine_is_not_written_exactly(singular) -> None:
    rpc = synthetic_rpc(np.random.default_rng(5))
    assert rpc_with_image_affine(rpc, singular) is None

"""The shared contract every SensorModel passes (round trip, N=1 vs N, invalid input).

Call :func:`check_sensor_contract` from a model's own test module.
"""

from __future__ import annotations

import numpy as np

from blockgraph.sensors.base import SensorModel


def sample_image_points(model: SensorModel, n: int, rng: np.random.Generator, margin: float = 0.05):
    e = model.extent()
    col = rng.uniform(e.col_min + margin * e.width_px, e.col_max - margin * e.width_px, n)
    row = rng.uniform(e.row_min + margin * e.height_px, e.row_max - margin * e.height_px, n)
    h = rng.uniform(e.h_min_m, e.h_max_m, n)
    return col, row, h


def check_sensor_contract(
    model: SensorModel, rng: np.random.Generator, *, tol_px: float = 1e-6
) -> None:
    assert isinstance(model, SensorModel)
    col, row, h = sample_image_points(model, 1000, rng)
    lon, lat = model.ground_from_image(col, row, h)
    assert lon.shape == (1000,) and lat.shape == (1000,)
    assert np.isfinite(lon).all() and np.isfinite(lat).all()
    col2, row2 = model.image_from_ground(lon, lat, h)
    err = np.hypot(col2 - col, row2 - row)
    assert err.max() < tol_px, f"round trip error {err.max():.3g} px"
    # N=1 gives the same as the vectorised call.
    c1, r1 = model.image_from_ground(lon[:1], lat[:1], h[:1])
    assert c1.shape == (1,)
    assert abs(c1[0] - col2[0]) < 1e-9 and abs(r1[0] - row2[0]) < 1e-9
    lo1, la1 = model.ground_from_image(col[3], row[3], h[3])
    assert abs(lo1[0] - lon[3]) < 1e-12 and abs(la1[0] - lat[3]) < 1e-12
    # Non-finite input gives NaN output (masked), never an exception.
    c_bad, r_bad = model.image_from_ground(
        np.array([np.nan, lon[0]]), np.array([lat[0], lat[0]]), np.array([h[0], h[0]])
    )
    assert np.isnan(c_bad[0]) and np.isnan(r_bad[0])
    assert abs(c_bad[1] - col2[0]) < 1e-9

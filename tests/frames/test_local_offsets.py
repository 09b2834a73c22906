"""LocalFrame.local_offsets_enu: offsets in the ENU frame at each reference point."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame, ecef_from_geodetic


def _along_normal(frame: LocalFrame, lon: float, lat: float, h: float, dh: float) -> np.ndarray:
    return frame.enu_from_ecef(ecef_from_geodetic(lon, lat, h + dh))


def test_pure_height_error_far_from_the_origin_stays_vertical() -> None:
    frame = LocalFrame(10.0, 45.0, 100.0)
    lon, lat, h = 10.4, 45.2, 300.0  # ~37 km out: the origin's up axis leans 5.8 mrad there
    ref = frame.enu_from_geodetic(lon, lat, h)
    est = _along_normal(frame, lon, lat, h, 2.0)
    d = frame.local_offsets_enu(est, ref)[0]
    assert np.allclose(d, [0.0, 0.0, 2.0], atol=1e-6)
    # in the block frame the same error leaks into the horizontal (what the reports showed before)
    naive = np.reshape(est, 3) - np.reshape(ref, 3)
    assert np.hypot(naive[0], naive[1]) > 1e-2


def test_horizontal_error_far_from_the_origin_has_no_height() -> None:
    frame = LocalFrame(10.0, 45.0, 100.0)
    lon, lat, h = 9.7, 44.8, 50.0
    ref = frame.enu_from_geodetic(lon, lat, h)
    # 1 m along the local east axis at the point
    sl, cl = np.sin(np.radians(lon)), np.cos(np.radians(lon))
    east_ecef = np.array([-sl, cl, 0.0])
    est = frame.enu_from_ecef(ecef_from_geodetic(lon, lat, h) + east_ecef)
    d = frame.local_offsets_enu(est, ref)[0]
    assert np.allclose(d, [1.0, 0.0, 0.0], atol=1e-9)


def test_at_the_origin_equals_the_block_frame_and_nan_rows() -> None:
    frame = LocalFrame(-3.0, 40.0, 600.0)
    ref = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0], [1.0, 2.0, 3.0], [np.nan, 0.0, 0.0]])
    est = ref + np.array(
        [[0.3, -0.2, 0.5], [1.0, 0.0, np.nan], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]
    )
    d = frame.local_offsets_enu(est, ref)
    assert np.allclose(d[0], [0.3, -0.2, 0.5], atol=1e-9)
    # no height (mono-plotted): the horizontal offset, H NaN
    assert np.allclose(d[1, :2], [1.0, 0.0], atol=1e-6) and np.isnan(d[1, 2])
    assert np.isnan(d[2]).all() and np.isnan(d[3]).all()
    with pytest.raises(InvalidInputError, match="differ"):
        frame.local_offsets_enu(est[:2], ref)

"""The datum is tested again after the robust solve: control the robust loss rejected does not
count (review: COPR with 0.02 m sigmas on hand-held GCPs and Berlin with 3 m sigmas on phone GPS
ended "converged" with every control point flagged)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.graphs.frame_block import check_datum_after_weights
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, adjust_frame_block
from tests.uav.blocks import make_block


def _gcp_only(sigma_h: float, sigma_v: float, error_m: float = 3.0):
    """A GCP-only block (no GPS) whose 5 GCPs carry independent errors of ``error_m``."""
    b = make_block(seed=3, n_strips=3, n_per_strip=6, n_points=300, n_gcp=5, n_check=0).block
    g = np.flatnonzero(b.gcp_mask)
    ctrl = b.control_enu.copy()
    ctrl[g] += np.random.default_rng(0).normal(0, error_m, (g.size, 3))
    return replace(
        b,
        control_enu=ctrl,
        control_sigma_h_m=np.full(b.n_points, sigma_h),
        control_sigma_v_m=np.full(b.n_points, sigma_v),
        gps_enu=np.full_like(b.gps_enu, np.nan),
    )


def test_rejected_gcps_raise_naming_them():
    block = _gcp_only(0.02, 0.05)
    with pytest.raises(UnderconstrainedError, match="rejected the control") as exc:
        adjust_frame_block(block)
    msg = str(exc.value)
    for j in np.flatnonzero(block.gcp_mask):
        assert f"GCP {block.point_names[j]} (" in msg
    assert "--gcp-sigma-h" in msg and "datum.scale" in exc.value.free


def test_realistic_gcp_sigmas_keep_the_datum():
    res = adjust_frame_block(_gcp_only(5.0, 5.0))
    assert not res.gcp_outlier.any()


def test_rejected_gps_raises():
    """Berlin's case: 2 tight GCPs and GPS fixes tens of metres off, each its own way, with 3 m /
    5 m sigmas. The block follows the GCPs, every GPS prior is rejected, and 2 GCPs cannot fix
    the datum."""
    b = make_block(seed=4, n_strips=2, n_per_strip=5, n_points=250, n_gcp=2, n_check=0).block
    block = replace(
        b,
        gps_enu=b.gps_enu + np.random.default_rng(0).normal(0, 40.0, b.gps_enu.shape),
        gps_sigma_h_m=np.full(b.n_images, 3.0),
        gps_sigma_v_m=np.full(b.n_images, 5.0),
    )
    with pytest.raises(
        UnderconstrainedError, match=r"GPS of img_000\.jpg \(residual \d+(\.\d)? m, sigma 3/5 m\)"
    ):
        adjust_frame_block(block)
    # Non-robust priors keep every GPS fix: the datum is fixed (by a compromise)
    adjust_frame_block(block, FrameAdjustOptions(robust_gps=False))


def test_equation_count_single_ray_gcps_and_collinear():
    b = make_block(seed=0, n_gcp=3, n_check=0).block
    g = np.flatnonzero(b.gcp_mask)
    no_gps = np.zeros(b.n_images)
    w_gcp = np.zeros(b.n_points)
    w_gcp[g] = 1.0
    w_obs = np.ones(b.obs_image.size)
    check_datum_after_weights(b, w_obs, no_gps, w_gcp)  # 3 GCPs with >= 2 rays: 9 equations
    # One ray each: 6 equations < 7
    first = np.zeros(b.obs_image.size, bool)
    for j in g:
        first[np.flatnonzero(b.obs_point == j)[1:]] = True
    with pytest.raises(UnderconstrainedError, match="6 of the 7"):
        check_datum_after_weights(b, np.where(first, 0.0, 1.0), no_gps, w_gcp)
    # GPS kept on 3 collinear centres only: 9 equations, but the roll about the line is free
    w_gps = np.zeros(b.n_images)
    w_gps[:3] = 1.0
    line = b.gps_enu.copy()
    line[:3] = [[0.0, 0.0, 100.0], [0.0, 20.0, 100.0], [0.0, 50.0, 100.0]]
    with pytest.raises(UnderconstrainedError, match="non-collinear"):
        check_datum_after_weights(replace(b, gps_enu=line), w_obs, w_gps, np.zeros(b.n_points))
    w_gps[3] = 1.0  # a fourth off the line
    check_datum_after_weights(b, w_obs, w_gps, np.zeros(b.n_points))


def test_weak_datum_warning_once_per_solve(caplog):
    b = make_block(
        seed=2, n_strips=1, n_per_strip=6, n_points=200, n_gcp=0, n_check=0, gps_sigma_h_m=3.0
    ).block
    with caplog.at_level(logging.WARNING, logger="blockgraph.graphs.frame_block"):
        adjust_frame_block(b)
    assert sum("weak datum" in r.getMessage() for r in caplog.records) == 1

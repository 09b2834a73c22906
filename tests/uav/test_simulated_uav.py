"""Robust adjustment of blocks from the shared UAV simulator (independent truth generator)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.analysis.frame_report import frame_accuracy
from blockgraph.simulation.uav import UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import adjust_frame_block
from tests.uav.sim_adapter import frame_block_from_simulation


@pytest.mark.parametrize("seed", [3, 4])
def test_simulated_block_blunders_and_gps_jumps(seed):
    """Issue 5's robustness criterion on the simulator's 208-image block: 20 % of tie points with
    one 10–50 px blunder, 10 % GPS jumps of 10 m (GPS sigma 1 m / 2 m)."""
    clean_sim = simulate_uav_block(UavSpec(n_tie=1500), seed=seed)
    bad_sim = simulate_uav_block(
        UavSpec(n_tie=1500, tie_blunder_fraction=0.2, gps_jump_fraction=0.1), seed=seed
    )
    clean = adjust_frame_block(frame_block_from_simulation(clean_sim)[0])
    block, _ = frame_block_from_simulation(bad_sim)
    res = adjust_frame_block(block)
    rmse_clean = frame_accuracy(clean).checkpoints.rmse_3d_m
    rmse_bad = frame_accuracy(res).checkpoints.rmse_3d_m
    assert rmse_clean < 0.1
    assert rmse_bad <= 1.2 * rmse_clean
    o = bad_sim.observations
    blunder = (o.blunder_col_px != 0) | (o.blunder_row_px != 0)
    assert blunder.sum() == 300
    assert (res.obs_outlier & blunder).sum() >= 0.95 * blunder.sum()
    assert (res.obs_outlier & ~blunder).sum() <= 0.005 * (~blunder).sum()
    assert res.gps_outlier[bad_sim.gps_outlier].all()
    assert (res.gps_outlier & ~bad_sim.gps_outlier).sum() <= 1
    assert np.abs(res.centre_enu - bad_sim.centres_enu).max() < 0.5

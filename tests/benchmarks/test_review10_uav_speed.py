"""uav_speed compares GTSAM and pycolmap at the same optimum (review 10; a small block, no timing;
skipped without pycolmap)."""

from __future__ import annotations

import importlib.util
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tests.bench_modules import load_benchmark


@pytest.mark.skipif(importlib.util.find_spec("pycolmap") is None, reason="pycolmap not installed")
def test_uav_speed_gtsam_l2_reaches_pycolmaps_optimum() -> None:
    us = load_benchmark("uav_speed")
    plan = us.FlightPlan(width_m=150.0, length_m=200.0, forward_overlap=0.72, side_overlap=0.5)
    block, true_centres, _ = us.make_problem(seed=1, n_tie=800, plan=plan)
    g = us.run_gtsam(block, us.FrameAdjustOptions(robust=us.RobustLoss.NONE))
    with tempfile.TemporaryDirectory() as tmp:
        us.write_model(block, Path(tmp))
        c = us.run_pycolmap(block, Path(tmp), "TRIVIAL", 1, priors=True)
    assert c["pose_priors"]  # the same problem: GPS priors in both
    assert c["rmse_px"] == pytest.approx(g["rmse_px"], rel=1e-6)
    assert c["final_cost"] == pytest.approx(g["final_cost"], rel=1e-6)
    assert np.max(np.linalg.norm(c["centres"] - g["centres"], axis=1)) < 1e-4  # m

"""FrameSession (iSAM2 on the UAV built-ins) == batch re-solve after new GCPs (small UAV block)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from blockgraph.graphs.observations import PointRole
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import adjust_frame_block
from blockgraph.solvers.incremental import FrameSession

ADAPTER = Path(__file__).resolve().parents[1] / "uav" / "sim_adapter.py"


@pytest.fixture(scope="module")
def uav_block():
    spec = importlib.util.spec_from_file_location("_uav_sim_adapter", ADAPTER)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    plan = FlightPlan(width_m=120.0, length_m=150.0)
    sim = simulate_uav_block(UavSpec(plan=plan, n_gcp=4, n_check=6, n_tie=600), seed=3)
    return mod.frame_block_from_simulation(sim, seed=3)[0]


def test_frame_session_gcps_match_batch(uav_block) -> None:
    checks = [j for j, r in enumerate(uav_block.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(uav_block)
    ses.add_gcps(checks, uav_block.control_enu[checks], 0.02, 0.05)
    rot, cen, pts = ses.poses_points()
    ref = adjust_frame_block(ses.block)
    used = np.isfinite(ref.points_enu).all(axis=1)
    assert np.isfinite(pts[used]).all()
    # measured 5.6 mm here (0.4-1.1 mm on the 208-image benchmark block); the batch LM stops at
    # a relative cost change of 1e-7 itself
    assert np.max(np.linalg.norm(pts[used] - ref.points_enu[used], axis=1)) < 1e-2
    assert np.max(np.linalg.norm(cen - ref.centre_enu, axis=1)) < 1e-2

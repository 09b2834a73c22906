"""Joint satellite + UAV graph on the benchmark's simulated scenario (small): truth-based checks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.robust import RobustSchedule
from blockgraph.graphs.joint_block import JointBlock, marginal_point_priors, solve_joint
from blockgraph.solvers.adjust import SolverOptions, adjust

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def scenario():
    jbm = _load("joint_block")
    return jbm, jbm.build(seed=7, n_patch=60, n_sat_gcps=2, gps_sigma_m=(3.0, 5.0), with_gcps=False)


def test_joint_beats_no_uav_and_fixed_gcps_with_a_consumer_uav(scenario) -> None:
    jbm, d = scenario
    prob, uav = d["problem"], d["uav"]
    opts = SolverOptions(robust=RobustSchedule.none(), scale_covariance=False)
    none = adjust(prob, opts)
    jr = solve_joint(JointBlock(prob, uav))
    assert jr.converged
    rmse_none = jbm.check_rmse(d, np.concatenate(none.thetas))
    rmse_joint = jbm.check_rmse(d, jr.theta)
    fixed = adjust(
        jbm._with_priors(prob, marginal_point_priors(uav, d["patch"], fixed_sigma_m=1e-3)), opts
    )
    rmse_fixed = jbm.check_rmse(d, np.concatenate(fixed.thetas))
    assert rmse_joint < rmse_none and rmse_joint < rmse_fixed
    # covariance propagation: the joint bias sigmas are larger than with falsely "fixed" UAV points
    assert np.trace(jr.bias_covariance) > np.trace(fixed.bias_covariance)
    # and smaller than without the UAV at all
    assert np.trace(jr.bias_covariance) < np.trace(none.bias_covariance)


def test_joint_block_rejects_mismatched_points(scenario) -> None:
    _, d = scenario
    prob = d["problem"]
    with pytest.raises(InvalidInputError):
        JointBlock(prob.replace(point_names=tuple(reversed(prob.point_names))), d["uav"])

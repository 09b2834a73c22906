"""Joint satellite + UAV block: a UAV block in the wrong place is not reported as converged."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from blockgraph.errors import ConvergenceError
from blockgraph.graphs.frame_block import FrameBlock
from blockgraph.graphs.joint_block import JointBlock, solve_joint

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rtk() -> tuple[ModuleType, dict[str, Any]]:
    """RTK UAV (5 / 10 cm GPS, 3 UAV GCPs) over 60 shared points, 2 satellite GCPs."""
    jbm = _load("joint_block")
    return jbm, jbm.build(seed=7, n_patch=60, n_sat_gcps=2)


def shifted(d: dict[str, Any], offset_enu: tuple[float, float, float]) -> FrameBlock:
    """The UAV block with every coordinate it carries (poses, GPS, its points, control) moved:
    a block given in another frame / height datum than the satellite's."""
    uav, jp = d["uav"], d["patch"]
    off = np.asarray(offset_enu, dtype=float)
    mine = np.isin(np.arange(uav.n_points), jp)[:, None]
    return dataclasses.replace(
        uav,
        centre_enu=uav.centre_enu + off,
        gps_enu=uav.gps_enu + off,
        points_enu=np.where(mine, uav.points_enu + off, uav.points_enu),
        control_enu=uav.control_enu + off,
    )


def test_rows_outside_the_rpc_domain_at_the_start_are_not_convergence(rtk) -> None:
    """UAV 50 km east: the shared points start outside the RPCs' domain. Before: every trial was
    rejected, the damping grew until the step fell below tol, reported as converged after 1
    iteration with the biases untouched."""
    _, d = rtk
    jb = JointBlock(d["problem"], shifted(d, (50e3, 0.0, 0.0)))
    with pytest.raises(ConvergenceError, match=r"satellite observation rows .* cannot be evaluated") as e:  # fmt: skip
        solve_joint(jb, robust="l2")
    assert "start where the UAV block puts them" in str(e.value)

"""JointBlock / solve_joint / solve_uav inputs: what is refused, and how it is said."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.graphs.frame_block import FrameBlock
from blockgraph.graphs.joint_block import JointBlock
from blockgraph.graphs.observations import PointRole

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def scenario() -> tuple[ModuleType, dict[str, Any]]:
    jbm = _load("joint_block")
    return jbm, jbm.build(seed=7, n_patch=40, n_sat_gcps=2)


def renamed_patch(d: dict[str, Any]) -> FrameBlock:
    """The UAV block observing copies of the patch points under other names (after the
    satellite's): it shares no point with the satellite problem."""
    uav, jp = d["uav"], d["patch"]
    j = uav.n_points
    new = {int(p): j + q for q, p in enumerate(jp)}
    return dataclasses.replace(
        uav,
        point_names=uav.point_names + tuple("u_" + uav.point_names[p] for p in jp),
        point_roles=(PointRole.TIE,) * j + tuple(uav.point_roles[p] for p in jp),
        points_enu=np.concatenate([uav.points_enu, uav.points_enu[jp]]),
        control_enu=np.concatenate([np.full_like(uav.control_enu, np.nan), uav.control_enu[jp]]),
        control_sigma_h_m=np.concatenate([uav.control_sigma_h_m, uav.control_sigma_h_m[jp]]),
        control_sigma_v_m=np.concatenate([uav.control_sigma_v_m, uav.control_sigma_v_m[jp]]),
        obs_point=np.array([new[int(p)] for p in uav.obs_point]),
    )


def test_a_uav_block_sharing_no_point_is_refused(scenario) -> None:
    """Before: accepted (shared_points.size == 0), the result equal to the satellite alone."""
    _, d = scenario
    with pytest.raises(InvalidInputError, match="shares none of the satellite problem's"):
        JointBlock(d["problem"], renamed_patch(d))


def test_shared_points_are_those_the_uav_graph_observes(scenario) -> None:
    """A satellite point the UAV sees only as a check point, or in one image only, is not
    shared: its UAV observations are not in the graph."""
    _, d = scenario
    uav, jp = d["uav"], d["patch"]
    jb = JointBlock(d["problem"], uav)
    assert set(jb.shared_points.tolist()) <= set(jp.tolist())
    roles = list(uav.point_roles)
    roles[int(jb.shared_points[0])] = PointRole.CHECK
    ctrl = np.where(np.isnan(uav.control_enu), uav.points_enu, uav.control_enu)
    u = dataclasses.replace(uav, point_roles=tuple(roles), control_enu=ctrl)
    assert int(jb.shared_points[0]) not in JointBlock(d["problem"], u).shared_points

"""Joint satellite + UAV block: a UAV block in the wrong place is refused (or warned about), not
reported as converged."""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from blockgraph.errors import ConvergenceError, InvalidInputError, UnderconstrainedError
from blockgraph.graphs.frame_block import FrameBlock
from blockgraph.graphs.joint_block import JointBlock, frame_consistency, solve_joint
from tests.bench_modules import load_benchmark


@pytest.fixture(scope="module")
def rtk() -> tuple[ModuleType, dict[str, Any]]:
    """RTK UAV (5 / 10 cm GPS, 3 UAV GCPs) over 60 shared points, 2 satellite GCPs."""
    jbm = load_benchmark("joint_block")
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
    iteration with the biases untouched. (The consistency check refuses this block first.)"""
    _, d = rtk
    jb = JointBlock(d["problem"], shifted(d, (50e3, 0.0, 0.0)))
    with pytest.raises(ConvergenceError, match=r"satellite observation rows .* cannot be evaluated") as e:  # fmt: skip
        solve_joint(jb, robust="l2", check_consistency=False)
    assert "start where the UAV block puts them" in str(e.value)


# ------------------------------------------------ UAV positions vs the satellite block's own
@pytest.mark.parametrize("offset", [(2e3, 0.0, 0.0), (50e3, 0.0, 0.0)])
def test_a_uav_block_km_off_is_refused_before_solving(rtk, offset) -> None:
    """Before: 2 km off gave biases of 1185 px, check RMSE 356 px (nominal 1.64) and
    converged=True. The message states the median offset and the likely causes."""
    _, d = rtk
    jb = JointBlock(d["problem"], shifted(d, offset))
    c = frame_consistency(jb, "l2")
    assert c.level == "gross" and c.reference == "satellite alone"
    assert abs(c.median_offset_enu[0] - offset[0]) < 20.0  # the satellite alone: metres off
    assert c.z_enu[0] > 100.0 and max(c.z_enu[1:]) < 3.0
    with pytest.raises(InvalidInputError, match=r"E \+\d+\.\d\d m") as e:
        solve_joint(jb, robust="l2")
    msg = str(e.value)
    for cause in ("another frame or CRS", "geoid", "not the satellite's point j", "check_consistency=False"):  # fmt: skip
        assert cause in msg


def test_uav_heights_30_m_off_are_warned_about_and_solved(rtk, caplog) -> None:
    """+30 m on every UAV height (orthometric instead of ellipsoidal): before unnoticed (check
    RMSE 1.72 -> 2.61 px, no flags). The satellite block alone puts the patch's heights with a
    sigma of ~14 m here, so 30 m is a moderate disagreement (3.8 sigma): warned, solved."""
    _, d = rtk
    jb = JointBlock(d["problem"], shifted(d, (0.0, 0.0, 30.0)))
    with caplog.at_level("WARNING", logger="blockgraph.graphs.joint_block"):
        jr = solve_joint(jb, robust="l2")
    assert jr.converged and jr.consistency is not None
    assert jr.consistency.level == "moderate"
    assert 3.0 < jr.consistency.z_enu[2] < 10.0 and max(jr.consistency.z_enu[:2]) < 3.0
    assert any("moderately disagree" in r.getMessage() and "geoid" in r.getMessage() for r in caplog.records)  # fmt: skip


def test_a_consistent_uav_block_passes_silently(rtk, caplog) -> None:
    _, d = rtk
    with caplog.at_level("WARNING", logger="blockgraph.graphs.joint_block"):
        jr = solve_joint(JointBlock(d["problem"], d["uav"]), robust="l2")
    assert jr.consistency is not None and jr.consistency.level == "ok"
    assert np.max(jr.consistency.z_enu) < 3.0 and jr.consistency.n_points > 50
    assert not [r for r in caplog.records if r.levelname == "WARNING" and "disagree" in r.getMessage()]  # fmt: skip
    skipped = solve_joint(JointBlock(d["problem"], d["uav"]), robust="l2", check_consistency=False)
    assert skipped.consistency is None
    np.testing.assert_allclose(skipped.theta, jr.theta, atol=1e-12)


def test_points_matched_wrongly_are_refused(rtk) -> None:
    """The UAV's point j is another physical point than the satellite's j (matched by index,
    wrongly): the median offset stays small, each point is hundreds of metres off."""
    _, d = rtk
    uav, jp = d["uav"], d["patch"]
    perm = np.arange(uav.n_points)
    perm[jp] = np.roll(jp, 7)  # the UAV's observations of jp[q] now say jp[q + 7]
    u = dataclasses.replace(
        uav,
        obs_point=perm[uav.obs_point],
        points_enu=uav.points_enu[np.argsort(perm)],
        control_enu=uav.control_enu[np.argsort(perm)],
        point_roles=tuple(uav.point_roles[k] for k in np.argsort(perm)),
    )
    c = frame_consistency(JointBlock(d["problem"], u), "l2")
    assert c.level == "gross" and c.median_point_z > 10.0


def test_without_satellite_control_the_raw_rpc_intersection_is_the_reference(rtk) -> None:
    """No satellite GCP (and no bias prior): the satellite alone has no position; the raw RPC
    intersection (171 m off in height in this simulation) only refuses offsets beyond 1 km."""
    _, d = rtk
    prob = d["problem"].replace(gcp=None, bias_prior=None)
    ok = frame_consistency(JointBlock(prob, d["uav"]), "l2")
    assert ok.reference == "raw RPC" and ok.level == "ok"
    assert 50.0 < np.max(np.abs(ok.median_offset_enu)) < 1000.0
    far = frame_consistency(JointBlock(prob, shifted(d, (2e3, 0.0, 0.0))), "l2")
    assert far.reference == "raw RPC" and far.level == "gross"
    # a bias prior alone (the benchmark's 5 px, while the raw bias is ~25 px) is no position:
    # before, the satellite-alone patch 169 m high at 24 m sigma gave a false 7-sigma warning
    prior_only = frame_consistency(JointBlock(d["problem"].replace(gcp=None), d["uav"]), "l2")
    assert prior_only.reference == "raw RPC" and prior_only.level == "ok"


# ------------------------------------------------ practically undetermined biases
def test_practically_undetermined_biases_are_refused_as_the_satellite_engine_does(rtk) -> None:
    """No satellite GCP, no bias prior, a UAV with 30 / 60 m GPS and no UAV GCP: the only datum
    is that GPS, the affine's terms reach a posterior sigma of ~175 px (before: returned,
    converged, check RMSE 9 px). As blockgraph.analysis.satellite's max_bias_sigma_px (50 px)."""
    _, d = rtk
    uav = d["uav"]
    n = uav.n_images
    u = dataclasses.replace(
        uav,
        gps_sigma_h_m=np.full(n, 30.0),
        gps_sigma_v_m=np.full(n, 60.0),
        point_roles=tuple(type(r).TIE for r in uav.point_roles),
    )
    jb = JointBlock(d["problem"].replace(gcp=None, bias_prior=None), u)
    with pytest.raises(UnderconstrainedError, match="practically undetermined") as e:
        solve_joint(jb, robust="l2")
    assert e.value.free and all(name in d["problem"].param_names for name in e.value.free)
    jr = solve_joint(jb, robust="l2", max_bias_sigma_px=None)
    sig = np.sqrt(np.diag(jr.bias_covariance))
    assert sig.max() > 50.0
    assert set(e.value.free) == {d["problem"].param_names[q] for q in np.flatnonzero(sig > 50.0)}
    with pytest.raises(InvalidInputError, match="max_bias_sigma_px"):
        solve_joint(jb, max_bias_sigma_px=0.0)

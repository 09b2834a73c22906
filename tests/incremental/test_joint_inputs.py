"""JointBlock / solve_joint / solve_uav inputs: what is refused, and how it is said."""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from blockgraph.errors import ConvergenceError, InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.frame_block import FrameBlock
from blockgraph.graphs.joint_block import (
    JointBlock,
    align_uav_block,
    frame_block_in_frame,
    marginal_point_priors,
    solve_joint,
    solve_uav,
)
from blockgraph.graphs.observations import PointRole
from tests.bench_modules import load_benchmark


@pytest.fixture(scope="module")
def scenario() -> tuple[ModuleType, dict[str, Any]]:
    jbm = load_benchmark("joint_block")
    return jbm, jbm.build(seed=7, n_patch=60, n_sat_gcps=2)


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


# ------------------------------------------------ argument order, frames, point order
def test_swapped_or_wrong_arguments_are_named(scenario) -> None:
    """Before: JointBlock(uav, prob) was accepted and failed later ('check_mask')."""
    _, d = scenario
    with pytest.raises(InvalidInputError, match="swapped"):
        JointBlock(d["uav"], d["problem"])  # type: ignore[arg-type]
    with pytest.raises(
        InvalidInputError, match="RpcBlockProblem and a FrameBlock, got RpcBlockProblem and dict"
    ):
        JointBlock(d["problem"], {})  # type: ignore[arg-type]


def test_a_frame_mismatch_shows_both_frames_and_float_noise_is_the_same_frame(scenario) -> None:
    _, d = scenario
    prob, uav = d["problem"], d["uav"]
    f = prob.frame
    other = LocalFrame(f.lon0_deg + 0.5, f.lat0_deg, f.h0_m)
    with pytest.raises(InvalidInputError, match="frame_block_in_frame") as e:
        JointBlock(prob, dataclasses.replace(uav, frame=other))
    msg = str(e.value)
    assert f"{f.lon0_deg:.9f}" in msg and f"{other.lon0_deg:.9f}" in msg
    # 1e-13 deg (1e-8 m) of float noise: the same frame (before: refused)
    noise = LocalFrame(f.lon0_deg + 1e-13, f.lat0_deg, f.h0_m)
    JointBlock(prob, dataclasses.replace(uav, frame=noise))


@pytest.fixture(scope="module")
def reference(scenario):
    _, d = scenario
    return solve_joint(JointBlock(d["problem"], d["uav"]), robust="l2")


def test_a_uav_block_in_another_frame_re_expressed_gives_the_same_solution(scenario, reference) -> None:  # fmt: skip
    """The UAV block in a frame 0.5 deg east (its own site frame, ~45 km away): re-expressed
    through ECEF (JointBlock.aligned) the joint solution is the reference's."""
    _, d = scenario
    prob, uav = d["problem"], d["uav"]
    f = prob.frame
    there = frame_block_in_frame(uav, LocalFrame(f.lon0_deg + 0.5, f.lat0_deg, f.h0_m + 30.0))
    assert np.linalg.norm(there.centre_enu - uav.centre_enu, axis=1).min() > 40e3
    back = frame_block_in_frame(there, f)
    for name in ("centre_enu", "points_enu", "gps_enu", "world_from_cam_rotation"):
        np.testing.assert_allclose(getattr(back, name), getattr(uav, name), atol=1e-6)
    ctrl = uav.gcp_mask
    np.testing.assert_allclose(back.control_enu[ctrl], uav.control_enu[ctrl], atol=1e-6)
    assert np.isnan(back.control_enu[~uav.control_mask]).all()
    jr = solve_joint(JointBlock.aligned(prob, there), robust="l2")
    np.testing.assert_allclose(jr.theta, reference.theta, atol=1e-6)  # measured 2e-10


def test_points_matched_by_name(scenario, reference) -> None:
    """A UAV block of its own points only (the patch, shuffled, plus one UAV-only point):
    aligned, the satellite's points come first in its order, and the solution is the
    reference's."""
    _, d = scenario
    prob, uav, jp = d["problem"], d["uav"], d["patch"]
    order = np.random.default_rng(3).permutation(jp)
    keep = np.concatenate([order, [int(jp[0])]])  # the last: a UAV-only copy of a patch point
    names = tuple(uav.point_names[p] for p in order) + ("uav_only",)
    loc = {int(p): q for q, p in enumerate(order)}
    own = dataclasses.replace(
        uav,
        point_names=names,
        point_roles=tuple(uav.point_roles[p] for p in keep[:-1]) + (PointRole.TIE,),
        points_enu=uav.points_enu[keep],
        control_enu=np.vstack([uav.control_enu[order], np.full((1, 3), np.nan)]),
        control_sigma_h_m=uav.control_sigma_h_m[keep],
        control_sigma_v_m=uav.control_sigma_v_m[keep],
        obs_point=np.array([loc[int(p)] for p in uav.obs_point]),
    )
    with pytest.raises(InvalidInputError, match="aligned"):
        JointBlock(prob, own)
    aligned = align_uav_block(own, prob)
    assert aligned.point_names[: prob.n_points] == prob.point_names
    assert aligned.point_names[prob.n_points :] == ("uav_only",)
    np.testing.assert_array_equal(aligned.points_enu[jp], uav.points_enu[jp])
    jr = solve_joint(JointBlock(prob, aligned), robust="l2")
    np.testing.assert_allclose(jr.theta, reference.theta, atol=1e-8)


def test_sigma0_squared_scales_the_a_priori_covariance(reference) -> None:
    """bias_covariance is a-priori (σ0 = 1); sigma0_squared is Σ w·s² / redundancy (L2: twice
    the final cost over the redundancy), near 1 for the simulated noise."""
    jr = reference
    assert jr.redundancy > 0
    assert jr.sigma0_squared == pytest.approx(2.0 * jr.final_cost / jr.redundancy, rel=1e-9)
    assert 0.5 < jr.sigma0_squared < 1.5


# ------------------------------------------------ the UAV-only solve's singular system
def test_the_uav_only_solve_names_the_image_of_a_singular_system(scenario) -> None:
    """GPS sigma 1e4 m and no UAV GCP: the UAV alone is numerically free. Before: GTSAM's
    RuntimeError quoting the raw key 8646911284551352337; now a ConvergenceError naming the
    image, as solve_joint's. The fixed-GCP baseline needs no marginals and still works."""
    _, d = scenario
    uav = d["uav"]
    n = uav.n_images
    u = dataclasses.replace(
        uav,
        gps_sigma_h_m=np.full(n, 1e4),
        gps_sigma_v_m=np.full(n, 2e4),
        point_roles=tuple(PointRole.TIE if r is PointRole.GCP else r for r in uav.point_roles),
    )
    with pytest.raises(ConvergenceError, match=r"UAV-only marginals: .* near UAV image 'uav_img_\d+'") as e:  # fmt: skip
        solve_uav(u)
    assert "8646911284551352337" not in str(e.value) and "1e4 m" in str(e.value)
    with pytest.raises(ConvergenceError, match="near UAV image"):
        marginal_point_priors(u, d["patch"])
    fixed = marginal_point_priors(u, d["patch"], fixed_sigma_m=1e-3)
    assert fixed.point_index.size > 0.9 * d["patch"].size


def test_uav_priors_in_lon_lat_are_refused_before_the_solve(scenario, reference) -> None:
    """Review 9: UAV GCPs given as lon/lat (not ENU) ended "converged", consistency "ok", check
    RMSE 1141 px and σ0² 272,218; GPS in lon/lat 22 px, also "ok"."""
    _, d = scenario
    uav = d["uav"]
    g = np.flatnonzero(np.isfinite(uav.control_enu).all(axis=1))
    assert g.size
    lon, lat, h = uav.frame.geodetic_from_enu(uav.control_enu[g]) if hasattr(uav, "frame") else d["problem"].frame.geodetic_from_enu(uav.control_enu[g])  # fmt: skip
    c2 = uav.control_enu.copy()
    c2[g] = np.column_stack([lon, lat, h])
    with pytest.raises(InvalidInputError, match=r"UAV GCP control \(control_enu\) lies a median .* from the block's points .*not lon/lat"):  # fmt: skip
        solve_joint(JointBlock(d["problem"], dataclasses.replace(uav, control_enu=c2)), robust="l2")
    gi = np.flatnonzero(np.isfinite(uav.gps_enu).all(axis=1))
    if gi.size:
        lon, lat, h = d["problem"].frame.geodetic_from_enu(uav.gps_enu[gi])
        g2 = uav.gps_enu.copy()
        g2[gi] = np.column_stack([lon, lat, h])
        with pytest.raises(InvalidInputError, match=r"UAV GPS \(gps_enu\) lies a median"):
            solve_joint(JointBlock(d["problem"], dataclasses.replace(uav, gps_enu=g2)), robust="l2")
    assert (
        np.isfinite(reference.sigma0_squared) and reference.sigma0_squared < 100.0
    )  # the sound block: no warning

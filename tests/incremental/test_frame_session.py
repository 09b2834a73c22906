"""FrameSession (iSAM2 on the UAV built-ins) == batch re-solve after new GCPs (small UAV block).

The reference is the grown block's final robust loss minimised to tight convergence, warm-started
from the batch re-solve (the batch LM itself stops at a relative cost change of 1e-7, i.e. at
0.1-0.8 mm from that optimum here), so the comparison measures the update's error."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gtsam
import numpy as np
import pytest

from blockgraph.factors.robust import RobustLoss
from blockgraph.graphs.frame_block import build_frame_graph, initial_values, points_first_ordering
from blockgraph.graphs.observations import PointRole
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import (
    FrameAdjustOptions,
    _unpack,
    adjust_frame_block,
    stage_losses,
)
from blockgraph.solvers.incremental import FrameSession

ADAPTER = Path(__file__).resolve().parents[1] / "uav" / "sim_adapter.py"


def _sim_block(with_truth=False, **spec):
    """The 48-image simulated block (``UavSpec`` fields ``spec``) as a FrameBlock, seed 3 (and,
    ``with_truth``, the true point positions, ENU)."""
    loader = importlib.util.spec_from_file_location("_uav_sim_adapter", ADAPTER)
    assert loader is not None and loader.loader is not None
    mod = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(mod)
    plan = FlightPlan(width_m=120.0, length_m=150.0)
    sim = simulate_uav_block(UavSpec(plan=plan, n_check=6, n_tie=600, **spec), seed=3)
    block, truth = mod.frame_block_from_simulation(sim, seed=3)
    return (block, truth) if with_truth else block


@pytest.fixture(scope="module")
def uav_block():
    return _sim_block(n_gcp=4)


def _tight(block, opts=None):
    """Batch re-solve, then its final loss minimised from there to relative cost change 1e-14."""
    opts = opts or FrameAdjustOptions()
    res = adjust_frame_block(block, opts)
    fg = build_frame_graph(block, stage_losses(opts)[-1])
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(100)
    p.setRelativeErrorTol(1e-14)
    p.setAbsoluteErrorTol(0.0)
    p.setOrdering(points_first_ordering(block, fg))
    v = gtsam.LevenbergMarquardtOptimizer(
        fg.graph, initial_values(res.adjusted_block(), fg), p
    ).optimize()
    rot, cen, pts, _ = _unpack(block, fg, v)
    return res, cen, pts


RELIN = {"x": (1e-3, 1e-3, 1e-3, 0.01, 0.01, 0.01), "p": (0.01, 0.01, 0.01)}


@pytest.mark.parametrize("kwargs", [{}, {"relinearize_threshold": RELIN}], ids=["frozen", "relin"])
def test_frame_session_gcps_match_tight_batch(uav_block, kwargs) -> None:
    """(with iSAM2 relinearisation the eliminated tie points follow the relinearised poses)"""
    checks = [j for j, r in enumerate(uav_block.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(uav_block, **kwargs)
    rep = ses.add_gcps(checks, uav_block.control_enu[checks], 0.02, 0.05)
    assert rep.converged
    rot, cen, pts = ses.poses_points()
    res, cen_ref, pts_ref = _tight(ses.block)
    used = np.isfinite(pts_ref).all(axis=1)
    assert np.isfinite(pts[used]).all()
    # the block moves by 15 cm (GPS at 1 m / 2 m sigma); measured 0.35 mm from the tight optimum
    # (0.01-0.11 mm on the 208-image benchmark block), 0.56 mm from the batch re-solve
    assert np.max(np.linalg.norm(pts[used] - pts_ref[used], axis=1)) < 1e-3
    assert np.max(np.linalg.norm(cen - cen_ref, axis=1)) < 1e-3
    assert np.max(np.linalg.norm(cen - res.centre_enu, axis=1)) < 2e-3  # the batch re-solve itself
    moved = np.max(np.linalg.norm(cen - ses.batch.centre_enu, axis=1))
    assert moved > 5e-3  # the test is not trivial: the new GCPs move the block


def test_frame_session_blunder_gcp_flagged_like_batch(uav_block) -> None:
    j = [k for k, r in enumerate(uav_block.point_roles) if r is PointRole.CHECK][0]
    xyz = uav_block.control_enu[[j]].copy()
    xyz[0, 0] += 30.0
    ses = FrameSession(uav_block)
    ses.add_gcps([j], xyz, 0.02, 0.05)
    flags = ses.gcp_outliers()
    res, _, pts_ref = _tight(ses.block)
    assert res.gcp_outlier[j] and flags[j]
    assert np.array_equal(flags, res.gcp_outlier)
    _, _, pts = ses.poses_points()
    assert np.linalg.norm(pts[j] - pts_ref[j]) < 1e-3  # the point stays on its rays


def test_frame_session_tie_point_to_gcp(uav_block) -> None:
    """A tie point (already in the solve) made a GCP: needs the ties as variables."""
    from blockgraph.errors import InvalidInputError

    res0 = adjust_frame_block(uav_block)
    tie = [j for j, r in enumerate(uav_block.point_roles) if r is PointRole.TIE]
    j = tie[len(tie) // 2]
    xyz = res0.points_enu[[j]] + np.array([[0.03, -0.02, 0.05]])  # a survey off the intersection
    with pytest.raises(InvalidInputError, match="marginalize_ties"):
        FrameSession(uav_block).add_gcps([j], xyz, 0.02, 0.05)
    ses = FrameSession(uav_block, marginalize_ties=False)
    ses.add_gcps([j], xyz, 0.02, 0.05)
    _, cen, pts = ses.poses_points()
    _, cen_ref, pts_ref = _tight(ses.block)
    used = np.isfinite(pts_ref).all(axis=1)
    assert np.max(np.linalg.norm(pts[used] - pts_ref[used], axis=1)) < 1e-3
    assert np.max(np.linalg.norm(cen - cen_ref, axis=1)) < 1e-3


@pytest.mark.parametrize("loss", [RobustLoss.TUKEY, RobustLoss.HUBER, RobustLoss.NONE])
def test_frame_session_sequential_updates_per_loss(uav_block, loss) -> None:
    """Two add_gcps in a row (1, then 4 GCPs) reach the tight optimum of the final loss; Huber
    needs its GPS priors re-expanded where they cross the kink (measured 2.6 mm without)."""
    opts = FrameAdjustOptions(robust=loss)
    checks = [j for j, r in enumerate(uav_block.point_roles) if r is PointRole.CHECK]
    ses = FrameSession(uav_block, opts)
    ses.add_gcps(checks[:1], uav_block.control_enu[checks[:1]], 0.02, 0.05)
    rep = ses.add_gcps(checks[1:5], uav_block.control_enu[checks[1:5]], 0.02, 0.05)
    assert rep.converged and len(ses.history) == 2
    _, cen, pts = ses.poses_points()
    _, cen_ref, pts_ref = _tight(ses.block, opts)
    used = np.isfinite(pts_ref).all(axis=1)
    # measured 0.66 / 0.78 / 0.26 mm (Tukey / Huber / L2): the floor of the tie observations'
    # models, linearised once at the batch optimum, after a 15 cm move of this small block
    assert np.max(np.linalg.norm(pts[used] - pts_ref[used], axis=1)) < 1e-3
    assert np.max(np.linalg.norm(cen - cen_ref, axis=1)) < 1e-3


@pytest.fixture(scope="module")
def gps_only_block():
    """GPS-only block (1 m / 2 m), no GCPs yet: the case the first RTK GCPs arrive in."""
    return _sim_block(n_gcp=0, gcp_sigma_xy_m=0.02, gcp_sigma_h_m=0.05)


@pytest.mark.parametrize("max_move_m", [0.4, np.inf], ids=["reexpanded", "frozen"])
def test_first_rtk_gcps_on_a_gps_only_block_are_accepted_not_rejected(gps_only_block, max_move_m) -> None:  # fmt: skip
    """Three GCPs at 2 cm / 5 cm on a block whose datum is 1 m / 2 m GPS sit at 30-100 sigma from
    it: the batch (L2 -> Huber -> Tukey) accepts them and moves the block 1.6 m. The session's
    new factors go through the schedule's Huber stage first (IRLS), as the batch reaches them:
    measured, none flagged (without the phases: all three flagged, moved 6 mm). With the models
    frozen at the batch optimum the 1.6 m move leaves 14 mm; re-expanded at the moved estimate
    once it passes ``max_move_m`` (an outer relinearisation), 1.0 mm."""
    blk = gps_only_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(blk, max_move_m=max_move_m)
    rep = ses.add_gcps(checks, blk.control_enu[checks], 0.02, 0.05)
    assert rep.converged and not ses.gcp_outliers().any()
    batch = adjust_frame_block(ses.block, ses.options)
    cen = ses.poses_points()[1]
    moved = np.max(np.linalg.norm(batch.centre_enu - ses.batch.centre_enu, axis=1))
    assert moved > 1.0  # the batch moves the block by metres
    err = np.max(np.linalg.norm(cen - batch.centre_enu, axis=1))
    assert err < (3e-3 if np.isfinite(max_move_m) else 0.05 * moved)
    assert len(ses.history) == 1 and ses.result().centre_enu.shape == cen.shape


@pytest.fixture(scope="module")
def gps3_block():
    """GPS-only block at 3 m / 5 m: the first RTK GCPs move it by 4 m."""
    return _sim_block(n_gcp=0, gps_sigma_h_m=3.0, gps_sigma_v_m=5.0, gcp_sigma_xy_m=0.02, gcp_sigma_h_m=0.05)  # fmt: skip


def test_first_rtk_gcps_on_a_3m_gps_block_fall_back_to_the_batch(gps3_block) -> None:
    """On a 3 m / 5 m GPS-only block the first RTK GCPs move it by 4 m: the undamped updates on
    the once-expanded tie models diverge (measured: 4, 7, 76 m). The session detects it, re-solves
    the grown block in batch and goes on from that solution (exactly the batch's); the report
    says why. ``on_failure="raise"`` raises the named error instead."""
    from blockgraph.errors import ConvergenceError, InvalidInputError, UnderconstrainedError

    blk = gps3_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK]
    ses = FrameSession(blk)
    with pytest.raises(InvalidInputError, match="on_failure"):
        ses.add_gcps(checks[:3], blk.control_enu[checks[:3]], 0.02, 0.05, on_failure="retry")
    with pytest.raises((ConvergenceError, UnderconstrainedError), match="diverging|indeterminate"):
        FrameSession(blk).add_gcps(checks[:3], blk.control_enu[checks[:3]], 0.02, 0.05, on_failure="raise")  # fmt: skip
    rep = ses.add_gcps(checks[:3], blk.control_enu[checks[:3]], 0.02, 0.05)
    assert rep.fallback is not None and "diverging" in rep.fallback and rep.converged
    assert ses.fallback_batch_s is not None and 0.0 < ses.fallback_batch_s < rep.update_s
    batch = adjust_frame_block(ses.block, ses.options)
    moved = np.max(np.linalg.norm(batch.centre_enu - ses.batch.centre_enu, axis=1))
    assert moved > 3.0
    _, cen, pts = ses.poses_points()
    # the batch's answer (the rebuilt session's iSAM2 estimate is one Newton step from it: the
    # batch stops at its relative cost tolerance; measured 0.02 mm)
    assert np.max(np.linalg.norm(cen - batch.centre_enu, axis=1)) < 1e-4
    assert not ses.gcp_outliers().any() and len(ses.history) == 1
    # the rebuilt session takes the next GCP incrementally (a cm-sized move now)
    rep2 = ses.add_gcps(checks[3:4], blk.control_enu[checks[3:4]], 0.02, 0.05)
    assert rep2.fallback is None and rep2.converged and len(ses.history) == 2
    _, cen_ref, _ = _tight(ses.block)
    assert np.max(np.linalg.norm(ses.poses_points()[1] - cen_ref, axis=1)) < 1e-3
    assert ses.result().stages[-1].loss == "update:add_gcps"


def _batch_of(ses):
    return adjust_frame_block(ses.block, ses.options)


def test_fallback_after_an_earlier_update_reports_the_batch_not_a_stale_estimate(
    gps3_block,
) -> None:
    """A loose GCP first (an ordinary update), then the three RTK GCPs (the update diverges):
    after the fallback the session's solution is the batch's — not the first update's estimate
    (found in review: 3.95 m off, all three new GCPs flagged)."""
    blk = gps3_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK]
    ses = FrameSession(blk)
    assert ses.add_gcps(checks[5:6], blk.control_enu[checks[5:6]], 5.0, 5.0).fallback is None
    rep = ses.add_gcps(checks[:3], blk.control_enu[checks[:3]], 0.02, 0.05)
    assert rep.fallback is not None and "diverging" in rep.fallback
    batch = _batch_of(ses)
    assert np.max(np.linalg.norm(ses.result().centre_enu - batch.centre_enu, axis=1)) < 1e-4
    assert not ses.gcp_outliers().any() and len(ses.history) == 2


def test_an_unconverged_update_is_replaced_by_the_batch(gps_only_block, monkeypatch) -> None:
    """No re-expansion allowed: the 1.6 m move of the first RTK GCPs on the 1 m GPS block ends
    unconverged; the fallback's solution is the batch's (found in review: the frozen-model
    answer, 18.7 mm off, was kept)."""
    import blockgraph.solvers.frame_session as fs

    monkeypatch.setattr(fs, "MAX_REEXPANSIONS", 0)
    blk = gps_only_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(blk)
    rep = ses.add_gcps(checks, blk.control_enu[checks], 0.02, 0.05)
    assert rep.fallback is not None and "did not converge" in rep.fallback
    batch = _batch_of(ses)
    assert np.max(np.linalg.norm(ses.result().centre_enu - batch.centre_enu, axis=1)) < 1e-4


def test_promoted_tie_points_diverging_are_detected() -> None:
    """Tie points (variables: marginalize_ties=False) made RTK GCPs: no new point enters, the
    move is still followed (found in review: it read 0 m, the block ran to 145 m before iSAM2
    gave up); the re-expanded settle pass that runs away is caught at its first update."""
    blk, truth = _sim_block(True, n_gcp=0, gps_sigma_h_m=3.0, gps_sigma_v_m=5.0)
    ses = FrameSession(blk, marginalize_ties=False)
    ties = [j for j, r in enumerate(blk.point_roles) if r is PointRole.TIE and ses._var[j]]
    sel = [ties[0], ties[len(ties) // 2], ties[-1]]  # surveyed at their true positions
    rep = ses.add_gcps(sel, truth[sel], 0.02, 0.05)
    assert rep.fallback is not None and "diverging" in rep.fallback
    batch = _batch_of(ses)
    assert np.max(np.linalg.norm(ses.result().centre_enu - batch.centre_enu, axis=1)) < 1e-4


def test_a_batch_that_cannot_be_rebuilt_on_travels_with_the_error(gps3_block, monkeypatch) -> None:
    """Should iSAM2 not factor the re-solved block either (simulated), the error names both
    reasons and carries the batch solution, so that a caller need not solve it again."""
    import blockgraph.solvers.frame_adjust as fa
    import blockgraph.solvers.frame_session as fs
    from blockgraph.errors import UnderconstrainedError

    blk = gps3_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(blk)
    solved = {"on": False}
    real_adjust, real_call = fa.adjust_frame_block, fs._isam_call

    def adjust(*a, **k):
        solved["on"] = True
        return real_adjust(*a, **k)

    def call(block, fn, *a):
        if solved["on"] and getattr(fn, "__name__", "") == "update":
            raise UnderconstrainedError("FrameSession: iSAM2 indeterminate (simulated)")
        return real_call(block, fn, *a)

    monkeypatch.setattr(fa, "adjust_frame_block", adjust)
    monkeypatch.setattr(fs, "_isam_call", call)
    with pytest.raises(
        UnderconstrainedError, match="diverging.*cannot be rebuilt.*simulated"
    ) as ei:
        ses.add_gcps(checks, blk.control_enu[checks], 0.02, 0.05)
    res = ei.value.batch_result  # type: ignore[attr-defined]
    assert ei.value.batch_s > 0 and sum(res.block.gcp_mask) == 3  # type: ignore[attr-defined]


def test_an_update_is_datum_checked_as_the_batch(uav_block, monkeypatch) -> None:
    """The batch raises when its robust weights rejected the control fixing the datum; an update
    is checked the same way (found in review: only the batch was). The test itself: the session's
    GPS moved 60 m (60 sigma) from its solution and its GCPs dropped — Tukey rejects all GPS and
    the error names them; then the wiring: a converged update runs it, a failing one falls back
    to the batch."""
    from dataclasses import replace

    from blockgraph.errors import UnderconstrainedError

    ses = FrameSession(uav_block)
    ses.check_datum()  # the session's own solution keeps its datum
    shifted = FrameSession(uav_block)
    b = shifted.block
    roles = tuple(PointRole.CHECK if r is PointRole.GCP else r for r in b.point_roles)
    shifted.block = replace(b, gps_enu=b.gps_enu + np.array([60.0, 0.0, 0.0]), point_roles=roles)
    with pytest.raises(UnderconstrainedError, match="GPS"):
        shifted.check_datum()
    calls = []
    monkeypatch.setattr(FrameSession, "check_datum", lambda self: calls.append(1))
    checks = [j for j, r in enumerate(uav_block.point_roles) if r is PointRole.CHECK][:1]
    rep = ses.add_gcps(checks, uav_block.control_enu[checks], 0.02, 0.05)
    assert rep.converged and calls == [1] and rep.fallback is None

    def lost(self):
        raise UnderconstrainedError("FrameSession: datum lost (test)", free=[])

    monkeypatch.setattr(FrameSession, "check_datum", lost)
    ses2 = FrameSession(uav_block)
    rep2 = ses2.add_gcps(checks, uav_block.control_enu[checks], 0.02, 0.05)
    assert rep2.fallback is not None and "datum lost (test)" in rep2.fallback


def test_an_unconverged_update_kept_by_raise_is_logged(gps_only_block, monkeypatch, caplog) -> None:
    """``on_failure="raise"`` keeps an unconverged estimate (no exception: it did not fail to
    factor); the API logs that it is not final, as the CLI warns."""
    import logging

    import blockgraph.solvers.frame_session as fs

    monkeypatch.setattr(fs, "MAX_REEXPANSIONS", 0)
    blk = gps_only_block
    checks = [j for j, r in enumerate(blk.point_roles) if r is PointRole.CHECK][:3]
    ses = FrameSession(blk)
    with caplog.at_level(logging.WARNING, logger="blockgraph.solvers.frame_session"):
        rep = ses.add_gcps(checks, blk.control_enu[checks], 0.02, 0.05, on_failure="raise")
    assert not rep.converged and rep.fallback is None
    assert any("not converged" in r.getMessage() for r in caplog.records)


def test_save_frame_session_creates_its_folder(gps_only_block, tmp_path) -> None:
    """As save_session does (before: FileNotFoundError for a folder not yet made)."""
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from blockgraph.solvers.frame_session import load_frame_session_state, save_frame_session

    res = adjust_frame_block(gps_only_block)
    p = save_frame_session(tmp_path / "new" / "dir", res)
    assert p.is_file()
    back, _extra = load_frame_session_state(tmp_path / "new" / "dir")
    assert np.allclose(back.centre_enu, res.centre_enu)

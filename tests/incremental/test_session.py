"""Incremental session == batch re-solve (truth: an independent batch solve of the grown problem)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.factors.robust import RobustSchedule
from blockgraph.graphs.observations import PointRole
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.incremental import AdjustmentSession
from blockgraph.solvers.lm import LMOptions

TIGHT = dict(compute_covariance=False, stage_ftol=1e-12)


def _gcp_ids(block) -> list[str]:
    return [
        p for p, r in zip(block.points.ids, block.points.roles, strict=True) if r is PointRole.GCP
    ]


def _new_gcp_args(block, names, blunder_m=0.0):
    o, pts = block.observations, block.points
    want = set(names)
    sel = np.array([p in want for p in o.point])
    j = pts.index_of(list(names))
    xyz = block.frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
    xyz[:, 0] += blunder_m
    return dict(
        names=list(names), points_enu=xyz, sigma_xy_m=0.5, sigma_h_m=1.0,
        image_index=[block.image_names.index(i) for i in np.array(o.image)[sel]],
        obs_point_names=list(np.array(o.point)[sel]),
        uv_px=np.column_stack([o.col[sel], o.row[sel]]), sigma_px=o.sigma_px[sel],
    )  # fmt: skip


def _warm_reference(prob2, opts, points_enu0, thetas0, max_iterations=200):
    """The grown problem's final robust loss minimised by the batch engine from ``points_enu0``,
    ``thetas0`` (the previous optimum) to tight convergence: what an update must reach."""
    final = SolverOptions(robust=RobustSchedule((opts.robust.final,)), compute_covariance=False, stage_ftol=1e-12,
                          lm=LMOptions(max_iterations=max_iterations, ftol=1e-12, xtol=1e-12))  # fmt: skip
    return adjust(prob2.replace(points_enu0=points_enu0, thetas0=thetas0), final)


def _compare(session, ref, ref_problem):
    idx = {n: j for j, n in enumerate(session.problem.point_names)}
    order = np.array([idx[n] for n in ref.point_names])
    r_inc = session.result(covariance=False)
    so = session.problem.observations
    pos = {
        (int(i), int(j)): k
        for k, (i, j) in enumerate(zip(so.image_index, so.point_index, strict=True))
    }
    ro = ref_problem.observations
    ks = np.array([pos[(int(i), idx[ref_problem.point_names[int(j)]])]
                   for i, j in zip(ro.image_index, ro.point_index, strict=True)])  # fmt: skip
    d_px = np.nanmax(np.abs(r_inc.residuals_px[ks] - ref.residuals_px))
    d_m = np.max(np.abs(session.points[order] - ref.points_enu))
    return d_px, d_m, r_inc, ks


@pytest.mark.parametrize(
    "schedule", [RobustSchedule.none(), RobustSchedule.huber()], ids=["l2", "huber"]
)
def test_adding_gcps_matches_batch_resolve(small_block, schedule) -> None:
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(robust=schedule, **TIGHT)
    session = AdjustmentSession.start(prob, opts)
    rep = session.add_gcps(**_new_gcp_args(small_block, gcps[12:17]))
    assert rep.converged and rep.touched_points == 5
    prob2, _ = small_block.problem(gcp_ids=gcps[:17])
    ref = adjust(prob2, opts)
    d_px, d_m, _, _ = _compare(session, ref, prob2)
    assert d_px <= 0.01
    assert d_m <= (1e-3 if schedule.final.loss.value == "none" else 5e-3)


def test_blunder_gcp_is_flagged_like_batch(small_block) -> None:
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(**TIGHT)  # default L2 -> Huber -> Tukey
    session = AdjustmentSession.start(prob, opts)
    session.add_gcps(**_new_gcp_args(small_block, [gcps[12]], blunder_m=40.0))
    r = session.result(covariance=False)
    q = list(session.problem.gcp.point_index).index(session.problem.point_names.index(gcps[12]))
    assert r.gcp_outliers[q] and r.gcp_outliers.sum() == 1
    # batch on the same data (the prior moved by the same blunder) flags the same prior
    prob2, info2 = small_block.problem(gcp_ids=gcps[:13])
    g = prob2.gcp
    qq = list(info2.gcp_ids).index(gcps[12])
    moved = g.points_enu.copy()
    moved[qq, 0] += 40.0
    prob2 = prob2.replace(gcp=type(g)(g.point_index, moved, g.sigma_xy_m, g.sigma_h_m))
    ref = adjust(prob2, opts)
    assert ref.gcp_outliers[qq] and ref.gcp_outliers.sum() == 1
    # the same image observations flagged, row by row (matched by image and point; measured: 2)
    _, _, _, ks = _compare(session, ref, prob2)
    assert len(ks) == len(session.problem.observations.image_index) == len(ref.outliers)
    assert ref.outliers.any()  # a comparison with something in it
    assert np.array_equal(r.outliers[ks], ref.outliers), (
        np.flatnonzero(r.outliers[ks]),
        np.flatnonzero(ref.outliers),
    )
    # and the same GCP priors, matched by name
    names = session.problem.point_names
    inc = {
        names[j]: bool(f)
        for j, f in zip(session.problem.gcp.point_index, r.gcp_outliers, strict=True)
    }
    bat = {
        prob2.point_names[j]: bool(f)
        for j, f in zip(prob2.gcp.point_index, ref.gcp_outliers, strict=True)
    }
    assert inc == bat


def test_save_open_round_trip_then_update_again(small_block, tmp_path) -> None:
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(robust=RobustSchedule.none(), **TIGHT)
    session = AdjustmentSession.start(prob, opts)
    session.add_gcps(**_new_gcp_args(small_block, gcps[12:14]))
    path = session.save(tmp_path / "s.pkl")
    again = AdjustmentSession.open(path)
    assert again.problem.point_names == session.problem.point_names
    np.testing.assert_array_equal(again.points, session.points)
    np.testing.assert_array_equal(again.theta, session.theta)
    assert [h.kind for h in again.history] == [h.kind for h in session.history]
    assert again.history[-1].kind == "add_gcps"
    a, b = session.result(covariance=True), again.result(covariance=True)
    np.testing.assert_allclose(a.bias_covariance, b.bias_covariance, rtol=1e-6, atol=1e-12)
    for s in (session, again):
        s.add_gcps(**_new_gcp_args(small_block, gcps[14:16]))
    # the reopened session linearises afresh (the other predicts from cached Jacobians)
    np.testing.assert_allclose(again.theta, session.theta, atol=1e-4)
    prob2, _ = small_block.problem(gcp_ids=gcps[:16])
    d_px, d_m, _, _ = _compare(again, adjust(prob2, opts), prob2)
    assert d_px <= 0.01 and d_m <= 1e-3


def test_remove_gcps_matches_batch(small_block) -> None:
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:14])
    opts = SolverOptions(robust=RobustSchedule.none(), **TIGHT)
    session = AdjustmentSession.start(prob, opts)
    session.remove_gcps(gcps[11:14])
    prob2, _ = small_block.problem(gcp_ids=gcps[:11])
    d_px, d_m, _, _ = _compare(session, adjust(prob2, opts), prob2)
    assert d_px <= 0.01 and d_m <= 1e-3


def test_tukey_update_reaches_the_warm_started_batch_optimum(small_block) -> None:
    """Reference: the batch engine on the grown problem's final (Tukey) loss, warm-started from
    the session's previous optimum and converged tightly — the local minimum the update targets
    (a batch run from scratch may end in another one)."""
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(**TIGHT)  # default L2 -> Huber -> Tukey
    session = AdjustmentSession.start(prob, opts)
    session.max_iterations = 50
    prev = dict(zip(session.problem.point_names, session.points, strict=True))
    theta0 = session.theta.copy()
    rep = session.add_gcps(**_new_gcp_args(small_block, gcps[12:17]))
    assert rep.converged
    prob2, _ = small_block.problem(gcp_ids=gcps[:17])
    # new points start at their surveyed coordinates (as in the batch problem)
    p0 = np.array(
        [prev.get(n, x) for n, x in zip(prob2.point_names, prob2.points_enu0, strict=True)]
    )
    th0 = np.split(theta0, np.cumsum(prob2.block_dims)[:-1])
    ref = _warm_reference(prob2, opts, p0, th0)
    d_px, d_m, r_inc, ks = _compare(session, ref, prob2)
    assert d_px <= 0.01 and d_m <= 1e-3
    np.testing.assert_array_equal(r_inc.outliers[ks], ref.outliers)


def test_l2_update_is_one_exact_step_from_a_polished_session(small_block) -> None:
    """L2: from the polished (stationary) start, one new GCP is a single step that lands on the
    batch optimum (the step is Newton's with a frozen Hessian still valid where it ends)."""
    opts = SolverOptions(robust=RobustSchedule.none(), **TIGHT)
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:8])
    session = AdjustmentSession.start(prob, opts)
    rep = session.add_gcps(**_new_gcp_args(small_block, gcps[8:9]))
    assert rep.converged and rep.iterations == 1
    prob2, _ = small_block.problem(gcp_ids=gcps[:9])
    ref = adjust(prob2, opts)
    d_px, d_m, _, _ = _compare(session, ref, prob2)
    assert d_px <= 1e-3 and d_m <= 1e-3


def test_cached_rpc_prediction_is_second_order(small_block) -> None:
    """The session predicts every row from its cached RPC stage; after moving every point 20 m
    and every bias 3 px the prediction matches an exact evaluation to ~1e-7 px (a first-order
    cache of the RPC stage is off by 6e-4 px here)."""
    opts = SolverOptions(robust=RobustSchedule.none(), **TIGHT)
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:8])
    session = AdjustmentSession.start(prob, opts)
    rng = np.random.default_rng(1)
    session.points = session.points + rng.normal(0.0, 20.0 / np.sqrt(3), session.points.shape)
    session.theta = session.theta + rng.normal(0.0, 3.0, session.theta.shape)
    fams, n_exact = session._cached_families()
    assert n_exact == 0  # nothing moved past RELIN_M: all rows predicted
    exact = session.problem.observations.linearize(session.points, session._thetas(session.theta))[
        0
    ]
    sig = session.problem.observations.sigma_px[:, None]
    err = np.abs(fams[0].residual - exact.residual) * sig
    assert np.nanmax(err) < 1e-6
    assert exact.jac_point is not None and fams[0].jac_point is not None
    jerr = np.abs(fams[0].jac_point - exact.jac_point) * sig[:, :, None]
    assert np.nanmax(jerr) < 1e-6 * np.nanmax(np.abs(exact.jac_point) * sig[:, :, None])


@pytest.mark.parametrize("n_new", [1, 5])
def test_huber_update_first_robust_step_reaches_the_warm_started_optimum(
    small_block, n_new
) -> None:
    """Huber: the new tracks' small robust problem against the old block's marginal model (the
    first step), then Newton iterations with the exact curvature on the old factors, reach the
    grown problem's Huber optimum (batch engine warm-started from the previous optimum, tight) to
    ≤ 1 mm within a few iterations; the first step alone is within a few cm of it."""
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:10])
    opts = SolverOptions(robust=RobustSchedule.huber(), compute_covariance=False)
    session = AdjustmentSession.start(prob, opts)
    prev = dict(zip(session.problem.point_names, session.points, strict=True))
    theta0 = session.theta.copy()
    names = gcps[10 : 10 + n_new]
    rep = session.add_gcps(**_new_gcp_args(small_block, names))
    assert rep.converged and rep.iterations <= 5
    prob2, _ = small_block.problem(gcp_ids=gcps[: 10 + n_new])
    batch = adjust(prob2, opts)
    bidx = {n: j for j, n in enumerate(prob2.point_names)}
    p0 = np.array([prev.get(n, batch.points_enu[bidx[n]]) for n in prob2.point_names])
    th0 = np.split(theta0, np.cumsum(prob2.block_dims)[:-1])
    ref = _warm_reference(prob2, opts, p0, th0)
    d_px, d_m, _, _ = _compare(session, ref, prob2)
    assert d_px <= 0.01 and d_m <= 1e-3


@pytest.mark.parametrize("with_old", [False, True])
def test_schur_sum_equals_the_pairwise_schur_complement(with_old):
    """The one-sided pair sum, symmetrised, is Σ hbb_k - Σ_(k,l on a point) E_k H⁻¹ E_lᵀ over
    every ordered pair (brute force); stacked [t_new, -t_old] / [e_new, e_old] gives the change."""
    from blockgraph.solvers.incremental import _schur_sum

    rng = np.random.default_rng(0)
    k, n, nblk, p = 60, 11, 4, 3
    lp = rng.integers(0, n, k)
    bi = rng.integers(0, nblk, k)

    def terms():
        a = rng.normal(size=(n, 3, 3))
        hinv = a @ a.transpose(0, 2, 1) + np.eye(3)
        e = rng.normal(size=(k, p, 3))
        hbb = rng.normal(size=(k, p, p))
        return e @ hinv[lp], e, hbb + hbb.transpose(0, 2, 1)

    def brute(t, e, hbb):
        d = np.zeros((nblk * p, nblk * p))
        for i in range(k):
            a = slice(bi[i] * p, (bi[i] + 1) * p)
            d[a, a] += hbb[i]
            for j in np.flatnonzero(lp == lp[i]):
                d[a, bi[j] * p : (bi[j] + 1) * p] -= t[i] @ e[j].T
        return d

    t, e, hbb = terms()
    want = brute(t, e, hbb)
    if with_old:
        t0, e0, hbb0 = terms()
        want = want - brute(t0, e0, hbb0)
        t, e, hbb = np.concatenate([t, -t0], axis=2), np.concatenate([e, e0], axis=2), hbb - hbb0
    g = _schur_sum(bi, lp, n, t, e, hbb, nblk, p).transpose(0, 2, 1, 3).reshape(nblk * p, -1)
    np.testing.assert_allclose(0.5 * (g + g.T), want, atol=1e-10)


@pytest.mark.parametrize("pairs", [3, 70], ids=["local", "dense"])
def test_add_model_symmetrises_a_one_sided_change(pairs):
    """_add_model adds (S + Sᵀ)/2 of a one-sided block change S (as _schur_sum returns it) to the
    frozen model and marks its pairs pending, block by block for a local change (few pairs) and
    densely otherwise: the same matrix either way."""
    from types import SimpleNamespace

    from blockgraph.solvers.incremental import LOCAL_PAIRS, AdjustmentSession

    rng = np.random.default_rng(1)
    nblk, p = 10, 6
    delta4 = np.zeros((nblk, nblk, p, p))
    flat = rng.choice(nblk * nblk, size=pairs, replace=False)
    delta4[flat // nblk, flat % nblk] = rng.normal(size=(pairs, p, p))
    assert (pairs <= LOCAL_PAIRS) == (pairs == 3)
    g0 = rng.normal(size=(nblk * p, nblk * p))
    ses = SimpleNamespace(_g=0.5 * (g0 + g0.T), _pending=set())
    ses._dense = lambda g4: AdjustmentSession._dense(ses, g4)
    dd = delta4.transpose(0, 2, 1, 3).reshape(nblk * p, nblk * p)
    want = ses._g + 0.5 * (dd + dd.T)
    AdjustmentSession._add_model(ses, delta4)
    np.testing.assert_allclose(ses._g, want, atol=1e-12)
    a, c = flat // nblk, flat % nblk
    assert ses._pending == {(int(min(x, y)), int(max(x, y))) for x, y in zip(a, c, strict=True)}


def test_an_unconverged_update_is_logged_for_api_users(small_block, caplog) -> None:
    """The CLI warns about an update that stopped at its budget; the API logs it too (before: an
    API user saw nothing unless they read ``rep.converged``). A converged update logs nothing."""
    import logging

    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(**TIGHT)  # L2 -> Huber -> Tukey: more than one iteration
    session = AdjustmentSession.start(prob, opts)
    session.max_iterations = 1
    with caplog.at_level(logging.WARNING, logger="blockgraph.solvers.incremental"):
        rep = session.add_gcps(**_new_gcp_args(small_block, gcps[12:17]))
    assert not rep.converged
    msgs = [r.getMessage() for r in caplog.records if "not converged" in r.getMessage()]
    assert len(msgs) == 1 and "add_gcps" in msgs[0] and "session.max_iterations" in msgs[0]
    caplog.clear()
    session.max_iterations = 50
    with caplog.at_level(logging.WARNING, logger="blockgraph.solvers.incremental"):
        rep = session.add_gcps(**_new_gcp_args(small_block, gcps[17:19]))
    assert rep.converged
    assert not [r for r in caplog.records if "not converged" in r.getMessage()]

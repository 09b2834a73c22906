"""Truth-based tests of the batch adjustment on synthetic blocks (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.factors.bias import BiasGroup, BiasModel
from blockgraph.factors.robust import RobustLoss, RobustSchedule, RobustStage
from blockgraph.factors.rpc_reprojection import RpcImage, RpcReprojection
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.intersection import forward_intersection
from blockgraph.solvers.lm import LMOptions, Termination
from blockgraph.solvers.schur import ReducedBackend
from tests.solvers.synthetic_block import make_block, subset_problem

L2 = SolverOptions(robust=RobustSchedule.none())


@pytest.mark.parametrize("model", list(BiasModel))
def test_injected_biases_recovered_within_3_sigma(model: BiasModel) -> None:
    blk = make_block(
        np.random.default_rng(20),
        n_scenes=2,
        views=2,
        n_points=300,
        n_gcp=10,
        bias_model=model,
        shift_px=15.0,
    )
    res = adjust(blk.problem, L2)
    assert res.converged and res.termination in (
        Termination.STEP_CONVERGED,
        Termination.COST_CONVERGED,
        Termination.GRADIENT_CONVERGED,
    )
    assert 0.8 < res.sigma0_squared < 1.25
    err = np.concatenate(res.thetas) - np.concatenate(blk.theta_true)
    z = err / np.concatenate([b.sigmas for b in res.bias])
    assert np.all(np.abs(z) < 3.0), z
    # joint consistency: normalised estimation error squared ~ chi2(nb) (mean nb)
    nees = err @ np.linalg.solve(res.bias_covariance, err)
    assert nees < 2.0 * err.size
    assert res.image_bias("s1v0").group == "s1v0"
    assert res.points_lonlath.shape == (blk.problem.n_points, 3)


def test_point_errors_consistent_with_predicted_covariance() -> None:
    # Tie points act as check points: their truth is never given to the solver.
    errs, pred = [], []
    for seed in range(6):
        blk = make_block(
            np.random.default_rng(100 + seed), n_scenes=2, views=3, n_points=400, n_gcp=12
        )
        res = adjust(blk.problem, L2)
        tie = ~blk.gcp_mask
        errs.append((res.points_enu - blk.points_true)[tie])
        pred.append(res.points_sigma_enu[tie] ** 2)
    rmse = np.sqrt(np.mean(np.concatenate(errs) ** 2, axis=0))
    predicted = np.sqrt(np.mean(np.concatenate(pred), axis=0))
    ratio = rmse / predicted
    assert np.all((ratio > 0.8) & (ratio < 1.25)), (rmse, predicted)


def test_robust_schedule_flags_blunders_from_poor_start() -> None:
    blk = make_block(np.random.default_rng(7), n_scenes=2, views=3, n_points=400, n_gcp=12, shift_px=25.0,
                     blunder_fraction=0.10, gcp_blunder_m=25.0)  # fmt: skip
    assert np.max(np.abs(np.concatenate(blk.theta_true)[[0, 3]])) > 15.0
    res = adjust(blk.problem, SolverOptions())  # L2 → Huber → Tukey(4.685)
    assert [s.loss for s in res.stages] == [RobustLoss.L2, RobustLoss.HUBER, RobustLoss.TUKEY]
    assert res.converged
    found = res.outliers[blk.blunder_mask].mean()
    # On a point with a blunder and few rays the good rays share the error; count false
    # positives on points whose observations are all clean.
    obs = blk.problem.observations
    bad_point = np.zeros(blk.problem.n_points, dtype=bool)
    bad_point[obs.point_index[blk.blunder_mask]] = True
    false_pos = res.outliers[~bad_point[obs.point_index]].mean()
    assert found > 0.97 and false_pos < 0.01, (found, false_pos)
    assert np.all(res.weights[res.outliers] == 0.0)
    assert res.gcp_outliers[blk.gcp_blunder] and res.gcp_outliers.sum() == 1
    err = np.concatenate(res.thetas) - np.concatenate(blk.theta_true)
    z = err / np.concatenate([b.sigmas for b in res.bias])
    assert np.all(np.abs(z) < 3.0), z
    # "Oracle" solution: plain least squares without the blunders and without the bad GCP.
    keep_gcp = np.ones(blk.problem.gcp.size, dtype=bool)
    keep_gcp[blk.gcp_blunder] = False
    oracle_problem, _ = subset_problem(blk.problem, ~blk.blunder_mask, keep_gcp)
    ref = adjust(oracle_problem, L2)
    zc = (np.concatenate(res.thetas) - np.concatenate(ref.thetas)) / np.concatenate(
        [b.sigmas for b in ref.bias]
    )
    assert np.all(np.abs(zc) < 0.5), zc


def test_plain_tukey_from_poor_start_fails_where_the_schedule_succeeds() -> None:
    # Why the schedule exists: from a 25 px start every residual exceeds Tukey's 4.685 sigma
    # (sigma 0.5 px), so plain Tukey has nothing to fit and stalls far from the truth.
    blk = make_block(
        np.random.default_rng(7),
        n_scenes=2,
        views=3,
        n_points=400,
        n_gcp=12,
        shift_px=25.0,
        blunder_fraction=0.10,
    )
    plain = adjust(
        blk.problem, SolverOptions(robust=RobustSchedule((RobustStage(RobustLoss.TUKEY),)))
    )
    sched = adjust(blk.problem, SolverOptions())
    truth = np.concatenate(blk.theta_true)
    assert np.max(np.abs(np.concatenate(plain.thetas) - truth)) > 5.0
    assert np.max(np.abs(np.concatenate(sched.thetas) - truth)) < 3.0 * np.max(
        np.concatenate([b.sigmas for b in sched.bias])
    )


def test_tie_only_shift_block_has_free_common_shift() -> None:
    blk = make_block(np.random.default_rng(3), n_points=200, n_gcp=0, bias_model=BiasModel.SHIFT)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust(blk.problem, L2)
    names = [g.name for g in blk.problem.groups]
    free = set(exc.value.free)
    assert {f"{n}.a0" for n in names} | {f"{n}.b0" for n in names} >= free
    assert {n.split(".")[0] for n in free} == set(names)  # every image's shift is involved
    assert "datum" in str(exc.value)
    # a weak prior regularises it
    res = adjust(blk.problem, SolverOptions(robust=RobustSchedule.none(), bias_prior_sigma_px=20.0))
    assert res.converged and res.rms_px < 1.0


def test_image_with_too_few_observations_for_affine_is_named() -> None:
    blk = make_block(np.random.default_rng(4), n_scenes=2, views=2, n_points=200, n_gcp=10)
    p = blk.problem
    obs = p.observations
    weak = 3  # image s1v1: keep two observations only (4 equations for 6 affine parameters)
    rows = np.flatnonzero(obs.image_index == weak)
    drop = np.zeros(obs.size, dtype=bool)
    drop[rows[2:]] = True
    n_after = np.bincount(obs.point_index[~drop], minlength=p.n_points)
    has_prior = np.isin(np.arange(p.n_points), p.gcp.point_index)
    drop |= ((n_after < 2) & ~has_prior)[obs.point_index]  # remove points left with one ray
    keep = ~drop
    new_obs = RpcReprojection(
        obs.frame,
        obs.images,
        obs.groups,
        obs.image_index[keep],
        obs.point_index[keep],
        obs.uv_px[keep],
        obs.sigma_px[keep],
    )
    used = np.unique(new_obs.point_index)
    assert np.count_nonzero(new_obs.image_index == weak) == 2
    remap = -np.ones(p.n_points, np.int64)
    remap[used] = np.arange(used.size)
    new_obs = RpcReprojection(
        obs.frame,
        obs.images,
        obs.groups,
        new_obs.image_index,
        remap[new_obs.point_index],
        new_obs.uv_px,
        new_obs.sigma_px,
    )
    gsel = np.isin(p.gcp.point_index, used)
    gcp = p.gcp.subset(gsel)
    gcp = type(gcp)(remap[gcp.point_index], gcp.points_enu, gcp.sigma_xy_m, gcp.sigma_h_m)
    prob = RpcBlockProblem(
        new_obs, tuple(p.point_names[j] for j in used), p.points_enu0[used], p.thetas0, gcp
    )
    with pytest.raises(UnderconstrainedError) as exc:
        adjust(prob, L2)
    assert exc.value.free and all(n.startswith("s1v1.") for n in exc.value.free), exc.value.free


def test_single_ray_point_is_named() -> None:
    blk = make_block(np.random.default_rng(4), n_points=60, n_gcp=5)
    p = blk.problem
    obs = p.observations
    j = int(obs.point_index[np.flatnonzero(~np.isin(obs.point_index, p.gcp.point_index))[0]])
    rows = np.flatnonzero(obs.point_index == j)
    keep = np.ones(obs.size, dtype=bool)
    keep[rows[1:]] = False
    new_obs = RpcReprojection(
        obs.frame,
        obs.images,
        obs.groups,
        obs.image_index[keep],
        obs.point_index[keep],
        obs.uv_px[keep],
        obs.sigma_px[keep],
    )
    with pytest.raises(UnderconstrainedError, match=p.point_names[j]):
        adjust(p.replace(observations=new_obs), L2)


def test_gtsam_backend_and_termination_and_callback() -> None:
    blk = make_block(np.random.default_rng(8), n_points=150, n_gcp=8)
    a = adjust(blk.problem, L2)
    b = adjust(
        blk.problem, SolverOptions(robust=RobustSchedule.none(), backend=ReducedBackend.GTSAM)
    )
    np.testing.assert_allclose(np.concatenate(a.thetas), np.concatenate(b.thetas), atol=1e-8)
    np.testing.assert_allclose(a.points_enu, b.points_enu, atol=1e-7)
    seen = []
    c = adjust(
        blk.problem,
        SolverOptions(robust=RobustSchedule.none(), lm=LMOptions(max_iterations=1)),
        callback=lambda i, f, lam: seen.append((i, f)),
    )
    assert c.termination is Termination.MAX_ITERATIONS and c.iterations == 1 and len(seen) == 1
    assert c.final_cost < c.initial_cost


def test_virtual_strip_shared_group_with_offsets() -> None:
    # Two scenes of one strip (same view) share one affine; scene 1 sits 5000 px below scene 0.
    base = make_block(
        np.random.default_rng(9), n_scenes=2, views=2, n_points=300, n_gcp=10, init="truth"
    )
    p = base.problem
    obs = p.observations
    strip_frame = obs.groups[0].frame.__class__(3000.0, 5500.0, 5500.0)
    groups = (
        BiasGroup("strip_v0", BiasModel.AFFINE, strip_frame),
        BiasGroup("strip_v1", BiasModel.AFFINE, strip_frame),
    )
    images = tuple(
        RpcImage(im.model, v, (0.0, 5000.0 * s))
        for im, (s, v) in zip(obs.images, [(0, 0), (0, 1), (1, 0), (1, 1)], strict=True)
    )
    truth = (
        np.array([8.0, 2.0, -1.5, -6.0, 1.0, 2.5]),
        np.array([-9.0, -1.0, 2.0, 7.0, 1.5, -2.0]),
    )
    shared = RpcReprojection(
        obs.frame, images, groups, obs.image_index, obs.point_index, obs.uv_px, obs.sigma_px
    )
    rng = np.random.default_rng(10)
    uv = shared.predict(base.points_true, truth, jacobians=False).predicted_px + rng.normal(
        scale=0.5, size=obs.uv_px.shape
    )
    shared = RpcReprojection(
        obs.frame, images, groups, obs.image_index, obs.point_index, uv, obs.sigma_px
    )
    p0, _ = forward_intersection(shared, [np.zeros(6), np.zeros(6)], p.n_points)
    prob = RpcBlockProblem(shared, p.point_names, p0, (np.zeros(6), np.zeros(6)), p.gcp)
    res = adjust(prob, L2)
    z = (np.concatenate(res.thetas) - np.concatenate(truth)) / np.concatenate(
        [b.sigmas for b in res.bias]
    )
    assert np.all(np.abs(z) < 3.0), z
    assert res.image_bias(2).group == "strip_v0" and res.image_bias("s1v1").group == "strip_v1"


def test_single_gcp_affine_block_reports_weak_parameters() -> None:
    # One GCP fixes the translation; scale/rotation of an affine block are fixed only by the RPCs'
    # slight non-linearity: solved, but reported (and the sigmas say so).
    weak = adjust(make_block(np.random.default_rng(2), n_points=300, n_gcp=1).problem, L2)
    assert weak.weak_parameters and max(b.sigmas.max() for b in weak.bias) > 10.0
    good = adjust(make_block(np.random.default_rng(2), n_points=300, n_gcp=8).problem, L2)
    assert good.weak_parameters == ()


def test_start_outside_the_rpc_domain_is_named_or_left_out(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Before: a tie point starting 100 km up (outside every image's RPC ground domain) made every
    # trial step's cost unevaluable; LM damped until its step test reported convergence after
    # 0 iterations, the biases at their start.
    blk = make_block(np.random.default_rng(7), n_points=80, n_gcp=6)
    p = blk.problem
    gq = p.gcp.point_index
    tie = int(np.setdiff1d(p.observations.point_index, gq)[0])
    far = p.points_enu0.copy()
    far[tie, 2] += 1e5
    with pytest.raises(UnderconstrainedError, match=rf"1 point\(s\) cannot be solved.*{p.point_names[tie]} \(\d+ of \d+\)"):  # fmt: skip
        adjust(p.replace(points_enu0=far), L2)
    # only where a solve starts: evaluating a state (a session's result) is not refused
    from blockgraph.solvers.adjust import BlockState, RpcObjective

    obj = RpcObjective(p, L2.robust.final)
    obj.linearize(BlockState(np.concatenate(p.thetas0), far))
    # A GCP starting there: its rays are left out (and said so) until its prior has pulled it
    # back into the domain; the solution is the one from the usual start.
    ref = adjust(p, L2)
    g = int(gq[0])
    far = p.points_enu0.copy()
    far[g, 2] += 1e5
    with caplog.at_level("WARNING", logger="blockgraph.solvers.adjust"):
        res = adjust(p.replace(points_enu0=far), L2)
    assert "cannot be evaluated at the start" in caplog.text
    assert res.iterations > 0 and res.converged
    assert np.abs(np.concatenate(res.thetas) - np.concatenate(ref.thetas)).max() < 1e-6
    assert np.abs(res.points_enu - ref.points_enu).max() < 1e-5


def test_rows_outside_the_domain_at_the_start_do_not_stall_the_solve() -> None:
    # A tie point outside one image's RPC ground domain (a crop RPC's small validity box) while
    # its other rays see it. Before: every trial step had that row unevaluable, so every step
    # was rejected and LM reported convergence after 0 iterations at the start.
    from dataclasses import replace

    blk = make_block(np.random.default_rng(7), n_points=80, n_gcp=6, views=3)
    p = blk.problem
    obs = p.observations
    lon, lat, h = obs.frame.geodetic_from_enu(p.points_enu0)
    m0 = obs.images[0].model
    ln, la, hn = m0.normalise_ground(lon, lat, h)
    ext = np.max(np.abs(np.column_stack([ln, la, hn])), axis=1)
    seen0 = np.unique(obs.point_index[obs.image_index == 0])
    ties = np.setdiff1d(seen0, p.gcp.point_index)
    order = ties[np.argsort(ext[ties])]
    j = int(order[-1])  # the tie point farthest out in image 0's normalised ground coordinates
    others = np.setdiff1d(seen0, [j])
    lim = 0.5 * (ext[j] + ext[others].max())
    assert np.sum(obs.point_index == j) >= 3
    images = list(obs.images)
    images[0] = replace(images[0], model=replace(m0, domain_limit=float(lim)))
    small = replace(obs, images=tuple(images))
    res = adjust(p.replace(observations=small), L2)
    # the same as the block without that row
    k = np.flatnonzero((obs.point_index == j) & (obs.image_index == 0))
    keep = np.ones(obs.size, dtype=bool)
    keep[k] = False
    without = RpcReprojection(
        obs.frame, small.images, obs.groups, obs.image_index[keep], obs.point_index[keep],
        obs.uv_px[keep], obs.sigma_px[keep],
    )  # fmt: skip
    ref = adjust(p.replace(observations=without), L2)
    assert res.iterations > 0 and res.converged
    assert np.abs(np.concatenate(res.thetas) - np.concatenate(ref.thetas)).max() < 1e-6


def test_a_row_entering_the_domain_is_optimised_before_convergence() -> None:
    # Found in review: a start 0.1 mm outside a crop RPC's box, next to the optimum, with a 30 px
    # blunder on that row — the step that brought the row in was measured without it and passed
    # the cost test: COST_CONVERGED after 1 iteration, 3 m and 5 px from the optimum.
    from dataclasses import replace

    blk = make_block(np.random.default_rng(7), n_points=80, n_gcp=6, views=3)
    p = blk.problem
    obs = p.observations
    seen0 = np.unique(obs.point_index[obs.image_index == 0])
    ties = np.setdiff1d(seen0, p.gcp.point_index)
    m0 = obs.images[0].model

    def ext(pts: np.ndarray) -> np.ndarray:
        lon, lat, h = obs.frame.geodetic_from_enu(np.atleast_2d(pts))
        return np.max(np.abs(np.column_stack(m0.normalise_ground(lon, lat, h))), axis=1)

    j = int(ties[np.argmax(ext(p.points_enu0)[ties])])
    k = int(np.flatnonzero((obs.point_index == j) & (obs.image_index == 0))[0])
    uv = obs.uv_px.copy()
    uv[k, 0] += 30.0
    # the optimum without the row; the solve starts there with the point 0.1 mm outward, just
    # outside image 0's (crop) box, which the optimum without the row lies just inside
    keep = np.ones(obs.size, dtype=bool)
    keep[k] = False
    without = RpcReprojection(obs.frame, obs.images, obs.groups, obs.image_index[keep], obs.point_index[keep], uv[keep], obs.sigma_px[keep])  # fmt: skip
    ref0 = adjust(p.replace(observations=without), L2)
    x = ref0.points_enu[j]
    grad = np.array([(ext(x + 1e-3 * e)[0] - ext(x)[0]) / 1e-3 for e in np.eye(3)])
    start = x + 1e-4 * grad / np.linalg.norm(grad)
    images = list(obs.images)
    images[0] = replace(images[0], model=replace(m0, domain_limit=float(0.5 * (ext(x)[0] + ext(start)[0]))))  # fmt: skip
    crop = RpcReprojection(obs.frame, tuple(images), obs.groups, obs.image_index, obs.point_index, uv, obs.sigma_px)  # fmt: skip
    pts0 = ref0.points_enu.copy()
    pts0[j] = start
    res = adjust(p.replace(observations=crop, points_enu0=pts0, thetas0=list(ref0.thetas)), L2)
    full = adjust(p.replace(observations=crop), L2)
    assert res.final_cost == pytest.approx(full.final_cost, rel=1e-9)
    assert np.abs(res.points_enu[j] - full.points_enu[j]).max() < 1e-6

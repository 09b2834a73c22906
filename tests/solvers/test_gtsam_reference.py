"""Independent references: GTSAM's own LM on the CustomFactor graph, GTSAM elimination of the full
linear system, and a dense inverse of the full normal matrix for the covariance."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from blockgraph.factors.bias import BiasModel
from blockgraph.factors.robust import RobustSchedule
from blockgraph.graphs.graph import build_graph, state_from_values
from blockgraph.graphs.linear import jacobian_factor_graph, vector_values_to_arrays
from blockgraph.solvers.adjust import BlockState, RpcObjective, SolverOptions, adjust
from blockgraph.solvers.covariance import posterior_covariance
from blockgraph.solvers.lm import LMOptions
from blockgraph.solvers.schur import damped_step
from tests.solvers.synthetic_block import make_block

TIGHT = SolverOptions(
    robust=RobustSchedule.none(),
    lm=LMOptions(max_iterations=100, ftol=1e-15, xtol=1e-12, gtol=1e-12),
)


def _small_block():
    return make_block(
        np.random.default_rng(31),
        n_scenes=1,
        views=3,
        n_points=25,
        n_gcp=5,
        bias_model=BiasModel.AFFINE,
    )


def test_gtsam_lm_on_custom_factor_graph_reaches_the_same_optimum() -> None:
    blk = _small_block()
    prob = blk.problem.replace(bias_prior=None)
    ours = adjust(prob, TIGHT)
    graph, values = build_graph(prob)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-15)
    params.setAbsoluteErrorTol(1e-15)
    params.setMaxIterations(200)
    out = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    thetas, pts = state_from_values(out, len(prob.groups), prob.n_points)
    obs = prob.observations
    pred_gtsam = obs.predict(pts, thetas, jacobians=False).predicted_px
    pred_ours = obs.predict(ours.points_enu, ours.thetas, jacobians=False).predicted_px
    assert np.max(np.abs(pred_gtsam - pred_ours)) <= 1e-6
    # same cost: GTSAM's error is ½ Σ whitened² as ours
    assert abs(graph.error(out) - ours.final_cost) <= 1e-9 * ours.final_cost


def test_schur_step_equals_gtsam_elimination_of_full_linear_system() -> None:
    blk = _small_block()
    prob = blk.problem
    obj = RpcObjective(prob, RobustSchedule.none().final)
    state = BlockState(np.concatenate(prob.thetas0), prob.points_enu0)
    neq = obj.linearize(state)
    step = damped_step(neq, 0.0)
    fams = obj.families(state)
    gfg = jacobian_factor_graph(fams)
    d_b, d_p = vector_values_to_arrays(gfg.optimize(), prob.block_dims, prob.n_points)
    np.testing.assert_allclose(step.d_b, d_b, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(step.d_p, d_p, rtol=1e-7, atol=1e-7)


def test_covariance_equals_dense_inverse_of_full_normal_matrix() -> None:
    blk = _small_block()
    res = adjust(blk.problem, SolverOptions(robust=RobustSchedule.none(), scale_covariance=False))
    prob = blk.problem
    obj = RpcObjective(prob, RobustSchedule.none().final)
    state = BlockState(np.concatenate(res.thetas), res.points_enu)
    fams = obj.families(state)
    nb, jn = sum(prob.block_dims), prob.n_points
    off = np.concatenate([[0], np.cumsum(prob.block_dims)])
    rows = []
    for f in fams:
        for k in range(f.size):
            a = np.zeros((f.dim, nb + 3 * jn))
            if f.jac_block is not None:
                b = f.block_index[k]
                a[:, off[b] : off[b + 1]] = f.jac_block[k]
            if f.jac_point is not None:
                j = f.point_index[k]
                a[:, nb + 3 * j : nb + 3 * j + 3] = f.jac_point[k]
            rows.append(a)
    jac = np.vstack(rows)
    cov = np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(res.bias_covariance, cov[:nb, :nb], rtol=1e-6, atol=1e-12)
    for j in range(jn):
        np.testing.assert_allclose(
            res.points_cov_enu[j],
            cov[nb + 3 * j : nb + 3 * j + 3, nb + 3 * j : nb + 3 * j + 3],
            rtol=1e-6,
            atol=1e-10,
        )
    neq = obj.linearize(state)
    assert posterior_covariance(neq, 2.0).bias == pytest.approx(2.0 * cov[:nb, :nb], rel=1e-6)


def test_mixed_bias_models_and_shared_group_match_dense_references() -> None:
    # Groups of different dimensions (padded internally) and a group shared by two images with
    # overlapping points (duplicate (block, point) pairs): Schur step vs GTSAM's elimination of
    # the full linear system, covariance vs the dense inverse.
    from blockgraph.factors.bias import BiasGroup
    from blockgraph.factors.rpc_reprojection import RpcImage, RpcReprojection
    from blockgraph.graphs.problem import RpcBlockProblem

    blk = make_block(np.random.default_rng(41), n_scenes=2, views=2, n_points=40, n_gcp=6)
    p = blk.problem
    obs = p.observations
    fr = obs.groups[0].frame
    groups = (
        BiasGroup("strip", BiasModel.AFFINE, fr),
        BiasGroup("v1s0", BiasModel.SHIFT, fr),
        BiasGroup("v1s1", BiasModel.POLY2, fr),
    )
    images = (
        RpcImage(obs.images[0].model, 0),
        RpcImage(obs.images[1].model, 1),
        RpcImage(obs.images[2].model, 0, (0.0, 5400.0)),
        RpcImage(obs.images[3].model, 2),
    )
    new = RpcReprojection(
        obs.frame, images, groups, obs.image_index, obs.point_index, obs.uv_px, obs.sigma_px
    )
    thetas = (np.full(6, 0.3), np.full(2, -0.2), np.full(12, 0.1))
    prob = RpcBlockProblem(new, p.point_names, p.points_enu0, thetas, p.gcp)
    obj = RpcObjective(prob, RobustSchedule.none().final)
    state = BlockState(np.concatenate(thetas), prob.points_enu0)
    neq = obj.linearize(state)
    assert neq.structure.pmax == 12 and neq.structure.n_u < sum(
        f.size
        for f in obj.families(state)
        if f.block_index is not None and f.point_index is not None
    )
    step = damped_step(neq, 0.0)
    d_b, d_p = vector_values_to_arrays(
        jacobian_factor_graph(obj.families(state)).optimize(), prob.block_dims, prob.n_points
    )
    np.testing.assert_allclose(step.d_b, d_b, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(step.d_p, d_p, rtol=1e-7, atol=1e-7)
    cov = posterior_covariance(neq)
    h = np.zeros((sum(prob.block_dims) + 3 * prob.n_points,) * 2)
    off = np.concatenate([[0], np.cumsum(prob.block_dims)])
    nb = off[-1]
    for f in obj.families(state):
        for k in range(f.size):
            a = np.zeros((f.dim, h.shape[0]))
            if f.jac_block is not None:
                a[:, off[f.block_index[k]] : off[f.block_index[k] + 1]] = f.jac_block[k]
            if f.jac_point is not None:
                a[:, nb + 3 * f.point_index[k] : nb + 3 * f.point_index[k] + 3] = f.jac_point[k]
            h += a.T @ a
    full = np.linalg.inv(h)
    np.testing.assert_allclose(cov.bias, full[:nb, :nb], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(cov.points[5], full[nb + 15 : nb + 18, nb + 15 : nb + 18], rtol=1e-6)


def test_isam2_takes_the_numpy_linearisation_as_linear_container_factors() -> None:
    # Issue 6's route: pre-linearised factors in iSAM2 instead of Python callbacks. One update
    # from the linearisation point must land on the Gauss-Newton step of the Schur solver.
    from blockgraph.graphs.graph import values_from_state

    blk = _small_block()
    prob = blk.problem
    obj = RpcObjective(prob, RobustSchedule.none().final)
    state = BlockState(np.concatenate(prob.thetas0), prob.points_enu0)
    neq = obj.linearize(state)
    step = damped_step(neq, 0.0)
    values = values_from_state(obj.thetas(state.theta), state.points_enu)
    gfg = jacobian_factor_graph(obj.families(state))
    graph = gtsam.NonlinearFactorGraph()
    for i in range(gfg.size()):
        graph.add(gtsam.LinearContainerFactor(gfg.at(i), values))
    isam = gtsam.ISAM2()
    isam.update(graph, values)
    thetas, pts = state_from_values(isam.calculateEstimate(), len(prob.groups), prob.n_points)
    np.testing.assert_allclose(np.concatenate(thetas), state.theta + step.d_b, atol=1e-7)
    np.testing.assert_allclose(pts, state.points_enu + step.d_p, atol=1e-6)

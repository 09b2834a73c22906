"""solver_scaling compares solvers at the same optimum (review 10; a 1k-observation block, no
timing): its numpy-Schur reference and its scipy baseline, stopped by a rule as strong as
blockgraph's, reach blockgraph's optimum."""

from __future__ import annotations

import numpy as np

from tests.bench_modules import load_benchmark


def test_solver_scaling_baselines_reach_blockgraphs_optimum() -> None:
    ss = load_benchmark("solver_scaling")
    prob = ss.build(1000)
    res = ss.adjust(
        prob, ss.SolverOptions(robust=ss.RobustSchedule.none(), compute_covariance=False)
    )
    pred = ss._pred(prob, np.concatenate(res.thetas), res.points_enu)
    # the stopping rule is blockgraph's (LMOptions), not a stricter one
    assert ss.SCIPY_TOL == {"ftol": 1e-10, "xtol": 1e-10, "gtol": 1e-10}
    th, pts, cost, _ = ss.numpy_schur_reference(prob)
    dpx = float(np.max(np.abs(ss._pred(prob, th, pts) - pred)))
    assert ss.same_optimum(dpx, cost, res.final_cost), (dpx, cost, res.final_cost)
    th, pts, cost, nfev = ss.scipy_reference(prob)
    dpx = float(np.max(np.abs(ss._pred(prob, th, pts) - pred)))
    assert ss.same_optimum(dpx, cost, res.final_cost), (dpx, cost, res.final_cost)
    assert dpx < 1e-4 and nfev >= 2

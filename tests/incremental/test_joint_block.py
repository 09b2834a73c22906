"""Joint satellite + UAV graph on the benchmark's simulated scenario (small): truth-based checks."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.robust import RobustLoss, RobustSchedule
from blockgraph.graphs.joint_block import JointBlock, marginal_point_priors, solve_joint
from blockgraph.solvers.adjust import SolverOptions, adjust
from tests.bench_modules import load_benchmark


@pytest.fixture(scope="module")
def scenario():
    jbm = load_benchmark("joint_block")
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


# ---------------------------------------------------------------- robust joint solve (blunders)
@pytest.fixture(scope="module")
def blunders():
    """RTK UAV (3 UAV GCPs), 4 satellite GCPs; clean and blundered, each solved L2 and robust."""
    jbm = load_benchmark("joint_block")
    d = jbm.build(seed=7, n_patch=120, n_sat_gcps=4)
    db, truth = jbm.inject_blunders(d)
    out = {"jbm": jbm, "clean": d, "blundered": db, "truth": truth}
    for label, data in (("clean", d), ("blundered", db)):
        jb = JointBlock(data["problem"], data["uav"])
        out[label, "l2"] = solve_joint(jb, robust="l2")
        out[label, "robust"] = solve_joint(jb)
    return out


def test_robust_joint_flags_the_blunders_of_both_parts(blunders) -> None:
    b, truth = blunders, blunders["truth"]
    jr = b["blundered", "robust"]
    assert jr.converged
    assert [s.loss for s in jr.stages] == [RobustLoss.L2, RobustLoss.HUBER, RobustLoss.TUKEY]
    n_rpc = jr.rpc_outliers.size
    rows = truth["rpc_rows"]
    assert 0.02 * n_rpc <= rows.size <= 0.04 * n_rpc  # a few % of the satellite rows, 20-50 px
    assert np.count_nonzero(jr.rpc_outliers[rows]) >= 0.9 * rows.size
    false = np.count_nonzero(jr.rpc_outliers) - np.count_nonzero(jr.rpc_outliers[rows])
    assert false <= 0.02 * n_rpc  # (clean: the same solve flags ~0.5 % of the rows)
    # the GPS jump, the bad UAV GCP and the bad satellite GCP: flagged, and nothing else of theirs
    assert np.flatnonzero(jr.gps_outliers).tolist() == truth["gps"].tolist()
    assert np.flatnonzero(jr.uav_gcp_outliers).tolist() == truth["uav_gcp"].tolist()
    assert np.flatnonzero(jr.sat_gcp_outliers).tolist() == truth["sat_gcp"].tolist()
    assert jr.gps_norms[truth["gps"][0]] > 50  # the 10 m jump at 5 / 10 cm sigma is rejected ...
    assert np.nanmax(np.delete(jr.gps_norms, truth["gps"])) < 4.685  # ... the other GPS kept
    assert np.count_nonzero(jr.uav_obs_outliers) <= 0.01 * np.count_nonzero(np.isfinite(jr.uav_obs_norms))  # fmt: skip
    # weights: the flagged rows are rejected (Tukey weight 0), the clean ones kept
    assert np.all(jr.rpc_weights[jr.rpc_outliers] == 0.0)
    assert np.median(jr.rpc_weights[~jr.rpc_outliers]) > 0.9
    # the clean block: robust flags only a few rows, L2 (the schedule's rule) none
    clean = b["clean", "robust"].n_outliers
    assert (
        clean["rpc"] <= 0.01 * n_rpc and clean["gps"] == clean["uav_gcp"] == clean["sat_gcp"] == 0
    )
    assert sum(b["blundered", "l2"].n_outliers.values()) == 0


def test_robust_joint_check_rmse_stays_near_clean_while_l2_is_corrupted(blunders) -> None:
    b = blunders
    jbm = b["jbm"]
    rmse = {k: jbm.check_rmse(b[k[0]], b[k].theta) for k in b if isinstance(k, tuple)}
    assert rmse["clean", "robust"] < 1.15 * rmse["clean", "l2"]
    assert rmse["blundered", "robust"] < 1.25 * rmse["clean", "robust"]
    assert rmse["blundered", "l2"] > 3.0 * rmse["clean", "l2"]
    assert rmse["blundered", "l2"] > 3.0 * rmse["blundered", "robust"]
    # the posterior covariance at the final (Tukey) stage: finite, symmetric, positive definite;
    # larger than the clean block's (one of the 4 satellite GCPs is rejected) but of its order
    cov, cov0 = b["blundered", "robust"].bias_covariance, b["clean", "robust"].bias_covariance
    assert np.isfinite(cov).all() and np.allclose(cov, cov.T)
    assert np.linalg.eigvalsh(cov).min() > 0
    assert 1.0 < np.trace(cov) / np.trace(cov0) < 3.0


def test_every_stage_decreases_its_cost(blunders) -> None:
    for key in (("clean", "robust"), ("blundered", "robust"), ("blundered", "l2")):
        for s in blunders[key].stages:
            assert s.final_cost <= s.initial_cost and s.termination.converged


def test_l2_option_spellings_agree_and_flag_nothing(scenario) -> None:
    _, d = scenario
    jb = JointBlock(d["problem"], d["uav"])
    ref = solve_joint(jb, robust=RobustSchedule.none())
    assert len(ref.stages) == 1 and ref.converged
    for spelling in ("l2", "none", RobustLoss.L2):
        jr = solve_joint(jb, robust=spelling)
        np.testing.assert_allclose(jr.theta, ref.theta, atol=1e-9)
    assert sum(ref.n_outliers.values()) == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"robust": "cauchy"},
        {"robust": 3},
        {"max_iterations": 0},
        {"max_iterations": 2.5},
        {"tol": -1.0},
        {"stage_ftol": float("nan")},
    ],
)
def test_solve_joint_rejects_bad_options(scenario, kwargs) -> None:
    _, d = scenario
    with pytest.raises(InvalidInputError):
        solve_joint(JointBlock(d["problem"], d["uav"]), **kwargs)


def test_solve_joint_needs_a_joint_block(scenario) -> None:
    _, d = scenario
    with pytest.raises(InvalidInputError, match="JointBlock"):
        solve_joint(d["problem"])  # type: ignore[arg-type]


def test_step_control_reaches_the_optimum_from_a_poor_uav_start(scenario) -> None:
    """UAV poses 10° / 30 m and points 5 m off: plain Gauss-Newton (the solver before step
    control) does not converge from here (measured: 20 iterations, biases 7 px off); the damped
    solve reaches the same optimum as from the good start, every accepted step lowering the cost."""
    import gtsam

    _, d = scenario
    u = d["uav"]
    ref = solve_joint(JointBlock(d["problem"], u), robust="l2")
    rng = np.random.default_rng(1)
    rot = np.array([gtsam.Rot3.Expmap(rng.normal(0, np.radians(10), 3)).matrix() @ r for r in u.world_from_cam_rotation])  # fmt: skip
    cen = u.centre_enu + rng.normal(0, 30, u.centre_enu.shape)
    pts = u.points_enu + rng.normal(0, 5, u.points_enu.shape)
    jr = solve_joint(JointBlock(d["problem"], u.with_poses(rot, cen, pts)), robust="l2")
    assert jr.converged and jr.stages[0].final_cost < jr.stages[0].initial_cost
    assert jr.final_cost == pytest.approx(ref.final_cost, rel=1e-8)
    np.testing.assert_allclose(jr.theta, ref.theta, atol=1e-5)
    np.testing.assert_allclose(jr.bias_covariance, ref.bias_covariance, rtol=1e-4, atol=1e-10)


def test_robust_uav_only_solve_for_the_two_step_baseline(blunders) -> None:
    """marginal_point_priors(robust=...) runs the UAV schedule with GTSAM robust noise models:
    with the GPS jump and the bad UAV GCP its points are closer to the truth than L2's."""
    b = blunders
    d = b["blundered"]
    jp, true = d["patch"], d["true_patch_enu"]
    err = {}
    for rob in ("l2", None):
        pri = marginal_point_priors(d["uav"], jp, robust=rob)
        where = {int(j): q for q, j in enumerate(jp)}
        q = np.array([where[int(j)] for j in pri.point_index])  # the patch points the UAV fixes
        assert pri.point_index.size > 0.9 * jp.size
        err[rob] = float(np.sqrt(np.mean(np.sum((pri.points_enu - true[q]) ** 2, axis=1))))
    assert err[None] < 0.5 * err["l2"]
    with pytest.raises(InvalidInputError):
        marginal_point_priors(d["uav"], jp, robust="cauchy")


@pytest.mark.parametrize("loss", [RobustLoss.L2, RobustLoss.HUBER, RobustLoss.TUKEY])
def test_gtsam_robust_error_is_the_numpy_rho(loss) -> None:
    """The joint cost adds GTSAM's robust ``error`` (UAV) and numpy's ``Σ rho`` (RPC): one
    objective only if both are the same function of the whitened norm."""
    import gtsam

    from blockgraph.factors.frame import robust_noise
    from blockgraph.factors.robust import HUBER_C, TUKEY_C, robust_rho

    c = HUBER_C if loss is RobustLoss.HUBER else TUKEY_C
    noise = robust_noise(gtsam.noiseModel.Isotropic.Sigma(3, 0.5), loss, c)
    f = gtsam.PriorFactorPoint3(1, np.zeros(3), noise)
    for s in (0.3, 1.0, 2.5, 4.0, 7.0):
        v = gtsam.Values()
        v.insert(1, np.array([0.5 * s, 0.0, 0.0]))
        assert f.error(v) == pytest.approx(float(robust_rho(loss, s, c)), rel=1e-12)


def test_priors_kept_l2_absorb_their_blunders(blunders) -> None:
    """robust_gps=False, robust_gcp=False: the GPS and GCP priors stay L2, so the GPS jump and the
    bad GCPs are fitted (their rays rejected instead) and the satellite bias is corrupted."""
    b, truth = blunders, blunders["truth"]
    db = b["blundered"]
    jr = solve_joint(JointBlock(db["problem"], db["uav"]), robust_gps=False, robust_gcp=False)
    assert not jr.gps_outliers.any() and not jr.sat_gcp_outliers.any()
    assert not jr.uav_gcp_outliers.any()
    jumped = db["uav"].obs_image == truth["gps"][0]
    assert np.count_nonzero(jr.uav_obs_outliers[jumped]) >= 3  # the image's rays go instead
    jbm = b["jbm"]
    rmse = jbm.check_rmse(db, jr.theta)
    assert rmse > 3.0 * jbm.check_rmse(db, b["blundered", "robust"].theta)

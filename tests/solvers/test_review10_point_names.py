"""The posterior covariance names the points it finds undetermined, and says why when the robust
loss left them so (review 10, defect 2). Before: covariance.py called ``reduce(neq, 0.0)``
without the point names: ``adjust satellite --image-sigma 0.001`` ended "2 ground point(s) are
not determined by their observations and priors ...: point 2, point 3" — GCPs whose priors the
Tukey loss had rejected, which the message did not say."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.factors.bias import BiasModel
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.robust import RobustSchedule
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.solvers.adjust import BlockState, RpcObjective, SolverOptions, adjust
from blockgraph.solvers.covariance import posterior_covariance
from tests.solvers.synthetic_block import make_block, subset_problem


def _one_image(sigma_px: float, survey_noise_m: float) -> RpcBlockProblem:
    """Six GCPs in one image (one ray and a prior each, as a single-scene GCP table), their
    surveys ``survey_noise_m`` off, the marks at ``sigma_px``."""
    sb = make_block(np.random.default_rng(1), n_scenes=1, views=2, n_points=60, n_gcp=6, bias_model=BiasModel.SHIFT)  # fmt: skip
    p1, _ = subset_problem(sb.problem, sb.problem.observations.image_index == 0)
    o, g = p1.observations, p1.gcp
    assert g is not None and g.size == 6 and p1.n_points == 6
    off = np.random.default_rng(2).normal(scale=survey_noise_m, size=g.points_enu.shape)
    gcp = GroundPrior(g.point_index, g.points_enu + off, g.sigma_xy_m, g.sigma_h_m)
    return RpcBlockProblem.one_group_per_image(
        o.frame, [o.images[0].model], BiasModel.SHIFT, o.image_index, o.point_index, o.uv_px,
        sigma_px, p1.points_enu0, p1.point_names, gcp,
    )  # fmt: skip


def test_posterior_covariance_names_an_undetermined_point() -> None:
    prob = make_block(np.random.default_rng(0), n_points=60, n_gcp=4).problem
    obj = RpcObjective(prob, RobustSchedule.none().final)
    neq = obj.linearize(BlockState(np.concatenate(prob.thetas0), prob.points_enu0))
    h = neq.h_pp.copy()
    j = 5
    h[j] = np.diag([1.0, 1.0, 0.0])  # no information on one axis
    with pytest.raises(UnderconstrainedError, match=rf"1 ground point\(s\) are not determined .*: {prob.point_names[j]}$"):  # fmt: skip
        posterior_covariance(dataclasses.replace(neq, h_pp=h), point_names=prob.point_names)


def test_points_whose_priors_the_robust_loss_rejected_are_named_with_the_reason() -> None:
    prob = _one_image(sigma_px=0.001, survey_noise_m=2.0)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust(prob)  # L2 -> Huber -> Tukey: Tukey rejects the priors the exact marks contradict
    msg = str(exc.value)
    names = [n for n in prob.point_names if f" {n}" in msg]
    assert msg.startswith("at the solution, ") and f"{len(names)} ground point(s) are no longer determined" in msg  # fmt: skip
    assert names and "point 0" not in msg and "point 1," not in msg
    assert f"rejected 0 of 6 image observations and {len(names)} of 6 GCP priors" in msg
    assert set(exc.value.free) == {f"{n}.{c}" for n in names for c in "ENU"}
    # without the robust loss the same block solves (nothing rejected: nothing undetermined)
    res = adjust(prob, SolverOptions(robust=RobustSchedule.none()))
    assert np.isfinite(res.points_sigma_enu).all()


def test_a_point_undetermined_by_its_geometry_keeps_the_plain_message(monkeypatch) -> None:
    """Review 10b: the robust-rejection explanation was given whenever the block had any rejected
    observation or prior; it needs the named points' own rays or priors rejected."""
    import blockgraph.solvers.adjust as adjust_mod

    prob = _one_image(sigma_px=0.001, survey_noise_m=2.0)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust(prob)
    rejected = {f.rsplit(".", 1)[0] for f in exc.value.free}
    kept = next(n for n in prob.point_names if n not in rejected)
    plain = f"1 ground point(s) are not determined by their observations and priors: {kept}"

    def fake(*_a, **_k):
        raise UnderconstrainedError(plain, free=[f"{kept}.{c}" for c in "ENU"])

    monkeypatch.setattr(adjust_mod, "posterior_covariance", fake)
    with pytest.raises(UnderconstrainedError) as exc2:
        adjust(prob)
    assert str(exc2.value) == plain  # its own rays and prior kept their weights

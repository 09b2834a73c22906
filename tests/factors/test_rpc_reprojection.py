"""RPC reprojection factor: Jacobians vs finite differences, GTSAM adapter vs numerical_derivative."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

from blockgraph.factors.bias import BiasModel
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.rpc_reprojection import rpc_custom_factor
from blockgraph.graphs.keys import bias_key, point_key
from tests.solvers.synthetic_block import make_block


@pytest.mark.parametrize("model", list(BiasModel))
def test_vectorised_jacobians_match_finite_differences(model: BiasModel) -> None:
    rng = np.random.default_rng(11)
    blk = make_block(rng, n_points=40, n_gcp=0, bias_model=model, init="truth")
    obs = blk.problem.observations
    pts, th = (
        blk.points_true,
        [t * 3.0 for t in blk.theta_true],
    )  # large biases exercise dΔ/d(col,row)
    pred = obs.predict(pts, th)
    assert pred.jac_point_px is not None and pred.jac_theta is not None
    eps = 0.05  # m
    for a in range(3):
        d = np.zeros_like(pts)
        d[:, a] = eps
        fd = (
            obs.predict(pts + d, th, jacobians=False).predicted_px
            - obs.predict(pts - d, th, jacobians=False).predicted_px
        ) / (2 * eps)
        np.testing.assert_allclose(pred.jac_point_px[:, :, a], fd, rtol=1e-6, atol=1e-8)
    sel, jt = pred.jac_theta[model]
    g = obs.group_index[sel]
    for q in range(model.n_params):
        plus = [t.copy() for t in th]
        minus = [t.copy() for t in th]
        for t in plus:
            t[q] += 1e-3
        for t in minus:
            t[q] -= 1e-3
        fd = (
            obs.predict(pts, plus, jacobians=False).predicted_px
            - obs.predict(pts, minus, jacobians=False).predicted_px
        ) / 2e-3
        np.testing.assert_allclose(jt[:, :, q], fd[sel], atol=1e-7)
    assert g.shape == sel.shape
    # whitened family: r = (z - h)/sigma, J = -dh/dx / sigma
    fam = obs.linearize(pts, th)[0]
    np.testing.assert_allclose(
        fam.residual, (obs.uv_px - pred.predicted_px) / obs.sigma_px[:, None]
    )
    np.testing.assert_allclose(fam.jac_point, -pred.jac_point_px / obs.sigma_px[:, None, None])


def test_rpc_stage_one_pass_equals_image_by_image(monkeypatch) -> None:
    """Few rows per image go through one vectorised RPC pass (project_many), many image by image:
    both give the same image coordinates, Jacobians and validity."""
    import blockgraph.factors.rpc_reprojection as rr

    rng = np.random.default_rng(3)
    blk = make_block(rng, n_points=120, n_gcp=0, init="truth")
    obs = blk.problem.observations
    pts = blk.points_true.copy()
    pts[0, 2] = 1e7  # out of every RPC's domain
    out = []
    for per_image in (0, 10**9):
        monkeypatch.setattr(rr, "SMALL_ROWS_PER_IMAGE", per_image)
        out.append(obs.project_rpc(pts))
    (c0, v0, j0), (c1, v1, j1) = out
    np.testing.assert_array_equal(v0, v1)
    assert not v0[obs.point_index == 0].any() and v0.sum() > 0.9 * obs.size
    np.testing.assert_allclose(c1[v1], c0[v0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(j1[v1], j0[v0], rtol=1e-12, atol=1e-9)


def test_custom_factor_jacobians_match_gtsam_numerical_derivative() -> None:
    rng = np.random.default_rng(5)
    blk = make_block(rng, n_points=20, n_gcp=0, bias_model=BiasModel.POLY2, init="truth")
    obs = blk.problem.observations
    for k in (0, 7, 15):
        i, j = int(obs.image_index[k]), int(obs.point_index[k])
        im = obs.images[i]
        fac = rpc_custom_factor(
            im, obs.groups[im.group], obs.frame, obs.uv_px[k], 0.5, bias_key(im.group), point_key(j)
        )
        theta = blk.theta_true[im.group] * 2.0
        x = blk.points_true[j] + 3.0

        def h(th: np.ndarray, p: np.ndarray, fac=fac, grp=im.group, j=j) -> np.ndarray:
            v = gtsam.Values()
            v.insert(bias_key(grp), th)
            v.insert(point_key(j), gtsam.Point3(*p))
            return fac.unwhitenedError(v)

        values = gtsam.Values()
        values.insert(bias_key(im.group), theta)
        values.insert(point_key(j), gtsam.Point3(*x))
        lin = fac.linearize(values)
        a, _ = lin.jacobian()
        a = a * 0.5  # de-whiten (sigma 0.5 px); columns in key order (bias, point)
        assert list(lin.keys()) == [bias_key(im.group), point_key(j)]
        a_theta, a_point = a[:, : theta.size], a[:, theta.size :]
        np.testing.assert_allclose(
            a_theta, numericalDerivative21(h, theta, x, delta=1e-4), atol=1e-6
        )
        np.testing.assert_allclose(
            a_point, numericalDerivative22(h, theta, x, delta=1e-2), rtol=1e-5, atol=1e-6
        )
        # same residual as the vectorised path (opposite sign convention: h - z vs z - h)
        r = obs.residual_px(np.tile(x, (blk.points_true.shape[0], 1)), [theta] * len(obs.groups))[k]
        np.testing.assert_allclose(fac.unwhitenedError(values), -r, atol=1e-9)


def test_ground_prior_residual_and_gtsam_factor() -> None:
    pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    gp = GroundPrior(np.array([1]), np.array([[4.5, 5.0, 5.0]]), 0.5, 2.0)
    fam = gp.linearize(pts)
    np.testing.assert_allclose(fam.residual, [[1.0, 0.0, -0.5]])
    np.testing.assert_allclose(fam.jac_point[0], -np.diag([2.0, 2.0, 0.5]))
    f = gp.gtsam_factors(point_key)[0]
    v = gtsam.Values()
    v.insert(point_key(1), gtsam.Point3(*pts[1]))
    assert f.error(v) == pytest.approx(0.5 * float(np.sum(fam.residual**2)))

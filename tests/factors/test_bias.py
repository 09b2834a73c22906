"""Bias models: basis, parameter names, Jacobians vs finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.bias import BiasFrame, BiasModel, bias_basis, evaluate_bias


def test_parameter_names_and_counts() -> None:
    assert BiasModel.SHIFT.param_names == ("a0", "b0")
    assert BiasModel.SHIFT_DRIFT.param_names == ("a0", "a2", "b0", "b2")
    assert BiasModel.AFFINE.param_names == ("a0", "a1", "a2", "b0", "b1", "b2")
    assert BiasModel.POLY2.n_params == 12
    assert BiasModel.parse("Shift_Drift") is BiasModel.SHIFT_DRIFT
    with pytest.raises(InvalidInputError, match="affine"):
        BiasModel.parse("afine")


def test_affine_matches_grodecki_dial_form() -> None:
    # Δcol = a0 + a1 u + a2 v with u, v normalised by the frame.
    frame = BiasFrame.for_extent(0, 2000, 0, 1000)
    assert (frame.col0_px, frame.row0_px, frame.scale_px) == (1000, 500, 1000)
    cr = np.array([[1500.0, 250.0]])
    theta = np.array([[1.0, 2.0, 3.0, -1.0, -2.0, -3.0]])
    d, _, _ = evaluate_bias(
        BiasModel.AFFINE, frame.col0_px, frame.row0_px, frame.scale_px, cr, theta
    )
    u, v = 0.5, -0.25
    np.testing.assert_allclose(d[0], [1 + 2 * u + 3 * v, -1 - 2 * u - 3 * v])


@pytest.mark.parametrize("model", list(BiasModel))
def test_bias_jacobians_match_finite_differences(model: BiasModel) -> None:
    rng = np.random.default_rng(3)
    n, p = 50, model.n_params
    cr = rng.uniform(0, 4000, (n, 2))
    theta = rng.normal(scale=3.0, size=(n, p))
    f = (2000.0, 2000.0, 2000.0)
    d, d_th, d_cr = evaluate_bias(model, *f, cr, theta)
    assert d_th is not None and d_cr is not None
    eps = 1e-3
    for a in range(2):
        step = np.zeros((n, 2))
        step[:, a] = eps
        fd = (
            evaluate_bias(model, *f, cr + step, theta)[0]
            - evaluate_bias(model, *f, cr - step, theta)[0]
        ) / (2 * eps)
        np.testing.assert_allclose(d_cr[:, :, a], fd, atol=1e-9)
    for q in range(p):
        step = np.zeros((n, p))
        step[:, q] = eps
        fd = (
            evaluate_bias(model, *f, cr, theta + step)[0]
            - evaluate_bias(model, *f, cr, theta - step)[0]
        ) / (2 * eps)
        np.testing.assert_allclose(d_th[:, :, q], fd, atol=1e-9)


def test_basis_shapes() -> None:
    phi, du, dv = bias_basis(BiasModel.POLY2, np.zeros(4), np.ones(4))
    assert phi.shape == du.shape == dv.shape == (4, 6)
    np.testing.assert_allclose(phi[0], [1, 0, 1, 0, 0, 1])


@pytest.mark.parametrize("model", list(BiasModel))
def test_basis_functions_text_is_the_evaluated_basis(model: BiasModel) -> None:
    """report.json's bias_frame.basis (BiasModel.basis_functions) names what bias_basis computes."""
    rng = np.random.default_rng(3)
    u, v = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    phi = bias_basis(model, u, v)[0]
    env = {"u": u, "v": v}
    for q, f in enumerate(model.basis_functions):
        want = np.broadcast_to(eval(f.replace("^", "**"), {}, env), u.shape)  # noqa: S307
        np.testing.assert_allclose(phi[:, q], want, rtol=0, atol=1e-15)

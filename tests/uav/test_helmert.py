"""Helmert (7-parameter similarity): recovery of a known transform, sigmas, check table."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.frames.helmert import (
    Similarity3,
    check_table,
    similarity_closed_form,
    similarity_least_squares,
)


def _rot(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_closed_form_recovers_exact_similarity():
    rng = np.random.default_rng(0)
    truth = Similarity3(3.7, _rot(rng), np.array([250000.0, 2.6e6, 40.0]))
    src = rng.normal(0, 20, (10, 3))
    est = similarity_closed_form(src, truth.apply(src))
    assert est.scale == pytest.approx(truth.scale, rel=1e-12)
    np.testing.assert_allclose(est.rotation, truth.rotation, atol=1e-12)
    np.testing.assert_allclose(est.translation, truth.translation, atol=1e-6)
    np.testing.assert_allclose(est.inverse().apply(truth.apply(src)), src, atol=1e-8)
    comp = truth.compose(truth.inverse())
    np.testing.assert_allclose(comp.rotation, np.eye(3), atol=1e-12)


def test_weighted_least_squares_with_sigmas():
    rng = np.random.default_rng(1)
    truth = Similarity3(0.5, _rot(rng), np.array([10.0, -5.0, 3.0]))
    src = rng.uniform(-200, 200, (40, 3))
    sig = np.tile([0.02, 0.02, 0.05], (40, 1))
    tgt = truth.apply(src) + rng.normal(size=(40, 3)) * sig
    fit = similarity_least_squares(src, tgt, sig)
    assert 0.7 < fit.sigma0 < 1.3
    # Estimates within 4 sigma of truth.
    assert abs(fit.transform.scale - truth.scale) / truth.scale < 4 * fit.sigmas[6]
    assert np.all(np.abs(fit.transform.translation - truth.translation) < 4 * fit.sigmas[:3] + 1e-9)
    dr = fit.transform.rotation @ truth.rotation.T
    angle = np.arccos(np.clip((np.trace(dr) - 1) / 2, -1, 1))
    assert angle < 4 * fit.sigmas[3:6].max()
    np.testing.assert_allclose(fit.residuals, tgt - fit.transform.apply(src), atol=1e-9)


def test_collinear_or_too_few_points_raise():
    with pytest.raises(UnderconstrainedError):
        similarity_closed_form(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(UnderconstrainedError, match="collinear"):
        similarity_closed_form(line, line)


def test_check_table():
    est = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    ref = est + np.array([[0.03, 0.04, -0.1], [0.0, 0.0, 0.2]])
    tab = check_table(["a", "b"], est, ref)
    np.testing.assert_allclose(tab.horizontal_m, [0.05, 0.0])
    np.testing.assert_allclose(tab.vertical_m, [0.1, 0.2])
    assert tab.rmse_plane_m == pytest.approx(np.sqrt(0.05**2 / 2))
    assert tab.rmse_h_m == pytest.approx(np.sqrt((0.01 + 0.04) / 2))
    assert tab.rows()[0]["dE_m"] == pytest.approx(-0.03)  # estimate - reference

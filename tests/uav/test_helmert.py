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
    similarity_robust,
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


@pytest.mark.parametrize("stated", [1.0, 0.5], ids=["true-sigmas", "optimistic-sigmas"])
def test_helmert_sigmas_match_the_scatter_of_the_estimates(stated):
    """Monte Carlo (200 noise draws, seed 7): each parameter's error over its reported sigma has
    a standard deviation in [0.8, 1.25] (1 ± 0.05 expected with 200 draws; measured 0.91–1.05);
    sigmas 10x too large (covariance x 100) or too small would fall outside. Target sigmas
    stated 2x too small (``stated`` 0.5) give sigma0 ~2 and, the covariance being scaled by
    sigma0², the same spread. Errors in the fit's parametrisation: translation, a small rotation
    on the left (R_est = exp([w]) R_true), log of the scale."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    truth = Similarity3(0.5, _rot(rng), np.array([10.0, -5.0, 3.0]))
    src = rng.uniform(-200, 200, (40, 3))
    sig = np.tile([0.02, 0.02, 0.05], (40, 1))
    z, s0 = [], []
    for _ in range(200):
        tgt = truth.apply(src) + rng.normal(size=(40, 3)) * sig
        fit = similarity_least_squares(src, tgt, stated * sig)
        h = fit.transform
        err = np.concatenate(
            [
                h.translation - truth.translation,
                Rotation.from_matrix(h.rotation @ truth.rotation.T).as_rotvec(),
                [np.log(h.scale / truth.scale)],
            ]
        )
        z.append(err / fit.sigmas)
        s0.append(fit.sigma0)
    assert abs(np.mean(s0) * stated - 1.0) < 0.05
    spread = np.std(np.array(z), axis=0)
    assert np.all((0.8 < spread) & (spread < 1.25)), spread.round(3)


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


# COPR kite block (review): 4 GCPs intersected in the SfM model frame and their UTM-derived ENU
# coordinates (Z = 0), sigmas 3 m / 50 m; the second point holds a blundered mark (IMG_0031).
COPR_MODEL = np.array(
    [[0.95471282, -1.07155518, 4.08720613], [2.31624788, -0.3470282, 10.76747702],
     [-0.0660833, -0.28188458, 3.97566133], [-0.43407254, -2.83118319, 4.02403085]]
)  # fmt: skip
COPR_ENU = np.array(
    [[6.54344838, -10.5103216, 0.0], [-0.943289669, -5.33349274, 0.0],
     [6.40999243, -5.46441798, 0.0], [17.7481583, -13.1615936, 0.0]]
)  # fmt: skip


def test_least_squares_keeps_a_positive_scale_and_lowers_the_cost():
    """Gauss-Newton's s (1 + ds) step went to s = -1.6 on these points (InvalidInputError)."""
    sig = np.array([[3.0, 3.0, 50.0]] * 4)
    fit = similarity_least_squares(COPR_MODEL, COPR_ENU, sig)
    assert fit.transform.scale > 0 and np.linalg.det(fit.transform.rotation) == pytest.approx(1.0)

    def cost(h):
        return float((((COPR_ENU - h.apply(COPR_MODEL)) / sig) ** 2).sum())

    start = similarity_closed_form(COPR_MODEL, COPR_ENU, 1.0 / (sig**2).mean(axis=1))
    assert cost(fit.transform) < cost(start)
    # stationary: the gradient of the weighted cost vanishes (no better fit nearby)
    again = similarity_least_squares(COPR_MODEL, fit.transform.apply(COPR_MODEL), sig)
    assert again.sigma0 < 1e-6


def test_robust_fit_rejects_the_blundered_gcp():
    fit, keep = similarity_robust(COPR_MODEL, COPR_ENU, np.array([[3.0, 3.0, 50.0]] * 4))
    assert keep.tolist() == [True, False, True, True]
    assert np.abs(fit.residuals[:, :2]).max() < 1.5  # the other three agree to ~1 m


def test_robust_fit_with_a_blunder_recovers_the_truth():
    rng = np.random.default_rng(3)
    truth = Similarity3(2.5, _rot(rng), np.array([10.0, -4.0, 30.0]))
    for n in (4, 6, 30):  # exhaustive subsets, and drawn ones (C(30, 3) > 300)
        src = rng.normal(0, 20, (n, 3))
        tgt = truth.apply(src) + rng.normal(0, 0.05, (n, 3))
        tgt[1] += [25.0, -10.0, 5.0]
        fit, keep = similarity_robust(src, tgt, np.full((n, 3), 0.05))
        assert keep.sum() == n - 1 and not keep[1]
        np.testing.assert_allclose(fit.transform.rotation, truth.rotation, atol=5e-3)
        assert fit.transform.scale == pytest.approx(2.5, rel=5e-3)
        # without a blunder nothing is rejected
        clean = truth.apply(src) + rng.normal(0, 0.05, (n, 3))
        assert similarity_robust(src, clean, np.full((n, 3), 0.05))[1].all()


def test_closed_form_is_a_proper_rotation_on_coplanar_mirrored_points():
    """Coplanar targets admit a reflection that fits as well: the sign correction excludes it."""
    rng = np.random.default_rng(5)
    src = np.column_stack([rng.normal(0, 10, (5, 2)), np.zeros(5)])
    tgt = src * np.array([1.0, -1.0, 1.0])  # a mirror image: no proper rotation fits exactly
    h = similarity_closed_form(src, tgt)
    assert np.linalg.det(h.rotation) == pytest.approx(1.0) and h.scale > 0

"""Removing the GCPs a session cannot do without is refused, naming the free parameters or the
points, and the session goes on (review 10, defect 3). Before: removing every GCP of a GCP-only
block (bias SHIFT) was ``IndexError: list index out of range`` in the update's families, and a
GCP of one ray kept as a tie point (``keep_observations=True``) "converged", after which every
``result()`` raised."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.solvers.adjust import SolverOptions
from blockgraph.solvers.incremental import AdjustmentSession
from tests.solvers.test_review10_point_names import _one_image


@pytest.fixture(scope="module")
def gcp_only():
    """Six GCPs in one image with a SHIFT bias: no tie point, nothing but the GCPs."""
    return _one_image(sigma_px=0.5, survey_noise_m=0.2)


def _state(s: AdjustmentSession):  # type: ignore[no-untyped-def]
    return s.theta.copy(), s.points.copy(), s.problem.point_names, s.problem.gcp.size


def test_removing_every_gcp_names_the_free_bias_and_keeps_the_session(gcp_only) -> None:
    s = AdjustmentSession.start(gcp_only)
    names = list(s.problem.point_names)
    before = _state(s)
    with pytest.raises(UnderconstrainedError, match=r"leaves image\(s\) 's0v0' without any observation, so nothing determines the bias parameters") as exc:  # fmt: skip
        s.remove_gcps(names)
    assert exc.value.free == list(gcp_only.param_names) and len(exc.value.free) == 2
    theta, points, pnames, n_gcp = before
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    assert s.problem.point_names == pnames and s.problem.gcp.size == n_gcp
    assert np.isfinite(s.result().points_sigma_enu).all()  # the session still answers
    rep = s.remove_gcps(names[:1])  # and takes a removal it can do
    assert rep.converged and s.problem.n_points == 5


def test_a_one_ray_gcp_kept_as_a_tie_point_is_refused(gcp_only) -> None:
    s = AdjustmentSession.start(gcp_only)
    name = s.problem.point_names[2]
    with pytest.raises(UnderconstrainedError, match=rf"keep_observations=True\), '{name}' \(1 ray\) would not be determined") as exc:  # fmt: skip
        s.remove_gcps([name], keep_observations=True)
    assert exc.value.free == [f"{name}.E", f"{name}.N", f"{name}.U"]
    assert s.problem.gcp.size == 6
    s.result()


def test_with_bias_priors_an_empty_session_is_refused_too(gcp_only) -> None:
    s = AdjustmentSession.start(gcp_only, SolverOptions(bias_prior_sigma_px=10.0))
    with pytest.raises(InvalidInputError, match="leaves the session without any image observation"):
        s.remove_gcps(list(s.problem.point_names))
    assert s.problem.gcp.size == 6

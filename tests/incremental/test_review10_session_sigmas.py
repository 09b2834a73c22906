"""A session update with sigmas below any measurement is refused before the session changes
(review 10, defect 1). Before: ``add_gcps(..., sigma_px=1e-300)`` returned converged=True with
the new point NaN; 1e-300 m GCP sigmas "converged" on the UAV session too."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.solvers.incremental import AdjustmentSession
from tests.incremental.test_session import _new_gcp_args
from tests.incremental.test_session_atomic import l2_session  # noqa: F401  (the fixture)


def test_tiny_sigmas_of_new_gcps_and_marks_are_refused(l2_session) -> None:  # noqa: F811
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    theta, points, names = s.theta.copy(), s.points.copy(), s.problem.point_names
    args = _new_gcp_args(block, gcps[12:14])
    first = args["obs_point_names"][0]
    with pytest.raises(InvalidInputError, match=rf"add_gcps: sigma_px of observation 0 \('{first}' in '.+'\) must be at least 0.0001 px, got 1e-300"):  # fmt: skip
        s.add_gcps(**{**args, "sigma_px": 1e-300})
    with pytest.raises(InvalidInputError, match=r"add_gcps: sigma_xy_m must be at least 1e-05 m, got 1e-300"):  # fmt: skip
        s.add_gcps(**{**args, "sigma_xy_m": 1e-300})
    with pytest.raises(InvalidInputError, match=rf"add_gcps: sigma_h_m\[1\] \('{gcps[13]}'\) must be at least 1e-05 m"):  # fmt: skip
        s.add_gcps(**{**args, "sigma_h_m": [1.0, 1e-12]})
    with pytest.raises(InvalidInputError, match="add_observations: sigma_px of observation 0 .* must be at least 0.0001 px"):  # fmt: skip
        s.add_observations(args["image_index"][:1], args["obs_point_names"][:1], args["uv_px"][:1], 1e-6)  # fmt: skip
    assert s.problem.point_names == names
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    rep = s.add_gcps(**args)  # the same GCPs with their own sigmas are taken
    assert rep.converged and np.isfinite(s.points).all()

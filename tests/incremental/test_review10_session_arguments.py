"""Wrong argument types to the satellite session's updates are InvalidInputErrors naming the
argument and what is expected, the session unchanged (review 10, defect 4). Before:
``add_gcps(None, ...)`` and a generator of names: "object of type ... has no len()";
``image_index=0``: "'int' object is not iterable"; ``sigma_xy_m="a"``: numpy's "could not convert
string to float"; ``remove_gcps(None)``: TypeError."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.solvers.incremental import AdjustmentSession
from tests.incremental.test_session import _new_gcp_args
from tests.incremental.test_session_atomic import l2_session  # noqa: F401  (the fixture)


def test_wrong_argument_types_are_named(l2_session) -> None:  # noqa: F811
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    theta, points, names, n_hist = s.theta.copy(), s.points.copy(), s.problem.point_names, len(s.history)  # fmt: skip
    args = _new_gcp_args(block, gcps[12:14])
    cases = [
        ({"names": None}, r"add_gcps: names must be a sequence of point names \(strings\), got None"),
        ({"names": 7}, r"add_gcps: names must be a sequence of point names \(strings\), got 7"),
        ({"names": [gcps[12], 13]}, r"add_gcps: names\[1\] must be a point name \(a string\), got 13"),
        ({"sigma_xy_m": "a"}, r"add_gcps: sigma_xy_m must be a positive number \(m\) or one per name, got 'a'"),
        ({"sigma_h_m": object()}, r"add_gcps: sigma_h_m must be a positive number \(m\) or one per name"),
        ({"points_enu": "abc"}, r"add_gcps: points_enu must be \(2, 3\) ENU coordinates \(m\), got 'abc'"),
        ({"uv_px": "abc"}, r"add_gcps: uv_px must be \(\d+, 2\) image coordinates \(col, row, px\), got 'abc'"),
        ({"sigma_px": "a"}, r"add_gcps: sigma_px must be a positive number \(px\) or one per observation, got 'a'"),
        ({"obs_point_names": 5}, r"add_gcps: the observations' point names must be a sequence of point names \(strings\), got 5"),
    ]  # fmt: skip
    for change, message in cases:
        with pytest.raises(InvalidInputError, match=message):
            s.add_gcps(**{**args, **change})
    with pytest.raises(InvalidInputError, match=r"remove_gcps: names must be a sequence of point names \(strings\), got None"):  # fmt: skip
        s.remove_gcps(None)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="remove_gcps: keep_observations must be True or False, got 'no'"):  # fmt: skip
        s.remove_gcps(gcps[:1], keep_observations="no")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="add_observations: new_points_enu0 must map new point names to their ENU starts"):  # fmt: skip
        s.add_observations([0, 1], ["T_new", "T_new"], [[10.0, 20.0], [30.0, 40.0]], new_points_enu0=[0.0, 0.0, 0.0])  # type: ignore[arg-type]  # fmt: skip
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    assert s.problem.point_names == names and len(s.history) == n_hist


def test_a_generator_of_names_and_a_scalar_image_index_are_taken(l2_session) -> None:  # noqa: F811
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    one = _new_gcp_args(block, gcps[12:13])
    k = 0  # its first mark alone: one observation, one image index given as a scalar
    rep = s.add_gcps(
        (n for n in one["names"]), one["points_enu"], 0.5, 1.0, image_index=one["image_index"][k],
        obs_point_names=(n for n in one["obs_point_names"][:1]), uv_px=one["uv_px"][:1],
        sigma_px=float(one["sigma_px"][k]),
    )  # fmt: skip
    assert rep.converged and gcps[12] in s.problem.point_names
    rep = s.remove_gcps(n for n in [gcps[12]])  # type: ignore[arg-type]
    assert rep.converged and gcps[12] not in s.problem.point_names


def test_a_generator_of_image_indices_is_a_sequence(l2_session) -> None:  # noqa: F811
    """Review 10b: ``np.ndim(generator) == 0`` made a generator of image indices one scalar
    ("1 image indices for 2 observations"); it is a sequence like the names' generator."""
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    one = _new_gcp_args(block, gcps[12:13])
    m = len(one["image_index"])
    assert m >= 2
    rep = s.add_gcps(
        one["names"], one["points_enu"], 0.5, 1.0, image_index=(i for i in one["image_index"]),
        obs_point_names=one["obs_point_names"], uv_px=one["uv_px"], sigma_px=one["sigma_px"],
    )  # fmt: skip
    assert rep.converged and gcps[12] in s.problem.point_names
    with pytest.raises(InvalidInputError, match="image_index must be image names or indices"):
        s.add_observations(3.5 + 0j, ["x"], [[1.0, 2.0]])  # type: ignore[arg-type]

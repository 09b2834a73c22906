"""RpcReprojection.appended / RpcBlockProblem.extended (the incremental session's growth) ==
building the grown problem from scratch, and bad additions are named errors."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block


@pytest.fixture(scope="module")
def problem():
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=10, n_check=5, n_tie=120)
    )
    s = simulate_zy3_block(spec, seed=3)
    block = SatelliteBlock(
        s.rpcs, s.points.delivered(), s.observations.delivered(s.image_names, list(s.points.ids))
    )
    return block.problem()[0]


def _split(problem, k_keep: int):
    """The problem's first ``k_keep`` observations (a smaller problem) and the rest."""
    o = problem.observations
    base_obs = type(o)(o.frame, o.images, o.groups, o.image_index[:k_keep], o.point_index[:k_keep],
                       o.uv_px[:k_keep], o.sigma_px[:k_keep])  # fmt: skip
    return problem.replace(observations=base_obs), o


def test_appended_equals_a_fresh_construction(problem) -> None:
    k = problem.observations.size
    small, full = _split(problem, k - 17)
    grown = small.observations.appended(full.image_index[k - 17 :], full.point_index[k - 17 :],
                                        full.uv_px[k - 17 :], full.sigma_px[k - 17 :])  # fmt: skip
    thetas = [np.full(g.n_params, 0.3) for g in problem.groups]
    a = grown.predict(problem.points_enu0, thetas)
    b = full.predict(problem.points_enu0, thetas)
    np.testing.assert_array_equal(a.predicted_px, b.predicted_px)
    np.testing.assert_array_equal(a.jac_point_px, b.jac_point_px)
    assert grown.family_rows().keys() == full.family_rows().keys()
    for m in full.family_rows():
        np.testing.assert_array_equal(np.sort(grown.family_rows()[m]), full.family_rows()[m])


def test_extended_validates_only_what_is_new(problem) -> None:
    o = problem.observations
    one = dict(image_index=[0], uv_px=[[10.0, 20.0]], sigma_px=[1.0])
    # a new point with one observation: fine
    obs = o.appended(point_index=[problem.n_points], **one)
    grown = problem.extended(obs, ["new"], [[1.0, 2.0, 3.0]], problem.gcp)
    assert grown.n_points == problem.n_points + 1 and grown.point_names[-1] == "new"
    # an (image, point) pair that already exists
    j = int(o.point_index[o.image_index == 0][0])
    with pytest.raises(InvalidInputError, match=r"observation \(.+\) is already in the block"):
        problem.extended(o.appended(point_index=[j], **one), [], np.zeros((0, 3)), problem.gcp)
    # a name that is already a point
    with pytest.raises(InvalidInputError, match="unique"):
        problem.extended(obs, [problem.point_names[0]], [[1.0, 2.0, 3.0]], problem.gcp)
    # a start that is not finite
    with pytest.raises(InvalidInputError, match="not finite"):
        problem.extended(obs, ["new"], [[np.nan, 2.0, 3.0]], problem.gcp)
    # an observation of a point that does not exist
    bad = o.appended(point_index=[problem.n_points + 5], **one)
    with pytest.raises(InvalidInputError, match="out of range"):
        problem.extended(bad, ["new"], [[1.0, 2.0, 3.0]], problem.gcp)

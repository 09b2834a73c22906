"""The session's update == batch re-solve for every bias model and for a virtual strip (the cached
RPC prediction applies the bias model exactly, offsets of a strip's scenes included)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.factors.bias import BiasModel
from blockgraph.factors.robust import RobustSchedule
from blockgraph.graphs.observations import PointRole
from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.incremental import AdjustmentSession
from tests.incremental.test_session import _new_gcp_args

OPTS = SolverOptions(robust=RobustSchedule.none(), compute_covariance=False, stage_ftol=1e-12)


@pytest.fixture(scope="module")
def strip_block(small_sim):
    s = small_sim
    return SatelliteBlock(
        s.rpcs,
        s.points.delivered(),
        s.observations.delivered(s.image_names, list(s.points.ids)),
        s.strips,
    )


@pytest.mark.parametrize(
    ("bias", "scope"),
    [
        (BiasModel.SHIFT, BiasScope.SCENE),
        (BiasModel.SHIFT_DRIFT, BiasScope.SCENE),
        (BiasModel.POLY2, BiasScope.SCENE),
        (BiasModel.AFFINE, BiasScope.VIRTUAL_STRIP),
    ],
    ids=["shift", "shift-drift", "poly2", "affine-virtual-strip"],
)
def test_update_matches_batch_for_every_bias_model(small_block, strip_block, bias, scope) -> None:
    block = strip_block if scope is BiasScope.VIRTUAL_STRIP else small_block
    gcps = [
        p for p, r in zip(block.points.ids, block.points.roles, strict=True) if r is PointRole.GCP
    ]
    prob, _ = block.problem(bias, scope, gcp_ids=gcps[:10])
    if scope is BiasScope.VIRTUAL_STRIP:  # the strip's scenes share a group, with offsets
        assert len(prob.groups) < len(prob.observations.images)
        assert any(im.offset_px != (0.0, 0.0) for im in prob.observations.images)
    session = AdjustmentSession.start(prob, OPTS)
    rep = session.add_gcps(**_new_gcp_args(block, gcps[10:13]))
    assert rep.converged
    prob2, _ = block.problem(bias, scope, gcp_ids=gcps[:13])
    ref = adjust(prob2, OPTS)
    idx = {n: j for j, n in enumerate(session.problem.point_names)}
    order = np.array([idx[n] for n in ref.point_names])
    assert np.max(np.abs(session.points[order] - ref.points_enu)) <= 1e-3
    th = np.concatenate(session.result(covariance=False).thetas)
    assert np.max(np.abs(th - np.concatenate(ref.thetas))) <= 1e-3

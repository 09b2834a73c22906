"""Build a ``gtsam.NonlinearFactorGraph`` + ``gtsam.Values`` from an :class:`RpcBlockProblem`.

Factors: one :func:`~blockgraph.factors.rpc_reprojection.rpc_custom_factor` per observation
(Python callback), built-in ``PriorFactorPoint3`` per GCP and ``PriorFactorVector`` per bias prior;
keys from :mod:`blockgraph.graphs.keys`. GTSAM's own optimizers can run this graph, and other
built-in factors mix in, but GTSAM's C++ optimizers copy the whole ``Values`` into Python for every
callback (quadratic in block size), so this is the slow reference path; the batch solver
(:mod:`blockgraph.solvers.adjust`) linearises the same factors in numpy instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.factors.rpc_reprojection import rpc_custom_factor
from blockgraph.graphs.keys import bias_key, point_key
from blockgraph.graphs.problem import RpcBlockProblem

F64 = NDArray[np.float64]

__all__ = ["build_graph", "values_from_state", "state_from_values"]


def build_graph(
    problem: RpcBlockProblem, *, gcp_robust_threshold: float | None = None
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The problem as a GTSAM graph and its initial values (bias ``b_g``: Vector, point ``p_j``: Point3)."""
    obs = problem.observations
    graph = gtsam.NonlinearFactorGraph()
    for k in range(obs.size):
        im = obs.images[int(obs.image_index[k])]
        g = im.group
        graph.add(
            rpc_custom_factor(
                im,
                obs.groups[g],
                obs.frame,
                obs.uv_px[k],
                float(obs.sigma_px[k]),
                bias_key(g),
                point_key(int(obs.point_index[k])),
            )
        )
    if problem.gcp is not None:
        for f in problem.gcp.gtsam_factors(point_key, gcp_robust_threshold):
            graph.add(f)
    if problem.bias_prior is not None:
        for f in problem.bias_prior.gtsam_factors(bias_key):
            graph.add(f)
    return graph, values_from_state(problem.thetas0, problem.points_enu0)


def values_from_state(thetas: Sequence[ArrayLike], points_enu: ArrayLike) -> gtsam.Values:
    values = gtsam.Values()
    for g, th in enumerate(thetas):
        values.insert(bias_key(g), np.asarray(th, dtype=float))
    for j, x in enumerate(np.asarray(points_enu, dtype=float)):
        values.insert(point_key(j), gtsam.Point3(*x))
    return values


def state_from_values(values: gtsam.Values, n_groups: int, n_points: int) -> tuple[list[F64], F64]:
    """``(thetas per group, points_enu (J, 3))`` read back from GTSAM Values."""
    thetas = [np.asarray(values.atVector(bias_key(g)), dtype=float) for g in range(n_groups)]
    pts = np.array([values.atPoint3(point_key(j)) for j in range(n_points)], dtype=float).reshape(
        n_points, 3
    )
    return thetas, pts

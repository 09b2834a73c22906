"""One graph across satellite RPC images and UAV frame cameras sharing ground points (issue 6).

:class:`JointBlock` pairs an :class:`~blockgraph.graphs.problem.RpcBlockProblem` (satellite RPC
observations, bias groups, points ``0..J-1`` in the block's local ENU frame) with a
:class:`~blockgraph.graphs.frame_block.FrameBlock` in the **same** ENU frame whose point ``j`` is
the satellite problem's point ``j`` (UAV-only points may follow, ``j >= J``). Both engines key a
ground point as ``gtsam.symbol('p', j)`` (:func:`blockgraph.graphs.keys.point_key` and
:func:`blockgraph.graphs.frame_block.point_key` agree), so a point seen by both is ONE variable.

:func:`solve_joint` is Gauss–Newton on the joint graph: at every iteration the UAV factors (GTSAM
C++ built-ins: projection, GPS and GCP priors) are linearised by GTSAM
(``NonlinearFactorGraph.linearize``), the RPC factors in vectorised numpy (no Python callback
inside GTSAM), both go into ONE ``gtsam.GaussianFactorGraph`` over poses, points and bias keys,
which GTSAM eliminates. Posterior covariances come from ``gtsam.Marginals`` on the final
linearisation (``LinearContainerFactor``\\ s), so the UAV's point uncertainties propagate into
the satellite biases exactly.

:func:`marginal_point_priors` is the two-step shortcut the joint solve is compared with: solve
the UAV block alone and hand its points to the satellite problem as ground priors with the UAV's
marginal sigmas (diagonal: horizontal = the larger of E/N, vertical = U).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.graphs.frame_block import FrameBlock, build_frame_graph, initial_values, pose_key
from blockgraph.graphs.keys import bias_key, point_key
from blockgraph.graphs.linear import jacobian_factor_graph
from blockgraph.graphs.problem import RpcBlockProblem

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

__all__ = ["JointBlock", "JointResult", "solve_joint", "solve_uav", "marginal_point_priors"]


@dataclass(frozen=True)
class JointBlock:
    """A satellite problem and a UAV frame block sharing point indices (see the module docstring)."""

    satellite: RpcBlockProblem
    uav: FrameBlock

    def __post_init__(self) -> None:
        j = self.satellite.n_points
        if self.uav.n_points < j:
            raise InvalidInputError(
                f"the UAV block must list the satellite problem's {j} points first, has {self.uav.n_points}"
            )
        if tuple(self.uav.point_names[:j]) != tuple(self.satellite.point_names):
            raise InvalidInputError(
                "UAV point j must be the satellite problem's point j (names differ)"
            )
        if self.uav.frame != self.satellite.frame:
            raise InvalidInputError(
                "the UAV block and the satellite problem need the same LocalFrame"
            )

    @property
    def shared_points(self) -> NDArray[np.int64]:
        """Satellite points that the UAV observes."""
        seen = np.zeros(self.uav.n_points, dtype=bool)
        seen[self.uav.obs_point] = True
        return np.flatnonzero(seen[: self.satellite.n_points])


@dataclass(frozen=True)
class JointResult:
    """Biases ``theta (nb,)``, points ``(J_all, 3)``, UAV poses, bias covariance, iterations."""

    theta: F64
    points_enu: F64
    world_from_cam_rotation: F64
    centre_enu: F64
    bias_covariance: F64
    iterations: int
    converged: bool


def _satellite_linear(prob: RpcBlockProblem, theta: F64, points: F64) -> gtsam.GaussianFactorGraph:
    off = np.concatenate([[0], np.cumsum(prob.block_dims)]).astype(int)
    thetas = [theta[off[g] : off[g + 1]] for g in range(len(prob.block_dims))]
    return jacobian_factor_graph(prob.families(points[: prob.n_points], thetas))


def _values(jb: JointBlock, fg, points: F64, theta: F64, rot: F64, centre: F64) -> gtsam.Values:
    uav = jb.uav
    v = gtsam.Values()
    for i in range(uav.n_images):
        v.insert(pose_key(i), gtsam.Pose3(gtsam.Rot3(rot[i]), centre[i]))
    used = fg.point_used.copy()
    used[: jb.satellite.n_points] = True
    for j in np.flatnonzero(used).tolist():
        v.insert(point_key(j), points[j])
    off = np.concatenate([[0], np.cumsum(jb.satellite.block_dims)]).astype(int)
    for g in range(len(jb.satellite.block_dims)):
        v.insert(bias_key(g), theta[off[g] : off[g + 1]].copy())
    return v


def solve_joint(jb: JointBlock, *, max_iterations: int = 20, tol: float = 1e-6) -> JointResult:
    """Gauss–Newton on the joint graph (L2: the demonstration blocks carry no blunders)."""
    sat, uav = jb.satellite, jb.uav
    fg = build_frame_graph(uav)
    v0 = initial_values(uav, fg)
    points = uav.points_enu.copy()
    points[: sat.n_points] = sat.points_enu0
    for j in np.flatnonzero(fg.point_used).tolist():
        if j >= sat.n_points:
            points[j] = v0.atPoint3(point_key(j))
    theta = np.concatenate(sat.thetas0) if sat.thetas0 else np.zeros(0)
    rot, centre = uav.world_from_cam_rotation.copy(), uav.centre_enu.copy()
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        values = _values(jb, fg, points, theta, rot, centre)
        gfg = fg.graph.linearize(values)
        gfg.push_back(_satellite_linear(sat, theta, points))
        delta = gfg.optimize()
        values = values.retract(delta)
        off = np.concatenate([[0], np.cumsum(sat.block_dims)]).astype(int)
        new_theta = np.concatenate(
            [values.atVector(bias_key(g)) for g in range(len(sat.block_dims))]
        )
        step = float(np.max(np.abs(new_theta - theta))) if theta.size else 0.0
        theta = new_theta
        for j in range(points.shape[0]):
            if values.exists(point_key(j)):
                p = values.atPoint3(point_key(j))
                step = max(step, float(np.max(np.abs(p - points[j]))))
                points[j] = p
        for i in range(uav.n_images):
            pose = values.atPose3(pose_key(i))
            rot[i], centre[i] = pose.rotation().matrix(), pose.translation()
        logger.debug("joint GN iteration %d: max step %.3g", it, step)
        if step < tol:
            converged = True
            break
    del off
    values = _values(jb, fg, points, theta, rot, centre)
    gfg = fg.graph.linearize(values)
    gfg.push_back(_satellite_linear(sat, theta, points))
    lin = gtsam.NonlinearFactorGraph()
    for k in range(gfg.size()):
        lin.add(gtsam.LinearContainerFactor(gfg.at(k), values))
    marg = gtsam.Marginals(lin, values)
    keys = gtsam.KeyVector([bias_key(g) for g in range(len(sat.block_dims))])
    cov = marg.jointMarginalCovariance(keys).fullMatrix() if len(keys) else np.zeros((0, 0))
    return JointResult(theta, points, rot, centre, cov, it, converged)


def solve_uav(uav: FrameBlock) -> tuple[gtsam.Values, gtsam.Marginals]:
    """The UAV block alone (GTSAM LM on its built-in factors) and its marginals."""
    fg = build_frame_graph(uav)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(fg.graph, initial_values(uav, fg), params).optimize()
    return result, gtsam.Marginals(fg.graph, result)


def marginal_point_priors(
    uav: FrameBlock, points: Sequence[int], *, fixed_sigma_m: float | None = None
) -> GroundPrior:
    """Ground priors on ``points`` (satellite indices = UAV indices) from the UAV-only solution.

    With ``fixed_sigma_m`` every prior gets that sigma (the "UAV points exported as fixed GCPs"
    baseline); otherwise the UAV's marginal sigmas (horizontal: the larger of E and N).
    """
    values, marg = solve_uav(uav)
    pj = np.array([int(j) for j in points if values.exists(point_key(int(j)))], dtype=np.int64)
    xyz = np.array([values.atPoint3(point_key(int(j))) for j in pj]).reshape(-1, 3)
    if fixed_sigma_m is not None:
        sxy = np.full(pj.size, fixed_sigma_m)
        sh = np.full(pj.size, fixed_sigma_m)
    else:
        var = np.array([np.diag(marg.marginalCovariance(point_key(int(j)))) for j in pj]).reshape(
            -1, 3
        )
        sxy = np.sqrt(np.maximum(var[:, 0], var[:, 1]))
        sh = np.sqrt(var[:, 2])
    return GroundPrior(pj, xyz, sxy, sh)

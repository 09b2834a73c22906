"""One graph across satellite RPC images and UAV frame cameras sharing ground points (issue 6).

:class:`JointBlock` pairs an :class:`~blockgraph.graphs.problem.RpcBlockProblem` (satellite RPC
observations, bias groups, points ``0..J-1`` in the block's local ENU frame) with a
:class:`~blockgraph.graphs.frame_block.FrameBlock` in the **same** ENU frame whose point ``j`` is
the satellite problem's point ``j`` (UAV-only points may follow, ``j >= J``;
:meth:`JointBlock.aligned` builds that from a UAV block in its own frame and point order:
:func:`frame_block_in_frame`, :func:`align_uav_block`). Both engines key a
ground point as ``gtsam.symbol('p', j)`` (:func:`blockgraph.graphs.keys.point_key` and
:func:`blockgraph.graphs.frame_block.point_key` agree), so a point seen by both is ONE variable.

:func:`solve_joint` is damped Gauss–Newton (Levenberg–Marquardt) on the joint graph: at every
iteration the UAV factors (GTSAM C++ built-ins: projection, GPS and GCP priors) are linearised by
GTSAM (``NonlinearFactorGraph.linearize``), the RPC factors in vectorised numpy (no Python
callback inside GTSAM), both go into ONE ``gtsam.GaussianFactorGraph`` over poses, points and
bias keys, which GTSAM eliminates. Posterior covariances come from ``gtsam.Marginals`` on the
final linearisation (``LinearContainerFactor``\\ s), so the UAV's point uncertainties propagate
into the satellite biases exactly.

Robust estimation: the same graduated :class:`~blockgraph.factors.robust.RobustSchedule` as the
separate engines (default L2 → Huber 1.345 → Tukey 4.685, each stage starting from the previous
optimum) applies to both parts at once, as each engine does it alone:

* RPC observations (and the satellite GCP priors): IRLS weights ``rho'(s)/s`` of the whitened
  norm recomputed at every linearisation (:meth:`blockgraph.solvers.adjust.RpcObjective.weights_and_cost`,
  floored at 1e-6 in the linear system as :mod:`blockgraph.solvers.adjust` does), rows scaled by
  ``sqrt(w)`` in the Jacobian factors;
* UAV projections, GPS and GCP priors: GTSAM robust noise models of the stage's loss
  (:func:`blockgraph.graphs.frame_block.build_frame_graph` with that stage's
  :class:`~blockgraph.graphs.frame_block.GraphLosses`), which GTSAM reweights when it linearises.

The cost ``Σ rho`` of both parts (GTSAM's robust ``error`` and the numpy ``Σ rho`` are the same
function) drives the step control: Marquardt damping ``λ·diag(JᵀJ)`` added to the Gaussian graph
as prior factors on every variable, a step accepted only when that cost decreases (gain ratio
``> 0``, Nielsen's λ update, as :mod:`blockgraph.solvers.lm`), so no stage can diverge. Outliers
are flagged after the final stage, with the schedule's rule
(:meth:`~blockgraph.factors.robust.RobustSchedule.outliers`) on the whitened norm of every
residual: RPC observations and satellite GCP priors (2-D / 3-D), UAV observations, GPS and GCP
priors alike.

Before solving, :func:`frame_consistency` compares the shared points' UAV positions with the
satellite block adjusted alone: a UAV block in another frame (km off) is refused with the median
offset, a moderate disagreement (heights of another datum) warned about. A satellite row that
cannot be evaluated at the start (a point outside an RPC's domain) is a ConvergenceError.

:func:`marginal_point_priors` is the two-step shortcut the joint solve is compared with: solve
the UAV block alone and hand its points to the satellite problem as ground priors with the UAV's
marginal sigmas (diagonal: horizontal = the larger of E/N, vertical = U).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import (
    BlockgraphError,
    ConvergenceError,
    InvalidInputError,
)
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.robust import RobustLoss, RobustSchedule, RobustStage
from blockgraph.factors.rpc_reprojection import RpcReprojection
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.frame_block import (
    FrameBlock,
    FrameGraph,
    GraphLosses,
    build_frame_graph,
    factor_rows,
    initial_values,
    pose_key,
    used_observations,
)
from blockgraph.graphs.keys import bias_key, indeterminate_symbol, point_key
from blockgraph.graphs.linear import jacobian_factor_graph
from blockgraph.graphs.observations import PointRole
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.solvers.adjust import BlockState, RpcObjective, SolverOptions, adjust
from blockgraph.solvers.intersection import forward_intersection
from blockgraph.solvers.lm import Termination
from blockgraph.solvers.result import StageReport

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

__all__ = [
    "JointBlock",
    "JointResult",
    "JointConsistency",
    "frame_consistency",
    "frame_block_in_frame",
    "align_uav_block",
    "solve_joint",
    "solve_uav",
    "marginal_point_priors",
    "robust_schedule",
]

#: Smallest IRLS weight of an RPC row in the linear system (as blockgraph.solvers.adjust).
_WEIGHT_FLOOR = 1e-6
#: Marquardt damping: initial λ, largest λ, clamp of diag(JᵀJ) (as blockgraph.solvers.lm / GTSAM).
_LAMBDA0 = 1e-8
_LAMBDA_MAX = 1e12
_MIN_DIAG, _MAX_DIAG = 1e-6, 1e32
_ROUNDOFF = 1e-12


@dataclass(frozen=True)
class JointBlock:
    """A satellite problem and a UAV frame block sharing point indices (see the module docstring).

    ``JointBlock(satellite, uav)``: ``satellite`` an :class:`RpcBlockProblem`, ``uav`` a
    :class:`FrameBlock` in the **same** :class:`~blockgraph.frames.geodesy.LocalFrame` whose
    first ``J = satellite.n_points`` points are the satellite's points ``0..J-1`` in the
    satellite's order (same names; the UAV need not observe all of them: the ones it does not
    see keep the satellite's start), UAV-only points after them. The UAV must observe at least
    one of them (:attr:`shared_points`). A UAV block from elsewhere (its own frame, its own point
    order): :meth:`aligned` re-expresses it in the satellite's frame and orders its points by
    name (:func:`frame_block_in_frame`, :func:`align_uav_block`).
    """

    satellite: RpcBlockProblem
    uav: FrameBlock

    def __post_init__(self) -> None:
        sat, uav = self.satellite, self.uav
        if isinstance(sat, FrameBlock) and isinstance(uav, RpcBlockProblem):
            raise InvalidInputError(
                "JointBlock(satellite, uav): the arguments are swapped (a FrameBlock first, an "
                "RpcBlockProblem second); call JointBlock(satellite_problem, uav_block)"
            )
        if not isinstance(sat, RpcBlockProblem) or not isinstance(uav, FrameBlock):
            raise InvalidInputError(
                "JointBlock(satellite, uav) needs an RpcBlockProblem and a FrameBlock, got "
                f"{type(sat).__name__} and {type(uav).__name__}"
            )
        j = sat.n_points
        if not _same_frame(uav.frame, sat.frame):
            raise InvalidInputError(
                f"the UAV block's LocalFrame {_frame_str(uav.frame)} is not the satellite "
                f"problem's {_frame_str(sat.frame)} (origins "
                f"{float(np.linalg.norm(uav.frame.origin_ecef - sat.frame.origin_ecef)):.6g} m "
                "apart); re-express the UAV block in the satellite's frame: "
                "frame_block_in_frame(uav, satellite.frame), or JointBlock.aligned(satellite, uav)"
            )
        if uav.n_points < j:
            raise InvalidInputError(
                f"the UAV block must list the satellite problem's {j} points first, has "
                f"{uav.n_points}; JointBlock.aligned(satellite, uav) matches them by name"
            )
        if tuple(uav.point_names[:j]) != tuple(sat.point_names):
            q = next(q for q in range(j) if uav.point_names[q] != sat.point_names[q])
            raise InvalidInputError(
                "UAV point j must be the satellite problem's point j (the satellite's points "
                f"first, in its order): point {q} is {uav.point_names[q]!r} in the UAV block, "
                f"{sat.point_names[q]!r} in the satellite problem; JointBlock.aligned(satellite, "
                "uav) matches them by name"
            )
        if not self.shared_points.size:
            # No legitimate use: the graph would be two independent blocks, the satellite
            # result exactly the satellite's alone while the caller believes the UAV helped.
            raise InvalidInputError(
                f"the UAV block shares none of the satellite problem's {j} points (UAV "
                "observations in its graph: ties seen in >= 2 UAV images, GCPs seen once; check "
                "points do not count): the joint solve would be the satellite block alone. Give "
                "the UAV block the satellite's tie points (same names, listed first, in the "
                "satellite's order) or solve the two blocks separately"
            )

    @classmethod
    def aligned(cls, satellite: RpcBlockProblem, uav: FrameBlock) -> JointBlock:
        """``JointBlock(satellite, align_uav_block(uav, satellite))``: the UAV block in the
        satellite's frame, its points matched to the satellite's by name."""
        return cls(satellite, align_uav_block(uav, satellite))

    @property
    def shared_points(self) -> NDArray[np.int64]:
        """Satellite points that the UAV graph observes (the UAV observations that enter it: not
        check points; ties seen in >= 2 UAV images, GCPs in >= 1): one variable for both."""
        seen = np.zeros(self.uav.n_points, dtype=bool)
        seen[self.uav.obs_point[used_observations(self.uav)]] = True
        return np.flatnonzero(seen[: self.satellite.n_points])


def _frame_str(f: LocalFrame) -> str:
    return f"(lon0 {f.lon0_deg:.9f} deg, lat0 {f.lat0_deg:.9f} deg, h0 {f.h0_m:.3f} m, {f.ellipsoid.name or 'ellipsoid'})"  # fmt: skip


def _same_frame(a: LocalFrame, b: LocalFrame) -> bool:
    """The same frame to 1 mm: equal ellipsoids, origins within 1 mm (then the axes agree to
    ~2e-10 rad: 20 µm at 100 km), so a frame differing by float noise is the same frame."""
    if a == b:
        return True
    return a.ellipsoid == b.ellipsoid and float(np.linalg.norm(a.origin_ecef - b.origin_ecef)) < 1e-3  # fmt: skip


def frame_block_in_frame(block: FrameBlock, frame: LocalFrame) -> FrameBlock:
    """``block`` re-expressed in another local ENU frame (exact, through ECEF): image centres,
    rotations (world-from-camera), points, control and GPS positions. The horizontal / vertical
    sigmas are kept (the frames' up directions differ by the angle between their origins seen
    from the Earth's centre: 0.009 deg per km)."""
    if not isinstance(block, FrameBlock) or not isinstance(frame, LocalFrame):
        raise InvalidInputError(
            f"frame_block_in_frame(block: FrameBlock, frame: LocalFrame), got {type(block).__name__}, {type(frame).__name__}"  # fmt: skip
        )
    src = block.frame
    if src == frame:
        return block
    rot = frame.enu_from_ecef_rotation @ src.enu_from_ecef_rotation.T  # new ENU from old ENU

    def move(p: F64) -> F64:  # NaN rows (no GPS, no control) stay NaN
        return frame.enu_from_ecef(src.ecef_from_enu(p)) if p.size else p.copy()

    return dataclasses.replace(
        block,
        frame=frame,
        world_from_cam_rotation=np.einsum("ab,ibc->iac", rot, block.world_from_cam_rotation),
        centre_enu=move(block.centre_enu),
        points_enu=move(block.points_enu),
        control_enu=move(block.control_enu),
        gps_enu=move(block.gps_enu),
    )


def align_uav_block(uav: FrameBlock, satellite: RpcBlockProblem) -> FrameBlock:
    """The UAV block as :class:`JointBlock` needs it for ``satellite``: in the satellite's
    frame (:func:`frame_block_in_frame`), its points ordered by name — the satellite's ``J``
    points first in the satellite's order, then the UAV's own points (in its order).

    A satellite point the UAV block does not have is added as a UAV tie point without
    observations (starting at the satellite's ``points_enu0``); roles, control and observations
    of the UAV's points are kept. Names are matched exactly.
    """
    if not isinstance(uav, FrameBlock) or not isinstance(satellite, RpcBlockProblem):
        raise InvalidInputError(
            f"align_uav_block(uav: FrameBlock, satellite: RpcBlockProblem), got {type(uav).__name__}, {type(satellite).__name__}"  # fmt: skip
        )
    u = frame_block_in_frame(uav, satellite.frame)
    j_sat = satellite.n_points
    sat_index = {n: j for j, n in enumerate(satellite.point_names)}
    extra = [q for q, n in enumerate(u.point_names) if n not in sat_index]
    new_of = np.empty(u.n_points, dtype=np.int64)  # new index of every UAV point
    for q, n in enumerate(u.point_names):
        if n in sat_index:
            new_of[q] = sat_index[n]
    new_of[extra] = j_sat + np.arange(len(extra))
    n_new = j_sat + len(extra)
    src = np.full(n_new, -1, dtype=np.int64)  # UAV point of every new index (-1: satellite only)
    src[new_of] = np.arange(u.n_points)
    has = src >= 0
    s = np.maximum(src, 0)
    fill = float(np.median(u.control_sigma_h_m)) if u.n_points else 1.0
    fill_v = float(np.median(u.control_sigma_v_m)) if u.n_points else 1.0

    def pick(a: F64, missing: F64 | float) -> F64:
        out = a[s].copy()
        out[~has] = missing if np.ndim(missing) == 0 else np.asarray(missing)[~has]
        return out

    sat_start = np.full((n_new, 3), np.nan)
    sat_start[:j_sat] = satellite.points_enu0
    names = tuple(satellite.point_names) + tuple(u.point_names[q] for q in extra)
    roles = tuple(u.point_roles[int(src[k])] if has[k] else PointRole.TIE for k in range(n_new))
    return dataclasses.replace(
        u,
        point_names=names,
        point_roles=roles,
        points_enu=pick(u.points_enu, sat_start),
        control_enu=pick(u.control_enu, np.nan),
        control_sigma_h_m=pick(u.control_sigma_h_m, fill),
        control_sigma_v_m=pick(u.control_sigma_v_m, fill_v),
        obs_point=new_of[u.obs_point],
    )


#: Consistency of the UAV block with the satellite block (:func:`frame_consistency`), in units of
#: the sigma of the median offset. Under consistency ``z`` is at most ~|N(0, 1)| per component
#: (the sigma used bounds the median's, see there): above 3 happens by chance < 0.3 % of the
#: time per component, so it is reported (a warning: e.g. heights of another datum, a small
#: frame shift); above 10 is not chance even if the a-priori sigmas were 3x optimistic, and the
#: joint solve would bend the satellite biases to absorb it (a UAV block 2 km off: biases of
#: 1185 px, check RMSE 356 px instead of 1.64, "converged"), so it is refused.
_Z_WARN = 3.0
_Z_GROSS = 10.0
#: Without a satellite-only solution to compare with (its biases undetermined by its own GCPs /
#: priors), the raw intersection through the problem's current biases is compared, whose error is
#: the RPCs' own geolocation error: tens to a few hundred metres for the sensors blockgraph
#: models (the simulated ZY-3 block: 171 m in height). A median offset beyond this is no RPC
#: error.
_RAW_RPC_LIMIT_M = 1000.0
#: Default ``max_bias_sigma_px`` of :func:`solve_joint`: the satellite engine's
#: (``blockgraph.analysis.satellite.SatelliteOptions.max_bias_sigma_px``, its
#: ``check_practically_determined``): a bias parameter whose posterior sigma exceeds this is
#: practically undetermined.
MAX_BIAS_SIGMA_PX = 50.0


@dataclass(frozen=True)
class JointConsistency:
    """Where the UAV block and the satellite block alone put the shared points (before solving).

    * ``n_points``: the shared points compared (in the UAV graph, with a satellite position);
    * ``median_offset_enu (3,)``: median of UAV − satellite over them (m, E / N / U);
    * ``sigma_enu (3,)``: the sigma of that offset (satellite and UAV datum combined; NaN for
      the raw reference), ``z_enu (3,) = |median_offset| / sigma``;
    * ``median_point_z``: median over the points of each point's largest ``|offset| / sigma``
      (large with a small median offset: the points are not the same points);
    * ``reference``: ``"satellite alone"`` (the satellite block adjusted by itself: its GCPs,
      bias priors and rays, the joint's robust schedule), ``"raw RPC"`` (intersection through
      the problem's current biases ``thetas0``, when the satellite has no GCP or is not
      determined by them) or ``"none"``;
    * ``level``: ``"ok"``, ``"moderate"`` (warned), ``"gross"`` (refused) or ``"unchecked"``;
      ``reason``: why unchecked / which test decided.
    """

    n_points: int
    median_offset_enu: F64
    sigma_enu: F64
    z_enu: F64
    median_point_z: float
    reference: str
    level: str
    reason: str = ""

    def describe(self) -> str:
        """One sentence for messages."""
        e, n, u = self.median_offset_enu
        s = (f"median offset UAV - satellite over {self.n_points} shared points: "
             f"E {e:+.2f} m, N {n:+.2f} m, U {u:+.2f} m")  # fmt: skip
        if self.reference == "satellite alone":
            se, sn, su = self.sigma_enu
            s += (f" (sigma {se:.2f} / {sn:.2f} / {su:.2f} m: {np.max(self.z_enu):.1f} sigma; median "
                  f"point offset {self.median_point_z:.1f} sigma; satellite positions: the "
                  "satellite block adjusted alone)")  # fmt: skip
        else:
            s += " (satellite positions: the raw RPC intersection through the current biases)"
        return s


def _empty_f() -> F64:
    return np.zeros(0)


def _empty_b() -> B:
    return np.zeros(0, dtype=bool)


@dataclass(frozen=True)
class JointResult:
    """Biases ``theta (nb,)``, points ``(J_all, 3)``, UAV poses, bias covariance, iterations.

    ``bias_covariance (nb, nb)`` is the **a-priori** covariance (σ0 = 1: the inverse of the final
    linearisation's information, IRLS weights included), not scaled by the variance of unit
    weight. :func:`blockgraph.solvers.adjust.adjust` scales by default
    (``SolverOptions.scale_covariance=True``): compare with ``scale_covariance=False``, or
    multiply this by ``sigma0_squared`` (``Σ w·s² / redundancy`` over every residual component
    of both parts, ``redundancy`` = used components − unknowns, as ``adjust`` counts them).

    ``iterations`` counts linearisations over all stages; ``converged`` is the final stage's.
    Diagnostics after the final stage (whitened norms ``s``, final IRLS weights, outlier flags by
    the schedule's rule), each in its input's order:

    * ``rpc_norms / rpc_weights / rpc_outliers (K,)``: the satellite problem's observations;
    * ``sat_gcp_norms / sat_gcp_outliers (Q,)``: its GCP priors (``satellite.gcp`` rows);
    * ``uav_obs_norms / uav_obs_weights / uav_obs_outliers (K_uav,)``: UAV observations (NaN /
      0 / False for those not in the graph: check points, undetermined points);
    * ``gps_norms / gps_outliers (I,)``: GPS priors (NaN / False without GPS);
    * ``uav_gcp_norms / uav_gcp_outliers (J_all,)``: UAV GCP priors (NaN / False for non-GCPs).

    ``stages``: one report per robust stage; ``schedule``: the schedule that was run;
    ``consistency``: the pre-solve comparison of the UAV and satellite positions of the shared
    points (:func:`frame_consistency`; None when skipped).
    """

    theta: F64
    points_enu: F64
    world_from_cam_rotation: F64
    centre_enu: F64
    bias_covariance: F64
    iterations: int
    converged: bool
    stages: tuple[StageReport, ...] = ()
    schedule: RobustSchedule = field(default_factory=RobustSchedule.none)
    initial_cost: float = float("nan")
    final_cost: float = float("nan")
    rpc_norms: F64 = field(default_factory=_empty_f)
    rpc_weights: F64 = field(default_factory=_empty_f)
    rpc_outliers: B = field(default_factory=_empty_b)
    sat_gcp_norms: F64 = field(default_factory=_empty_f)
    sat_gcp_outliers: B = field(default_factory=_empty_b)
    uav_obs_norms: F64 = field(default_factory=_empty_f)
    uav_obs_weights: F64 = field(default_factory=_empty_f)
    uav_obs_outliers: B = field(default_factory=_empty_b)
    gps_norms: F64 = field(default_factory=_empty_f)
    gps_outliers: B = field(default_factory=_empty_b)
    uav_gcp_norms: F64 = field(default_factory=_empty_f)
    uav_gcp_outliers: B = field(default_factory=_empty_b)
    consistency: JointConsistency | None = None
    sigma0_squared: float = float("nan")
    redundancy: int = 0

    @property
    def n_outliers(self) -> dict[str, int]:
        """Number of flagged residuals per family."""
        return {
            "rpc": int(np.count_nonzero(self.rpc_outliers)),
            "sat_gcp": int(np.count_nonzero(self.sat_gcp_outliers)),
            "uav_obs": int(np.count_nonzero(self.uav_obs_outliers)),
            "gps": int(np.count_nonzero(self.gps_outliers)),
            "uav_gcp": int(np.count_nonzero(self.uav_gcp_outliers)),
        }


def robust_schedule(robust: RobustSchedule | RobustLoss | str | None) -> RobustSchedule:
    """The schedule for ``robust``: a schedule as is; a loss or its name (``"l2"``, ``"none"``,
    ``"huber"``, ``"tukey"``) as :meth:`RobustSchedule.from_loss`; None: the default
    L2 → Huber → Tukey."""
    if robust is None:
        return RobustSchedule.tukey()
    if isinstance(robust, RobustSchedule):
        return robust
    if isinstance(robust, RobustLoss):
        return RobustSchedule.from_loss(robust)
    if isinstance(robust, str):
        return RobustSchedule.from_loss(RobustLoss.parse(robust))
    raise InvalidInputError(
        f"robust must be a RobustSchedule, a RobustLoss, a loss name or None, got {robust!r}"
    )


def _graph_losses(stage: RobustStage, robust_gps: bool, robust_gcp: bool) -> GraphLosses:
    return GraphLosses(
        image=stage.loss,
        gps=stage.loss if robust_gps else RobustLoss.L2,
        gcp=stage.loss if robust_gcp else RobustLoss.L2,
        threshold=stage.threshold,
    )


class _JointStage:
    """One robust stage of the joint graph: the UAV graph with the stage's robust noise models and
    the satellite objective with the stage's IRLS weights; cost, linearisation, damping."""

    def __init__(self, jb: JointBlock, stage: RobustStage, robust_gps: bool, robust_gcp: bool) -> None:  # fmt: skip
        self.jb = jb
        self.stage = stage
        self.robust_gps, self.robust_gcp = robust_gps, robust_gcp
        self.fg: FrameGraph = build_frame_graph(
            jb.uav, _graph_losses(stage, robust_gps, robust_gcp)
        )
        self.obj = RpcObjective(jb.satellite, stage)
        #: the last two evaluations ``(values, satellite state, families)``: current and trial
        self._cache: list[tuple[gtsam.Values, BlockState, list[LinearizedFamily]]] = []

    def _evaluate(self, values: gtsam.Values) -> tuple[BlockState, list[LinearizedFamily]]:
        for v, state, fams in self._cache:
            if v is values:
                return state, fams
        theta, pts = _satellite_state(self.jb.satellite, values)
        state = BlockState(theta, pts)
        fams = self.obj.families(state)
        if not self.robust_gcp:  # satellite GCP priors plain L2 too (robust=False: weight 1)
            fams = [dataclasses.replace(f, robust=False) if f.name == "gcp" else f for f in fams]
        self._cache = [*self._cache[-1:], (values, state, fams)]
        return state, fams

    def families(self, values: gtsam.Values) -> list[LinearizedFamily]:
        return self._evaluate(values)[1]

    def max_step(self, values: gtsam.Values, trial: gtsam.Values, delta: gtsam.VectorValues, uav_only: Sequence[int]) -> float:  # fmt: skip
        """Largest change of a bias parameter (the model's px units) or point coordinate (m)."""
        a, b = self._evaluate(values)[0], self._evaluate(trial)[0]
        step = float(np.max(np.abs(b.theta - a.theta), initial=0.0))
        step = max(step, float(np.max(np.abs(b.points_enu - a.points_enu), initial=0.0)))
        for j in uav_only:
            step = max(step, float(np.max(np.abs(delta.at(point_key(j))))))
        return step

    def cost(self, values: gtsam.Values, strict: bool) -> float | None:
        """``Σ rho`` of both parts; None (``strict``) if an RPC row cannot be evaluated."""
        fams = self.families(values)
        if strict and any(f.valid is not None and not f.valid.all() for f in fams):
            return None
        _, c_sat = self.obj.weights_and_cost(fams)
        c = c_sat + float(self.fg.graph.error(values))
        return c if np.isfinite(c) else None

    def linearize(self, values: gtsam.Values) -> tuple[gtsam.GaussianFactorGraph, dict[int, F64]]:
        """The joint Gaussian graph at ``values`` and its ``diag(JᵀJ)`` per variable."""
        fams = self.families(values)
        ws, _ = self.obj.weights_and_cost(fams)
        ws = [
            np.maximum(w, _WEIGHT_FLOOR) if f.robust else w for f, w in zip(fams, ws, strict=True)
        ]
        gfg = self.fg.graph.linearize(values)
        diag = _hessian_diagonal(gfg, values.dims())  # the UAV factors (GTSAM's rows)
        _add_family_diagonal(diag, fams, ws)  # the RPC factors, vectorised
        gfg.push_back(jacobian_factor_graph(fams, ws))
        return gfg, diag


def _satellite_state(sat: RpcBlockProblem, values: gtsam.Values) -> tuple[F64, F64]:
    nbk = len(sat.block_dims)
    theta = (
        np.concatenate([np.asarray(values.atVector(bias_key(g)), float) for g in range(nbk)])
        if nbk
        else np.zeros(0)
    )
    pts = np.array([values.atPoint3(point_key(j)) for j in range(sat.n_points)], float)
    return theta, pts.reshape(-1, 3)


def _hessian_diagonal(gfg: gtsam.GaussianFactorGraph, dims: dict[int, int]) -> dict[int, F64]:
    """``diag(JᵀJ)`` per variable of a graph of JacobianFactors."""
    diag = {k: np.zeros(d) for k, d in dims.items()}
    for q in range(gfg.size()):
        f = gfg.at(q)
        if f is None:
            continue
        a, _ = f.jacobian()
        colsq = np.einsum("ij,ij->j", a, a)  # every column at once, then split by variable
        col = 0
        for k in f.keys():
            d = dims[k]
            diag[k] += colsq[col : col + d]
            col += d
    return diag


def _add_family_diagonal(diag: dict[int, F64], fams: Sequence[LinearizedFamily], ws: Sequence[F64]) -> None:  # fmt: skip
    """Add ``diag(JᵀWJ)`` of numpy families to ``diag`` (keys ``bias_key`` / ``point_key``)."""
    for f, w in zip(fams, ws, strict=True):
        if f.jac_block is not None and f.block_index is not None:
            c = np.einsum("k,kmp,kmp->kp", w, f.jac_block, f.jac_block)
            blocks, inv = np.unique(f.block_index, return_inverse=True)
            acc = np.zeros((blocks.size, c.shape[1]))
            np.add.at(acc, inv, c)
            for b, a in zip(blocks.tolist(), acc, strict=True):
                diag[bias_key(b)] += a
        if f.jac_point is not None and f.point_index is not None:
            c = np.einsum("k,kmi,kmi->ki", w, f.jac_point, f.jac_point)
            pts, inv = np.unique(f.point_index, return_inverse=True)
            acc = np.zeros((pts.size, 3))
            np.add.at(acc, inv, c)
            for j, a in zip(pts.tolist(), acc, strict=True):
                diag[point_key(j)] += a


def _damped(gfg: gtsam.GaussianFactorGraph, sqrt_diag: dict[int, F64], lam: float) -> gtsam.GaussianFactorGraph:  # fmt: skip
    """``gfg`` plus Marquardt damping ``λ·diag`` as a zero-mean prior on every variable."""
    out = gtsam.GaussianFactorGraph()
    out.push_back(gfg)
    sl = np.sqrt(lam)
    unit: dict[int, gtsam.noiseModel.Unit] = {}
    for k, sd in sqrt_diag.items():
        n = sd.size
        noise = unit.setdefault(n, gtsam.noiseModel.Unit.Create(n))
        out.push_back(gtsam.JacobianFactor(k, np.diag(sl * sd), np.zeros(n), noise))
    return out


def _run_stage(st: _JointStage, values: gtsam.Values, uav_only: Sequence[int], max_iterations: int,
               tol: float, ftol: float) -> tuple[gtsam.Values, StageReport]:  # fmt: skip
    """Levenberg–Marquardt on one stage (see the module docstring); returns the optimum."""
    _check_start_domain(st, values)
    c0 = st.cost(values, strict=False)
    if c0 is None:
        raise ConvergenceError(f"stage {st.stage.loss.value}: the cost at the start is not finite")
    cost = initial = c0
    lam, nu = _LAMBDA0, 2.0
    it = 0
    term = Termination.MAX_ITERATIONS
    while it < max_iterations:
        gfg, diag = st.linearize(values)
        sqrt_diag = {k: np.sqrt(np.clip(d, _MIN_DIAG, _MAX_DIAG)) for k, d in diag.items()}
        it += 1
        zero_err: float | None = None
        accepted = False
        while lam <= _LAMBDA_MAX:
            try:
                delta = _damped(gfg, sqrt_diag, lam).optimize()
            except RuntimeError:  # indeterminant system: more damping
                lam, nu = lam * nu, nu * 2.0
                continue
            if zero_err is None:
                zero_err = float(gfg.error(gtsam.VectorValues.Zero(delta)))
            pred = zero_err - float(gfg.error(delta))
            trial = values.retract(delta)
            new_cost = st.cost(trial, strict=True)
            step = st.max_step(values, trial, delta, uav_only)
            rho = (cost - new_cost) / pred if new_cost is not None and pred > 0 else -1.0
            if new_cost is not None and (rho > 0 or (pred <= 0 and new_cost <= cost)):
                decrease = cost - new_cost
                values, cost, accepted = trial, new_cost, True
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * min(rho, 1.0) - 1.0) ** 3) if rho > 0 else 1.0
                lam, nu = max(lam, 1e-15), 2.0
                logger.debug("joint %s iteration %d: cost %.6g, max step %.3g, lambda %.3g",
                             st.stage.loss.value, it, cost, step, lam)  # fmt: skip
                if step < tol:
                    term = Termination.STEP_CONVERGED
                elif decrease <= ftol * max(cost + decrease, 1e-300):
                    term = Termination.COST_CONVERGED
                break
            # A rejected step below ``tol`` is convergence only if its cost could be evaluated:
            # a trial that leaves an RPC's domain says nothing about the optimum (before, such
            # rejections shrank the step below tol and were counted as convergence).
            if new_cost is not None and (
                step < tol
                or (abs(cost - new_cost) <= _ROUNDOFF * cost and 0 <= pred <= 1e-10 * cost)
            ):
                term = Termination.STEP_CONVERGED  # at the optimum to round-off
                break
            lam, nu = lam * nu, nu * 2.0
        else:
            term = Termination.DAMPING_LIMIT
        if term is not Termination.MAX_ITERATIONS or not accepted:
            break
    rep = StageReport(st.stage.loss, st.stage.threshold, term, it, initial, cost)
    logger.info("joint stage %s(%.3g): %s after %d iterations, cost %.6g -> %.6g",
                st.stage.loss.value, st.stage.threshold, term.value, it, initial, cost)  # fmt: skip
    return values, rep


def _check_start_domain(st: _JointStage, values: gtsam.Values) -> None:
    """Raise :class:`ConvergenceError` when satellite observation rows cannot be evaluated where
    the stage starts (the point outside the image's RPC ground domain).

    The joint cost is compared over every row (a trial leaving a row's domain is rejected), so
    from such a start every trial would be rejected: before this check the damping grew until
    the step fell below ``tol`` and the solve reported convergence with nothing solved (a UAV
    block 50 km off: 649 rows, 0 iterations, ``converged=True``).
    """
    sat = st.jb.satellite
    bad = np.zeros(sat.observations.size, dtype=bool)
    for sel, f in zip(sat.observations.family_rows().values(), st.families(values), strict=False):
        if f.valid is not None:
            bad[sel] = ~f.valid
    if not bad.any():
        return
    o = sat.observations
    pts = np.unique(o.point_index[bad])
    from_uav = np.zeros(sat.n_points, dtype=bool)
    from_uav[st.jb.shared_points] = True
    n_uav = int(np.count_nonzero(from_uav[pts]))
    named = ", ".join(repr(sat.point_names[j]) for j in pts[:6].tolist())
    raise ConvergenceError(
        f"joint solve: {int(bad.sum())} of {o.size} satellite observation rows ({pts.size} points, "
        f"e.g. {named}{', ...' if pts.size > 6 else ''}) cannot be evaluated at the start: the "
        f"point is outside the image's RPC domain. {n_uav} of these points start where the UAV "
        "block puts them (a UAV block in another frame or CRS, or far from the satellite "
        f"scenes?), {pts.size - n_uav} at the satellite problem's points_enu0; nothing was solved"
    )


def _start_values(jb: JointBlock, fg: FrameGraph) -> tuple[gtsam.Values, list[int]]:
    sat, uav = jb.satellite, jb.uav
    # Poses and UAV-used points from the UAV block: a point the UAV sees starts where the UAV
    # block puts it (cm–dm from its poses at the UAV's GSD; the satellite intersection can be
    # metres off, which costs GN an overshoot of the poses); the others from the satellite problem.
    v = initial_values(uav, fg)
    for j in range(sat.n_points):
        if not v.exists(point_key(j)):
            v.insert(point_key(j), sat.points_enu0[j])
    off = np.concatenate([[0], np.cumsum(sat.block_dims)]).astype(int)
    theta = np.concatenate(sat.thetas0) if sat.thetas0 else np.zeros(0)
    for g in range(len(sat.block_dims)):
        v.insert(bias_key(g), theta[off[g] : off[g + 1]].copy())
    used = fg.point_used.copy()
    used[: sat.n_points] = True
    return v, np.flatnonzero(used).tolist()


def _satellite_alone(sat: RpcBlockProblem) -> tuple[RpcBlockProblem, NDArray[np.int64]]:
    """The satellite problem without the points it cannot intersect by itself (< 2 rays and no
    GCP prior: determined only through the UAV in the joint graph), and the kept indices."""
    o = sat.observations
    keep = np.bincount(o.point_index, minlength=sat.n_points) >= 2
    if sat.gcp is not None and sat.gcp.size:
        keep[sat.gcp.point_index] = True
    idx = np.flatnonzero(keep)
    if idx.size == sat.n_points:
        return sat, idx
    new = np.full(sat.n_points, -1, dtype=np.int64)
    new[idx] = np.arange(idx.size)
    rows = keep[o.point_index]
    obs = RpcReprojection(o.frame, o.images, o.groups, o.image_index[rows], new[o.point_index[rows]],
                          o.uv_px[rows], o.sigma_px[rows])  # fmt: skip
    g = sat.gcp
    gcp = None if g is None else GroundPrior(new[g.point_index], g.points_enu, g.sigma_xy_m, g.sigma_h_m)  # fmt: skip
    names = tuple(sat.point_names[j] for j in idx.tolist())
    return sat.replace(observations=obs, point_names=names, points_enu0=sat.points_enu0[idx], gcp=gcp), idx  # fmt: skip


def _uav_datum_sigma(uav: FrameBlock, gps_rows: NDArray[np.int64], gcp_rows: NDArray[np.int64]) -> F64:  # fmt: skip
    """Sigma (E, N, U) of the UAV block's position as a whole: the better of its GPS and its GCPs
    (median sigma, not divided by sqrt(n): GPS errors are largely common to a flight)."""
    out = np.full(3, np.inf)
    for rows, sh, sv in ((gps_rows, uav.gps_sigma_h_m, uav.gps_sigma_v_m),
                         (gcp_rows, uav.control_sigma_h_m, uav.control_sigma_v_m)):  # fmt: skip
        if rows.size:
            h, v = float(np.median(sh[rows])), float(np.median(sv[rows]))
            out = np.minimum(out, [h, h, v])
    return out


def frame_consistency(
    jb: JointBlock, robust: RobustSchedule | RobustLoss | str | None = None
) -> JointConsistency:
    """Compare the shared points' UAV positions with the satellite block's own (before solving).

    The satellite position of a shared point is the satellite block adjusted **alone** (its GCPs,
    bias priors and rays, schedule ``robust`` — :func:`solve_joint` passes its own), with its
    posterior sigma (a-priori, scaled by σ0² when that exceeds 1). The UAV position is the UAV
    block's start (what its GPS / GCPs put there; the joint solve starts from it).

    Statistic: the median offset UAV − satellite per component over the shared points, divided
    by ``sigma = sqrt(mean_j(σ_sat,j)² + σ_uav²)``. The satellite part of a point's error is
    mostly common to the patch (the bias), so the offsets are correlated: the sigma of their mean
    is at most the mean of their sigmas (Cauchy–Schwarz on the covariance), which is used (for
    the median: the same for the common part, 1.25/sqrt(n) of it for the rest). ``σ_uav``: the
    UAV block's datum (:func:`_uav_datum_sigma`). Each point's largest ``|offset| / sigma`` (its
    own sigmas) is also taken; their median is large when the points are not the same points.
    Levels: see ``_Z_WARN`` / ``_Z_GROSS``.

    When the satellite block has no GCP (a bias prior alone does not position it) or is not
    determined by them, the raw intersection through ``thetas0`` is compared and only a median
    offset beyond ``_RAW_RPC_LIMIT_M`` counts.
    """
    if not isinstance(jb, JointBlock):
        raise InvalidInputError(f"frame_consistency needs a JointBlock, got {type(jb).__name__}")
    schedule = robust_schedule(robust)
    sat, uav = jb.satellite, jb.uav
    j_sat = sat.n_points
    _, gps_rows, gcp_rows, used = factor_rows(uav)
    cand = np.flatnonzero(used[:j_sat] & np.isfinite(uav.points_enu[:j_sat]).all(axis=1))
    nan3 = np.full(3, np.nan)

    def unchecked(reason: str) -> JointConsistency:
        return JointConsistency(0, nan3, nan3, nan3, float("nan"), "none", "unchecked", reason)

    if not cand.size:
        return unchecked("no shared point in the UAV graph")
    s_uav = _uav_datum_sigma(uav, gps_rows, gcp_rows)
    if not np.isfinite(s_uav).all():
        return unchecked("the UAV block has no GPS or GCP of its own")
    r = None
    # Only satellite GCPs give the satellite block a position of its own: a zero-mean bias prior
    # alone is a regulariser, not a measurement (the benchmark's 5 px prior vs its ~25 px raw
    # bias put the satellite-alone patch 169 m high at 24 m sigma: a false 7-sigma warning);
    # without GCPs the raw intersection (the prior's mean) is the reference, with its wide limit.
    if sat.gcp is not None and sat.gcp.size:
        sub, kept = _satellite_alone(sat)
        try:
            r = adjust(sub, SolverOptions(robust=schedule, scale_covariance=False))
        except BlockgraphError as e:  # e.g. its biases not determined by its GCPs
            logger.info("consistency check: the satellite block alone cannot be adjusted (%s); "
                        "comparing with the raw RPC intersection", str(e).splitlines()[0])  # fmt: skip
    if r is not None:
        loc = np.full(j_sat, -1, dtype=np.int64)
        loc[kept] = np.arange(kept.size)
        js = cand[loc[cand] >= 0]
        if not js.size:
            return unchecked("no shared point is intersected by the satellite images alone")
        s0 = float(r.sigma0_squared) if np.isfinite(r.sigma0_squared) else 1.0
        sig_sat = r.points_sigma_enu[loc[js]] * np.sqrt(max(1.0, s0))
        d = uav.points_enu[js] - r.points_enu[loc[js]]
        med = np.median(d, axis=0)
        sigma = np.sqrt(np.mean(sig_sat, axis=0) ** 2 + s_uav**2)
        z = np.abs(med) / sigma
        zj = float(np.median(np.max(np.abs(d) / np.sqrt(sig_sat**2 + s_uav**2), axis=1)))
        worst = max(float(np.max(z)), zj)
        level = "gross" if worst > _Z_GROSS else "moderate" if worst > _Z_WARN else "ok"
        return JointConsistency(js.size, med, sigma, z, zj, "satellite alone", level)
    pts, det = forward_intersection(sat.observations, sat.thetas0, j_sat, points_enu0=sat.points_enu0)  # fmt: skip
    js = cand[det[cand]]
    if not js.size:
        return unchecked("no shared point is intersected by the satellite images alone")
    med = np.median(uav.points_enu[js] - pts[js], axis=0)
    level = "gross" if np.max(np.abs(med)) > _RAW_RPC_LIMIT_M else "ok"
    return JointConsistency(js.size, med, nan3, nan3, float("nan"), "raw RPC", level,
                            "the satellite block alone is not determined")  # fmt: skip


def _consistency_message(c: JointConsistency) -> str:
    return (
        f"the UAV block and the satellite block disagree on where their shared points are: "
        f"{c.describe()}. Likely causes: the UAV coordinates are in another frame or CRS than "
        "the satellite problem's LocalFrame (re-express the block in that frame: "
        "frame_block_in_frame), heights of another datum (geoid / orthometric vs ellipsoidal: a "
        "uniform U offset of tens of m), or UAV point j is not the satellite's point j (match "
        "the points by name: JointBlock.aligned / align_uav_block); or the "
        "satellite block's own control is wrong (a GCP blunder). solve_joint(check_consistency=False) skips this check"
    )


def _check_options(max_iterations: int, tol: float, stage_ftol: float, ftol: float) -> None:
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:  # fmt: skip
        raise InvalidInputError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    for name, v in (("tol", tol), ("stage_ftol", stage_ftol), ("ftol", ftol)):
        if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v >= 0):
            raise InvalidInputError(f"{name} must be a finite number >= 0, got {v!r}")


def solve_joint(
    jb: JointBlock,
    *,
    max_iterations: int = 50,
    tol: float = 1e-6,
    robust: RobustSchedule | RobustLoss | str | None = None,
    robust_gps: bool = True,
    robust_gcp: bool = True,
    stage_ftol: float = 1e-5,
    ftol: float = 1e-10,
    check_consistency: bool = True,
    max_bias_sigma_px: float | None = MAX_BIAS_SIGMA_PX,
) -> JointResult:
    """Robust damped Gauss–Newton on the joint graph (see the module docstring).

    * ``robust``: the IRLS schedule for both parts (default None: L2 → Huber 1.345 → Tukey 4.685,
      like the satellite and UAV engines; ``RobustSchedule.none()`` or ``"l2"``: plain least
      squares, the behaviour before robust stages existed; a loss or its name: that schedule);
      the schedule's ``outlier_threshold`` sets the flagging norm;
    * ``robust_gps`` / ``robust_gcp``: apply the loss to the UAV GPS priors / to the GCP priors
      of both parts too (otherwise those stay L2 and are flagged only by their norm);
    * ``max_iterations``: linearisations per stage; ``tol``: a stage converges when no bias
      parameter or point coordinate moves by more than this; ``ftol``: or when an accepted step
      decreases the cost by at most this fraction (robust stages: ``stage_ftol``, as
      :class:`~blockgraph.solvers.adjust.SolverOptions`);
    * ``check_consistency``: before solving, compare the shared points' UAV positions with the
      satellite block's own (:func:`frame_consistency`): a gross disagreement (a UAV block in
      another frame, km off) raises :class:`InvalidInputError` stating the median offset, a
      moderate one (e.g. +30 m heights: geoid vs ellipsoid) is logged as a warning; the
      outcome is ``JointResult.consistency``. False skips it;
    * ``max_bias_sigma_px``: as the satellite engine, a bias parameter whose posterior sigma
      (``bias_covariance``, a-priori) exceeds this is practically undetermined: the solve raises
      :class:`UnderconstrainedError` naming it (e.g. no satellite GCP and a UAV with 30 m GPS:
      175 px). None disables the check.

    Raises :class:`ConvergenceError` when satellite rows cannot be evaluated at the start (a
    point outside an RPC's domain).
    """
    if not isinstance(jb, JointBlock):
        raise InvalidInputError(f"solve_joint needs a JointBlock, got {type(jb).__name__}")
    _check_options(max_iterations, tol, stage_ftol, ftol)
    if max_bias_sigma_px is not None and not (
        isinstance(max_bias_sigma_px, (int, float, np.floating)) and max_bias_sigma_px > 0
    ):
        raise InvalidInputError(
            f"max_bias_sigma_px must be a positive number or None, got {max_bias_sigma_px!r}"
        )
    schedule = robust_schedule(robust)
    _check_uav_priors_near(jb.uav)
    consistency = frame_consistency(jb, schedule) if check_consistency else None
    if consistency is not None and consistency.level == "gross":
        raise InvalidInputError(_consistency_message(consistency))
    if consistency is not None and consistency.level == "moderate":
        logger.warning("%s", _consistency_message(consistency).replace("disagree", "moderately disagree", 1))  # fmt: skip
    sat, uav = jb.satellite, jb.uav
    fg0 = build_frame_graph(uav)  # L2: start values, and the whitened norms at the end
    values, used = _start_values(jb, fg0)
    uav_only = [j for j in used if j >= sat.n_points]
    reports: list[StageReport] = []
    st: _JointStage | None = None
    for q, stage in enumerate(schedule.stages):
        st = _JointStage(jb, stage, robust_gps, robust_gcp)
        # as the satellite engine: only a final L2 stage runs to ``ftol``; a robust stage's IRLS
        # converges linearly (a two-ray tie point can creep towards rejecting one ray)
        tight = q == len(schedule.stages) - 1 and stage.loss is RobustLoss.L2
        values, rep = _run_stage(st, values, uav_only, max_iterations, tol, ftol if tight else max(ftol, stage_ftol))  # fmt: skip
        reports.append(rep)
    assert st is not None  # RobustSchedule has at least one stage
    theta, _ = _satellite_state(sat, values)
    points = uav.points_enu.copy()
    for j in used:
        points[j] = values.atPoint3(point_key(j))
    rot = np.empty((uav.n_images, 3, 3))
    centre = np.empty((uav.n_images, 3))
    for i in range(uav.n_images):
        pose = values.atPose3(pose_key(i))
        rot[i], centre[i] = pose.rotation().matrix(), pose.translation()
    s = _uav_norms(fg0, values)
    uav_w = _uav_weights(st, fg0, s)
    cov = _bias_covariance(st, fg0, values, uav_w)
    if max_bias_sigma_px is not None:
        _check_practically_determined(sat, cov, float(max_bias_sigma_px))
    diag = _diagnostics(st, fg0, values, schedule, s, uav_w)
    s0sq, redundancy = _sigma0_squared(st, fg0, values, s, uav_w)
    if np.isfinite(s0sq) and s0sq > SIGMA0_SQ_WARN:
        # (review 9: UAV control in lon/lat ended "converged", consistency "ok", σ0² 272,218)
        logger.warning(
            "the joint solution's variance of unit weight is %.3g (about 1 expected): the "
            "observations disagree with their sigmas by a factor %.3g — check the units and frames "
            "of the UAV control and GPS (ENU metres in the UAV block's frame), the sigmas, and the "
            "outliers", s0sq, float(np.sqrt(s0sq)),
        )  # fmt: skip
    return JointResult(
        theta,
        points,
        rot,
        centre,
        cov,
        int(sum(r.iterations for r in reports)),
        reports[-1].termination.converged,
        stages=tuple(reports),
        schedule=schedule,
        initial_cost=reports[0].initial_cost,
        final_cost=reports[-1].final_cost,
        consistency=consistency,
        sigma0_squared=s0sq,
        redundancy=redundancy,
        **diag,
    )


#: a joint solution whose σ0² exceeds this (σ0 > 10: residuals ten times their sigmas) is warned about
SIGMA0_SQ_WARN = 100.0
#: UAV GCP / GPS priors whose median offset from the block's start exceeds this many sigmas and
#: ``_PRIOR_FAR_M`` are refused before the solve (another unit or frame, e.g. lon/lat as ENU)
_PRIOR_FAR_SIGMAS = 1000.0
_PRIOR_FAR_M = 100.0


def _check_uav_priors_near(uav: Any) -> None:
    """Refuse UAV GCP or GPS priors far from where the UAV block starts (its points and camera
    centres): a median offset above ``_PRIOR_FAR_SIGMAS`` sigmas and ``_PRIOR_FAR_M`` metres is no
    disagreement a robust loss can sort out but another unit or frame (lon/lat given as ENU)."""
    checks = []
    ctrl = np.flatnonzero(
        np.isfinite(uav.control_enu).all(axis=1) & np.isfinite(uav.points_enu).all(axis=1)
    )
    if ctrl.size:
        d = uav.control_enu[ctrl] - uav.points_enu[ctrl]
        sig = np.column_stack([uav.control_sigma_h_m[ctrl]] * 2 + [uav.control_sigma_v_m[ctrl]])
        checks.append(("GCP control (control_enu)", d, sig, "the block's points"))
    gps = np.flatnonzero(np.isfinite(uav.gps_enu).all(axis=1))
    if gps.size:
        d = uav.gps_enu[gps] - uav.centre_enu[gps]
        sig = np.column_stack([uav.gps_sigma_h_m[gps]] * 2 + [uav.gps_sigma_v_m[gps]])
        checks.append(("GPS (gps_enu)", d, sig, "the camera centres"))
    for what, d, sig, where in checks:
        dist = float(np.median(np.linalg.norm(d, axis=1)))
        z = float(np.median(np.linalg.norm(d / sig, axis=1)))
        if dist > _PRIOR_FAR_M and z > _PRIOR_FAR_SIGMAS:
            raise InvalidInputError(
                f"joint block: the UAV {what} lies a median {dist:.4g} m ({z:.3g} sigmas) from {where} "
                "the UAV block starts at: priors must be ENU metres in the UAV block's frame (not lon/lat "
                "or another CRS: LocalFrame.enu_from_geodetic, frames.map_crs.enu_from_map)"
            )


def _sigma0_squared(st: _JointStage, fg0: FrameGraph, values: gtsam.Values, s: F64, uav_w: F64) -> tuple[float, int]:  # fmt: skip
    """``(σ0², redundancy)`` at the solution, counted as :mod:`blockgraph.solvers.adjust` does: a
    residual component is used when its final weight exceeds 1e-12; σ0² = Σ w·s² / redundancy
    (NaN when the redundancy is not positive)."""
    fams = st.families(values)
    ws, _ = st.obj.weights_and_cost(fams)
    used, wsum = 0, 0.0
    for f, w in zip(fams, ws, strict=True):
        used += int(np.count_nonzero(w > 1e-12)) * f.dim
        wsum += float(np.sum(w * np.einsum("km,km->k", f.residual, f.residual)))
    dims = np.array([fg0.graph.at(q).dim() for q in range(fg0.graph.size())], dtype=np.int64)
    used += int(np.sum(dims[uav_w > 1e-12]))
    wsum += float(np.sum(uav_w * s * s))
    redundancy = used - int(sum(values.dims().values()))
    return (wsum / redundancy if redundancy > 0 else float("nan")), redundancy


def _check_practically_determined(sat: RpcBlockProblem, cov: F64, limit_px: float) -> None:
    """:class:`UnderconstrainedError` naming the bias parameters whose posterior sigma exceeds
    ``limit_px`` (:func:`~blockgraph.solvers.rank.check_bias_sigmas`, as the satellite engine's
    ``check_practically_determined``)."""
    from blockgraph.solvers.rank import check_bias_sigmas

    check_bias_sigmas(
        sat.param_names, np.sqrt(np.maximum(np.diag(cov), 0.0)), limit_px, where=" by the joint block",
        advice="The UAV points control only their patch, and only as well as the UAV's GPS / GCPs: "
        "add satellite GCPs (spread over the images), a better-controlled UAV block, a simpler bias "
        "model or a bias prior.",
    )  # fmt: skip


def _uav_norms(fg0: FrameGraph, values: gtsam.Values) -> F64:
    """Whitened norm of every UAV factor (``sqrt(2·error)`` of the L2 graph), in factor order."""
    err = np.array([fg0.graph.at(q).error(values) for q in range(fg0.graph.size())], float)
    return np.sqrt(2.0 * np.maximum(err, 0.0))


def _uav_weights(st: _JointStage, fg0: FrameGraph, s: F64) -> F64:
    """The final stage's IRLS weight of every UAV factor (1 where the loss does not apply)."""
    w = np.ones(s.size)
    n_o, n_g, n_c = len(fg0.obs_rows), len(fg0.gps_rows), len(fg0.gcp_rows)
    w[:n_o] = st.stage.weight(s[:n_o])
    if st.robust_gps:
        w[n_o : n_o + n_g] = st.stage.weight(s[n_o : n_o + n_g])
    if st.robust_gcp:
        w[n_o + n_g : n_o + n_g + n_c] = st.stage.weight(s[n_o + n_g : n_o + n_g + n_c])
    return w


def _scaled(f: gtsam.GaussianFactor, dims: dict[int, int], scale: float) -> gtsam.JacobianFactor:
    a, b = f.jacobian()
    keys = list(f.keys())
    cols = np.cumsum([0] + [dims[k] for k in keys])
    blocks = [a[:, cols[t] : cols[t + 1]] * scale for t in range(len(keys))]
    unit = gtsam.noiseModel.Unit.Create(b.size)
    if len(keys) == 1:
        return gtsam.JacobianFactor(keys[0], blocks[0], b * scale, unit)
    if len(keys) == 2:
        return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], b * scale, unit)
    return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], keys[2], blocks[2], b * scale, unit)  # fmt: skip


def _bias_covariance(st: _JointStage, fg0: FrameGraph, values: gtsam.Values, uav_w: F64) -> F64:
    """Bias covariance from ``gtsam.Marginals`` on the final stage's (weighted) linearisation.

    As the RPC rows' IRLS weights, the UAV factors' are floored at 1e-6 here: a factor the final
    loss rejected (Tukey weight 0) enters with ``sqrt(1e-6)`` of its L2 rows (GTSAM's robust
    model gives it none), so a pose or point whose every factor was rejected stays determined.
    """
    nbk = len(st.jb.satellite.block_dims)
    if not nbk:
        return np.zeros((0, 0))
    gfg, _ = st.linearize(values)
    low = np.flatnonzero(uav_w < _WEIGHT_FLOOR)
    if low.size:
        lin0 = fg0.graph.linearize(values)
        dims = values.dims()
        for q in low.tolist():
            gfg.push_back(_scaled(lin0.at(q), dims, np.sqrt(_WEIGHT_FLOOR - uav_w[q])))
    keys = gtsam.KeyVector([bias_key(g) for g in range(nbk)])
    lin = gtsam.NonlinearFactorGraph()
    for k in range(gfg.size()):
        lin.add(gtsam.LinearContainerFactor(gfg.at(k), values))
    try:
        return np.asarray(gtsam.Marginals(lin, values).jointMarginalCovariance(keys).fullMatrix())
    except RuntimeError as e:
        raise ConvergenceError(
            f"joint covariance: the final system is singular{_near_variable(e, st.jb.uav, st.jb.satellite)}; the "
            "solution is not determined there (e.g. an image or point left without usable factors)"
        ) from None


def _near_variable(e: Exception, uav: FrameBlock, sat: RpcBlockProblem | None = None) -> str:
    """``" near image 'x' (pose x18)"`` from GTSAM's indeterminant-system message, or ``""``."""
    sym = indeterminate_symbol(e)
    if sym is None:
        return ""
    c, i = sym
    if c == "x" and i < uav.n_images:
        return f" near UAV image {uav.image_names[i]!r} (pose x{i})"
    if c == "p" and i < uav.n_points:
        return f" near point {uav.point_names[i]!r} (p{i})"
    if sat is not None and c == "b" and i < len(sat.groups):
        return f" near bias group {sat.groups[i].name!r} (b{i})"
    return f" near variable {c}{i}"


def _diagnostics(st: _JointStage, fg0: FrameGraph, values: gtsam.Values, schedule: RobustSchedule,
                 s: F64, uav_w: F64) -> dict[str, Any]:  # fmt: skip
    sat, uav = st.jb.satellite, st.jb.uav
    fams = st.families(values)
    ws, _ = st.obj.weights_and_cost(fams)
    k = sat.observations.size
    rpc_n, rpc_w = np.full(k, np.nan), np.zeros(k)
    rows = sat.observations.family_rows()
    for sel, f, w in zip(rows.values(), fams, ws, strict=False):
        n = f.norms()
        rpc_n[sel] = np.where(f.valid, n, np.nan) if f.valid is not None else n
        rpc_w[sel] = w
    nq = sat.gcp.size if sat.gcp is not None else 0
    gcp_n = fams[len(rows)].norms() if nq else np.zeros(0)
    n_o, n_g = len(fg0.obs_rows), len(fg0.gps_rows)
    obs_n = np.full(uav.obs_image.size, np.nan)
    obs_n[fg0.obs_rows] = s[:n_o]
    gps_n = np.full(uav.n_images, np.nan)
    gps_n[fg0.gps_rows] = s[n_o : n_o + n_g]
    ugcp_n = np.full(uav.n_points, np.nan)
    ugcp_n[fg0.gcp_rows] = s[n_o + n_g : n_o + n_g + len(fg0.gcp_rows)]
    obs_w = np.zeros(uav.obs_image.size)
    obs_w[fg0.obs_rows] = uav_w[:n_o]

    def flag(n: F64) -> B:
        return np.asarray(np.isfinite(n) & schedule.outliers(np.nan_to_num(n, nan=0.0)), bool)

    return {
        "rpc_norms": rpc_n,
        "rpc_weights": rpc_w,
        "rpc_outliers": flag(rpc_n),
        "sat_gcp_norms": gcp_n,
        "sat_gcp_outliers": flag(gcp_n),
        "uav_obs_norms": obs_n,
        "uav_obs_weights": obs_w,
        "uav_obs_outliers": flag(obs_n),
        "gps_norms": gps_n,
        "gps_outliers": flag(gps_n),
        "uav_gcp_norms": ugcp_n,
        "uav_gcp_outliers": flag(ugcp_n),
    }


def _uav_singular(what: str, e: Exception, uav: FrameBlock) -> ConvergenceError:
    """GTSAM's indeterminant-system RuntimeError of the UAV-only solve as a ConvergenceError
    naming the image / point (not GTSAM's raw key), as :func:`solve_joint` does."""
    return ConvergenceError(
        f"UAV-only {what}: the system is singular{_near_variable(e, uav)}; the UAV block alone "
        "does not determine it: its datum too weak (GPS / GCP sigmas so large that it is "
        "numerically free, e.g. 1e4 m) or an image / point without usable factors"
    )


def _solve_uav_values(uav: FrameBlock, schedule: RobustSchedule, robust_gps: bool, robust_gcp: bool) -> tuple[gtsam.Values, FrameGraph]:  # fmt: skip
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(100)
    result: gtsam.Values | None = None
    fg: FrameGraph | None = None
    for stage in schedule.stages:
        fg = build_frame_graph(uav, _graph_losses(stage, robust_gps, robust_gcp))
        start = initial_values(uav, fg) if result is None else result
        try:
            result = gtsam.LevenbergMarquardtOptimizer(fg.graph, start, params).optimize()
        except RuntimeError as e:
            raise _uav_singular("solve", e, uav) from None
    assert fg is not None and result is not None
    return result, fg


def _uav_marginals(uav: FrameBlock, fg: FrameGraph, values: gtsam.Values) -> gtsam.Marginals:
    try:
        return gtsam.Marginals(fg.graph, values)
    except RuntimeError as e:
        raise _uav_singular("marginals", e, uav) from None


def solve_uav(
    uav: FrameBlock,
    *,
    robust: RobustSchedule | RobustLoss | str | None = RobustLoss.L2,
    robust_gps: bool = True,
    robust_gcp: bool = True,
) -> tuple[gtsam.Values, gtsam.Marginals]:
    """The UAV block alone (GTSAM LM on its built-in factors) and its marginals.

    ``robust``: default L2 (the two-step baseline as it was); a schedule / loss runs its stages,
    each LM from the previous optimum, with GTSAM robust noise models; marginals on the last.
    A singular system (GTSAM's indeterminant-system error) is a :class:`ConvergenceError`
    naming the image or point.
    """
    values, fg = _solve_uav_values(uav, robust_schedule(robust), robust_gps, robust_gcp)
    return values, _uav_marginals(uav, fg, values)


def marginal_point_priors(
    uav: FrameBlock,
    points: Sequence[int],
    *,
    fixed_sigma_m: float | None = None,
    robust: RobustSchedule | RobustLoss | str | None = RobustLoss.L2,
) -> GroundPrior:
    """Ground priors on ``points`` (satellite indices = UAV indices) from the UAV-only solution.

    With ``fixed_sigma_m`` every prior gets that sigma (the "UAV points exported as fixed GCPs"
    baseline; no marginals are computed); otherwise the UAV's marginal sigmas (horizontal: the
    larger of E and N). ``robust``: the UAV-only solve's schedule (:func:`solve_uav`; default
    L2). A singular UAV system is a :class:`ConvergenceError` naming the image or point.
    """
    values, fg = _solve_uav_values(uav, robust_schedule(robust), True, True)
    pj = np.array([int(j) for j in points if values.exists(point_key(int(j)))], dtype=np.int64)
    xyz = np.array([values.atPoint3(point_key(int(j))) for j in pj]).reshape(-1, 3)
    if fixed_sigma_m is not None:
        sxy = np.full(pj.size, fixed_sigma_m)
        sh = np.full(pj.size, fixed_sigma_m)
    else:
        marg = _uav_marginals(uav, fg, values)
        try:
            var = np.array([np.diag(marg.marginalCovariance(point_key(int(j)))) for j in pj])
        except RuntimeError as e:
            raise _uav_singular("marginals", e, uav) from None
        var = var.reshape(-1, 3)
        sxy = np.sqrt(np.maximum(var[:, 0], var[:, 1]))
        sh = np.sqrt(var[:, 2])
    return GroundPrior(pj, xyz, sxy, sh)

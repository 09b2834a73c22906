"""Satellite RPC block adjustment end to end: solve, corrected models, accuracy, write-back, outputs.

:func:`adjust_satellite` is the one library call behind ``blockgraph adjust satellite``;
:func:`write_satellite_outputs` writes the output folder (report.json, residuals.csv, points.csv,
rpc/<image>_RPC.TXT, residuals.png) atomically.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.accuracy import (
    AccuracySummary,
    PointErrors,
    point_errors,
    relabel,
    summarise,
)
from blockgraph.analysis.block_outputs import (
    previous_outputs,
    solution_report,
    tie_summary,
    write_block_files,
)
from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.bias import BiasGroup, BiasModel, evaluate_bias
from blockgraph.factors.robust import RobustLoss, RobustSchedule
from blockgraph.graphs.observations import PointRole, sigma_problem
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.graphs.satellite_block import (
    DEFAULT_GCP_SIGMA_H_M,
    DEFAULT_GCP_SIGMA_XY_M,
    BiasScope,
    ProblemInfo,
    SatelliteBlock,
)
from blockgraph.sensors.rpc.correction import CorrectedRpc, WriteBack, write_back
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.lm import LMOptions
from blockgraph.solvers.rank import RPC_WORDING, RankWording, rejected_redundancy_message
from blockgraph.solvers.result import AdjustmentResult, BlockSolution

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

__all__ = [
    "SatelliteOptions",
    "SatelliteAdjustment",
    "adjust_satellite",
    "write_satellite_outputs",
    "corrected_models",
    "RejectedGcps",
    "rejected_gcps",
    "control_warnings",
    "solution_warnings",
]


@dataclass(frozen=True)
class SatelliteOptions:
    """Options of a satellite adjustment (the defaults of ``blockgraph adjust satellite``).

    ``bias``, ``scope`` and ``robust`` take their enum or its value as a string
    (case-insensitive: ``bias="shift-drift"``, ``scope="virtual-strip"``, ``robust="huber"``),
    converted here; ``gcp_ids`` is a sequence of point ids (a bare string is refused)."""

    bias: BiasModel = BiasModel.AFFINE
    scope: BiasScope = BiasScope.SCENE
    robust: RobustLoss = RobustLoss.TUKEY
    tukey_threshold: float = 4.685
    gcp_sigma_xy_m: float = DEFAULT_GCP_SIGMA_XY_M
    gcp_sigma_h_m: float = DEFAULT_GCP_SIGMA_H_M
    bias_prior_sigma_px: float | None = None
    max_iterations: int = 50
    gcp_ids: tuple[str, ...] | None = None
    #: a bias parameter whose posterior sigma exceeds this is practically undetermined (the
    #: block is ill-conditioned, e.g. a poly2 from as many GCPs as parameters): the adjustment
    #: stops with UnderconstrainedError naming it. None disables the check.
    max_bias_sigma_px: float | None = 50.0

    def __post_init__(self) -> None:
        # the modes may be given as their enum's values ("affine", "virtual-strip", "huber"),
        # case-insensitive; anything else is refused here, naming the valid values
        own = "SatelliteOptions"
        object.__setattr__(self, "bias", enum_option(own, "bias", self.bias, BiasModel))
        object.__setattr__(self, "scope", enum_option(own, "scope", self.scope, BiasScope))
        object.__setattr__(self, "robust", enum_option(own, "robust", self.robust, RobustLoss))
        for name in ("gcp_sigma_xy_m", "gcp_sigma_h_m", "tukey_threshold"):
            v = number_option("SatelliteOptions", name, getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"option {name} must be positive, got {v}")
        for name in ("bias_prior_sigma_px", "max_bias_sigma_px"):
            v = getattr(self, name)
            if v is not None and not (
                np.isfinite(number_option("SatelliteOptions", name, v)) and v > 0
            ):
                raise InvalidInputError(f"option {name} must be positive or None, got {v}")
        # the bounds every sigma of a block is held to (MIN_SIGMA_M / MIN_SIGMA_PX; bias priors
        # are in image pixels), named by these options' own fields (before: refused downstream
        # under SolverOptions' / SatelliteBlock.problem's argument names)
        for name, unit in (("gcp_sigma_xy_m", "m"), ("gcp_sigma_h_m", "m"), ("bias_prior_sigma_px", "px")):  # fmt: skip
            v = getattr(self, name)
            why = None if v is None else sigma_problem(v, unit)
            if why is not None:
                raise InvalidInputError(f"SatelliteOptions.{name} {why}")
        it = self.max_iterations
        if isinstance(it, bool) or not isinstance(it, (int, np.integer)):
            raise InvalidInputError(
                f"SatelliteOptions(max_iterations=...): expected an int, got {type(it).__name__} {it!r}"
            )
        if self.max_iterations < 1:
            raise InvalidInputError(f"max_iterations must be >= 1, got {self.max_iterations}")
        object.__setattr__(
            self, "gcp_ids", id_tuple_option("SatelliteOptions", "gcp_ids", self.gcp_ids)
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "bias": self.bias.value,
            "scope": self.scope.value,
            "robust": self.robust.value,
            "tukey_threshold": self.tukey_threshold,
            "gcp_sigma_xy_m": self.gcp_sigma_xy_m,
            "gcp_sigma_h_m": self.gcp_sigma_h_m,
            "bias_prior_sigma_px": self.bias_prior_sigma_px,
            "max_iterations": self.max_iterations,
            "max_bias_sigma_px": self.max_bias_sigma_px,
        }

    def solver_options(self) -> SolverOptions:
        schedule = (
            RobustSchedule.tukey(self.tukey_threshold)
            if self.robust is RobustLoss.TUKEY
            else RobustSchedule.from_loss(self.robust)
        )
        return SolverOptions(
            robust=schedule,
            lm=LMOptions(max_iterations=self.max_iterations),
            bias_prior_sigma_px=self.bias_prior_sigma_px,
        )


E = TypeVar("E", BiasModel, BiasScope, RobustLoss)


#: the under-constrained message of :func:`adjust_satellite`: its API option is
#: ``SatelliteOptions.bias_prior_sigma_px`` (``adjust``'s default names ``SolverOptions``')
SATELLITE_WORDING = RankWording(
    parameters=RPC_WORDING.parameters,
    priors=RPC_WORDING.priors,
    advice="Add GCPs, observations or weak bias priors (--bias-prior-sigma on the command line, "
    "SatelliteOptions.bias_prior_sigma_px in the API).",
)


def enum_option(owner: str, name: str, value: object, kind: type[E]) -> E:
    """``value`` as a ``kind`` member: the member itself, or one of its values as a string
    (case-insensitive, ``kind.parse``); anything else is an :class:`InvalidInputError` naming
    ``owner(name=...)``, what was given and the valid values."""
    if isinstance(value, kind):
        return value
    valid = sorted({m.value for m in kind})
    if isinstance(value, str):
        try:
            return kind.parse(value)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{owner}({name}={value!r}): {exc}") from None
    raise InvalidInputError(
        f"{owner}({name}=...): expected a {kind.__name__} or one of the strings {valid}, got "
        f"{type(value).__name__} {value!r}"
    )


def number_option(owner: str, name: str, value: object) -> float:
    """``value`` as a float when it is a real number (not a bool, not a string), else an
    :class:`InvalidInputError` naming ``owner(name=...)`` and what was given."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(
            f"{owner}({name}=...): expected a number, got {type(value).__name__} {value!r}"
        )
    return float(value)


def id_tuple_option(owner: str, name: str, value: object) -> tuple[str, ...] | None:
    """A point-id subset (``gcp_ids``) as a tuple of strings, or None. A bare string is refused
    (iterated, it would be its characters), as is any element that is not a string."""
    if value is None:
        return None
    if isinstance(value, (str, bytes)):
        raise InvalidInputError(
            f"{owner}({name}={value!r}): expected a sequence of point ids, got one string; "
            f"write {name}=({value!r},) for a single id"
        )
    if not isinstance(value, Iterable) or isinstance(value, Mapping):
        raise InvalidInputError(
            f"{owner}({name}=...): expected a sequence of point ids, got {type(value).__name__} {value!r}"
        )
    ids = tuple(value)
    bad = [v for v in ids if not isinstance(v, str)]
    if bad:
        raise InvalidInputError(
            f"{owner}({name}=...): point ids are strings, got {type(bad[0]).__name__} {bad[0]!r}"
        )
    return ids


def refuse_rejected_redundancy(result: BlockSolution, loss: str, pairs: Sequence[str] = ()) -> None:
    """Raise :class:`UnderconstrainedError` when the redundancy is negative because the robust
    loss rejected observations or GCP priors (how many, ``pairs``: the first rejected image
    observations named, the median normalised residual) — the solution is not determined by
    what the loss kept. Returns when the redundancy is not negative or nothing was rejected."""
    if result.redundancy >= 0:
        return
    n_rejected = int(np.count_nonzero(~(result.weights > 1e-12)))
    g_rejected = int(np.count_nonzero(~(result.gcp_weights > 1e-12)))
    if not (n_rejected or g_rejected):
        return
    named = (
        f" (e.g. {', '.join(pairs)}{', ...' if n_rejected > len(pairs) else ''})" if pairs else ""
    )
    norm = np.linalg.norm(np.atleast_2d(result.residuals_whitened), axis=-1)
    med = float(np.nanmedian(norm)) if norm.size else float("nan")
    raise UnderconstrainedError(
        rejected_redundancy_message(
            loss,
            n_rejected,
            int(result.weights.size),
            g_rejected,
            int(result.gcp_weights.size),
            result.redundancy,
            med,
            named,
        )
    )


def check_practically_determined(
    result: AdjustmentResult, opts: SatelliteOptions, problem: RpcBlockProblem | None = None
) -> None:
    """Raise :class:`UnderconstrainedError` for a negative redundancy or bias parameters whose
    posterior sigma exceeds ``opts.max_bias_sigma_px`` (named), as :func:`adjust_satellite` does.

    When the redundancy is negative only because the robust loss rejected observations, the
    message says so (how many, the first ones named when ``problem`` is given, the median
    normalised residual) instead of asking for more data the user already gave."""
    if result.redundancy < 0:
        pairs: list[str] = []
        if problem is not None:
            o = problem.observations
            pairs = [f"({result.image_names[int(o.image_index[k])]}, {result.point_names[int(o.point_index[k])]})"
                     for k in np.flatnonzero(~(result.weights > 1e-12))[:8]]  # fmt: skip
        refuse_rejected_redundancy(result, opts.robust.value, pairs)
        raise UnderconstrainedError(
            f"fewer observations than unknowns (redundancy {result.redundancy}): add GCPs or tie points, "
            "use a simpler bias model or a bias prior (--bias-prior-sigma; "
            "SatelliteOptions.bias_prior_sigma_px in the API)"
        )
    if opts.max_bias_sigma_px is None:
        return
    from blockgraph.solvers.rank import check_bias_sigmas

    check_bias_sigmas(
        [f"{b.group}.{n}" for b in result.bias for n in b.names],
        [float(sg) for b in result.bias for sg in b.sigmas],
        opts.max_bias_sigma_px,
        advice=f"The block is ill-conditioned for the {opts.bias.value} model: add GCPs (spread "
        "over the images), use a simpler bias model, or add a weak bias prior (--bias-prior-sigma; "
        "SatelliteOptions.bias_prior_sigma_px in the API).",
    )


#: a robust solve that rejected more than this fraction of the GCPs' image observations is
#: warned about: the kept control is a minority, beyond any robust estimator's breakdown point
REJECTED_CONTROL_FRACTION = 0.5
#: an observation with a final robust weight below this counts as rejected
REJECTED_WEIGHT = 1e-3


def strip_shift_warnings(strip_shifts: Sequence[Any]) -> list[str]:
    """report.json ``warnings`` of virtual-strip shifts derived with DEM voids (logged by the strip
    module when derived; a batch run and every update of its session keep them)."""
    out = []
    for st in strip_shifts:
        n_void = sum(p.n_no_dem for p in st.pairs)
        if n_void:
            out.append(
                f"strip {st.strip!r}: {n_void} of {sum(p.n_grid for p in st.pairs)} overlap grid nodes have no "
                "DEM height (a void or outside the DEM): the strip's mean height was used there"
            )
    return out


def rejected_control(result: AdjustmentResult, problem: RpcBlockProblem, loss: str) -> str | None:
    """The warning for a robust solve that rejected most of the control, or None.

    Counts the image observations of the GCPs the solve used (``problem.gcp``) whose final weight
    is below :data:`REJECTED_WEIGHT`; more than :data:`REJECTED_CONTROL_FRACTION` of them rejected
    means the biases rest on a minority of the control (measured on the real SPOT-6 GCP2 table
    with the default sigmas: 32 of 33 rejected, the shift fitted to one GCP, its sigmas 1 px while
    the GCPs' RMS is 29 px). The negative-redundancy case is refused by
    :func:`check_practically_determined`; this one has a solution, right only if the kept minority
    is the good part of the control (a noisy table with a few good GCPs: the test of the mixed SPOT-6
    tables)."""
    if problem.gcp is None or not problem.gcp.size:
        return None
    o = problem.observations
    rows = np.isin(o.point_index, np.unique(problem.gcp.point_index))
    n = int(rows.sum())
    if not n:
        return None
    rejected = rows & ~(np.asarray(result.weights) >= REJECTED_WEIGHT)
    k = int(rejected.sum())
    if k <= REJECTED_CONTROL_FRACTION * n:
        return None
    norm = np.linalg.norm(np.atleast_2d(result.residuals_whitened)[rows], axis=-1)
    med = float(np.nanmedian(norm)) if norm.size else float("nan")
    kept = sorted({result.point_names[int(j)] for j in o.point_index[rows & ~rejected]})
    on = f" ({', '.join(kept[:5])}{', ...' if len(kept) > 5 else ''})" if kept else ""
    return (
        f"the {loss} loss rejected {k} of {n} image observations of the GCPs: the bias rests on the "
        f"{n - k} it kept{on}. A fit that keeps a minority of the control is right only when that "
        "minority is its good part (and the bias sigmas come from it alone); if the table is merely "
        f"noisier than its sigmas (median normalised residual of the GCPs' observations {med:.3g}; "
        "about 1 is expected), give realistic sigmas (--image-sigma, --gcp-sigma-xy) or use --robust "
        "huber, which down-weights without rejecting."
    )


#: check points whose RMSE after the adjustment exceeds CHECKS_WORSE_FACTOR × the RMSE before
#: + CHECKS_WORSE_PX are warned about (the rule with which the pushbroom adjustment refuses a
#: solution, analysis.pushbroom._check_plausible)
CHECKS_WORSE_FACTOR = 2.0
CHECKS_WORSE_PX = 1.0


def solution_warnings(
    result: BlockSolution,
    checkpoints: AccuracySummary,
    initial: AccuracySummary,
    loss: str,
    *,
    rejected_most: bool = False,
) -> list[str]:
    """The warnings about a solution that cannot be judged or is evidently worse than none, each
    logged (report.json ``warnings``): a redundancy of 0, so no σ0 (the kept control is fitted
    exactly and nothing checks it), and check points that got much worse than through the raw
    RPCs (after > :data:`CHECKS_WORSE_FACTOR` × before + :data:`CHECKS_WORSE_PX`).

    Measured on the real IKONOS pan table (4 GCPs, 2 check points, affine): the robust loss
    rejected one GCP's marks, the affine then fitted the other 3 exactly (redundancy 0) and the
    check points went from 14.6 px to 30.7 px, with exit status 0 and only the rejected GCP said
    (before). A warning, not a refusal as in the pushbroom adjustment: a satellite solve is also
    the measurement of a set-up (GCP patterns, bias models, benchmarks/gcp_distribution.py), and
    two check points are thin evidence; the warnings say what to do. ``rejected_most``: the
    robust loss rejected most of the control, warned by :func:`rejected_control` (the bias rests
    on the marks it kept), which then stands for the redundancy warning."""
    out = []
    rejected = int(np.count_nonzero(~(np.asarray(result.weights) >= REJECTED_WEIGHT)))
    rejected += int(np.count_nonzero(~(np.asarray(result.gcp_weights) >= REJECTED_WEIGHT)))
    if result.redundancy == 0 and not rejected_most:
        after = f" after the {loss} loss rejected {rejected} observation(s) or GCP prior(s)" if rejected else ""  # fmt: skip
        out.append(
            f"the solve has no redundancy (as many unknowns as observations{after}): the bias fits "
            "the control exactly, so there is no sigma0 (report.json sigma0 null), the GCP residuals "
            "say nothing about the accuracy and the fit cannot be judged; add GCPs, or use a simpler "
            "bias model (--bias shift-drift or shift)"
        )
    before, now = initial.rmse_px, checkpoints.rmse_px
    if np.isfinite(before) and np.isfinite(now) and now > CHECKS_WORSE_FACTOR * before + CHECKS_WORSE_PX:  # fmt: skip
        out.append(
            f"the check points got much worse: {before:.2f} px RMS through the unadjusted RPCs, "
            f"{now:.2f} px after the adjustment (more than {CHECKS_WORSE_FACTOR:g} x before + "
            f"{CHECKS_WORSE_PX:g} px): the adjusted RPCs are worse than the raw ones there. The bias is "
            "fitted to too few or wrong GCPs: check the GCPs (residuals.csv, points.geojson), use a "
            "simpler bias model (--bias shift-drift or shift) or more GCPs, or keep the raw RPCs"
        )
    for w in out:
        logger.warning("%s", w)
    return out


@dataclass(frozen=True)
class RejectedGcps:
    """The GCPs a robust solve took no control from (final robust weight below
    :data:`REJECTED_WEIGHT`): ``survey``, those whose ground prior (surveyed coordinates) it
    rejected; ``marks``, those with image marks every one of which it rejected. Sorted ids."""

    survey: tuple[str, ...] = ()
    marks: tuple[str, ...] = ()

    @property
    def ids(self) -> tuple[str, ...]:
        """Every rejected GCP once, sorted."""
        return tuple(sorted(set(self.survey) | set(self.marks)))

    def as_dict(self) -> dict[str, Any]:
        """report.json ``gcps`` keys: ``rejected`` (all), ``rejected_survey``, ``rejected_marks``."""
        return {"rejected": list(self.ids), "rejected_survey": list(self.survey),
                "rejected_marks": list(self.marks)}  # fmt: skip

    def warnings(self, loss: str, marks_in: str = "obs.csv") -> list[str]:
        """One warning naming the GCPs of each kind (none when nothing was rejected); ``marks_in``
        names where the image marks came from (:func:`marks_source`)."""

        def listed(ids: tuple[str, ...]) -> str:
            return f"{len(ids)} GCP(s) {', '.join(ids[:10])}{', ...' if len(ids) > 10 else ''}"

        out = []
        if self.survey:
            out.append(
                f"the {loss} loss rejected the survey (ground prior) of {listed(self.survey)}: their "
                "rays fit an adjusted point far from the surveyed one, so they do not control the "
                "adjustment; check their coordinates (a blunder, another datum or height reference, a "
                "mislabelled point)"
            )
        if self.marks:
            out.append(
                f"the {loss} loss rejected every image mark of {listed(self.marks)}: they do not "
                f"control the adjustment; check their marks in {marks_in} (a wrong image, point id or "
                "pixel position) and their surveyed coordinates"
            )
        return out


def rejected_gcps(
    solution: BlockSolution, obs_points: Sequence[str], gcp_ids: Sequence[str]
) -> RejectedGcps:
    """The GCPs whose survey, or all of whose image marks, the robust loss rejected.

    ``obs_points (K,)``: the point of every observation of the solve (the order of
    ``solution.weights``); ``gcp_ids (Q,)``: the GCP of every ground prior (the order of
    ``solution.gcp_weights``). A mark or prior is rejected when its final weight is below
    :data:`REJECTED_WEIGHT` (Tukey's zero weight; Huber and L2 reject nothing)."""
    gcp = [str(g) for g in gcp_ids]
    order = sorted(set(gcp))
    code = {g: q for q, g in enumerate(order)}
    obs_code = np.fromiter((code.get(str(p), -1) for p in obs_points), dtype=np.int64)
    return _rejected_by_index(solution, obs_code, np.array([code[g] for g in gcp], dtype=np.int64), order)  # fmt: skip


def _rejected_by_index(solution: BlockSolution, obs_point: NDArray[np.int64], gcp_point: NDArray[np.int64], names: Sequence[str]) -> RejectedGcps:  # fmt: skip
    """:func:`rejected_gcps` on point indices into ``names`` (-1: not a GCP), in one pass over
    the observations (was a scan of every observation per GCP: 2.4 s at 500k rows, 300 GCPs)."""
    n = len(names)
    gw = np.asarray(solution.gcp_weights, dtype=float)
    survey = sorted({names[int(j)] for j, w in zip(gcp_point, gw, strict=True) if not w >= REJECTED_WEIGHT})  # fmt: skip
    kept = (np.asarray(solution.weights, dtype=float) >= REJECTED_WEIGHT).astype(float)
    sel = obs_point >= 0
    rows = np.bincount(obs_point[sel], minlength=n)
    good = np.bincount(obs_point[sel], weights=kept[sel], minlength=n)
    gcps = sorted({int(j) for j in gcp_point})
    marks = sorted(names[j] for j in gcps if rows[j] > 0 and good[j] == 0)
    return RejectedGcps(tuple(survey), tuple(marks))


def _problem_rejected_gcps(result: AdjustmentResult, problem: RpcBlockProblem) -> RejectedGcps:
    gj = np.zeros(0, np.int64) if problem.gcp is None else np.asarray(problem.gcp.point_index, np.int64)  # fmt: skip
    return _rejected_by_index(result, np.asarray(problem.observations.point_index, np.int64), gj,
                              list(result.point_names))  # fmt: skip


def _unobserved_gcps(block: SatelliteBlock, gcp_ids: Sequence[str] | None) -> list[str]:
    """The GCPs (with coordinates; of ``gcp_ids`` when given) that no observation names."""
    pts = block.points.with_gcp_subset(gcp_ids)
    seen = set(block.observations.point)
    return [p for p, r, h in zip(pts.ids, pts.roles, pts.has_coordinates, strict=True)
            if r is PointRole.GCP and h and p not in seen]  # fmt: skip


def marks_source(observations: Any) -> str:
    """Where image observations came from, for messages: their files (``source`` / ``sources``:
    an obs.csv, an ASP .gcp, a GeoJSON of GCP marks), else ``"obs.csv"``."""
    files = dict.fromkeys(s for s in (getattr(observations, "sources", None) or (getattr(observations, "source", None),)) if s)  # fmt: skip
    return " or ".join(files) if files else "obs.csv"


def control_warnings(
    result: AdjustmentResult, problem: RpcBlockProblem, loss: str, marks_in: str = "obs.csv"
) -> list[str]:
    """Every warning about the control of a robust solve, each logged: the GCPs whose survey or all
    of whose marks the ``loss`` rejected, named (:class:`RejectedGcps`; ``marks_in``: where the
    marks came from), then :func:`rejected_control` (most of the GCP marks rejected). report.json
    ``warnings``."""
    out = _problem_rejected_gcps(result, problem).warnings(loss, marks_in)
    most = rejected_control(result, problem, loss)
    if most is not None:
        out.append(most)
    for w in out:
        logger.warning("%s", w)
    return out


def _bias_function(
    group: BiasGroup, offset_px: tuple[float, float], theta: F64
) -> Callable[[F64, F64], tuple[F64, F64]]:
    fr = group.frame

    def bias(col: F64, row: F64) -> tuple[F64, F64]:
        c = np.atleast_1d(np.asarray(col, dtype=float))
        r = np.atleast_1d(np.asarray(row, dtype=float))
        cr = np.column_stack([c + offset_px[0], r + offset_px[1]])
        d, _, _ = evaluate_bias(
            group.model,
            fr.col0_px,
            fr.row0_px,
            fr.scale_px,
            cr,
            np.broadcast_to(theta, (c.size, theta.size)),
            jacobians=False,
        )
        return d[:, 0], d[:, 1]

    return bias


def corrected_models(
    block: SatelliteBlock, info: ProblemInfo, result: AdjustmentResult
) -> dict[str, CorrectedRpc]:
    """The adjusted sensor model of every image: its RPC followed by its group's bias."""
    groups = info.groups
    shifts = {name: s.shift_of(name) for s in info.strip_shifts for name in s.images}
    out = {}
    for i, m in enumerate(block.models):
        g = info.image_group[i]
        fn = _bias_function(groups[g], shifts.get(m.name, (0.0, 0.0)), result.bias[g].values)
        affine = None
        if groups[g].model is not BiasModel.POLY2:
            # The other models are affine in (col, row): read the exact pixel affine off three points.
            d0 = np.array(fn(np.array([0.0]), np.array([0.0])))[:, 0]
            dc = np.array(fn(np.array([1.0]), np.array([0.0])))[:, 0] - d0
            dr = np.array(fn(np.array([0.0]), np.array([1.0])))[:, 0] - d0
            affine = np.column_stack([d0, dc, dr])
        out[m.name] = CorrectedRpc(m, fn, affine, m.name, block.extent_of(m.name))
    return out


@dataclass(frozen=True)
class SatelliteAdjustment:
    """Everything one satellite adjustment produced."""

    block: SatelliteBlock
    options: SatelliteOptions
    info: ProblemInfo
    result: AdjustmentResult
    models: dict[str, CorrectedRpc]
    errors: PointErrors
    checkpoints: AccuracySummary
    gcps: AccuracySummary
    initial_checkpoints: AccuracySummary
    writeback: dict[str, WriteBack]
    #: seconds per stage; None where unknown (an update of a session saved without batch timing)
    timing: dict[str, float | None] = field(default_factory=dict)
    #: what the solve warned about (also logged), e.g. :func:`control_warnings`; report.json ``warnings``
    warnings: list[str] = field(default_factory=list)

    @property
    def rpc_writeback_max_px(self) -> float:
        return max((w.max_error_px for w in self.writeback.values()), default=0.0)


def adjust_satellite(
    block: SatelliteBlock,
    options: SatelliteOptions | None = None,
    *,
    write_back_rpcs: bool = True,
    callback: Callable[..., None] | None = None,
) -> SatelliteAdjustment:
    """Adjust the block's RPC biases with its GCPs and tie points; evaluate check points."""
    if not isinstance(block, SatelliteBlock):
        from blockgraph.simulation.satellite_block import SatelliteBlock as SimulatedBlock

        if isinstance(block, SimulatedBlock):  # (same class name: the message contradicted itself)
            raise InvalidInputError(
                "adjust_satellite(block=...): got a simulated block (blockgraph.simulation, with "
                "its truth); adjust what it delivers: adjust_satellite(sim.delivered())"
            )
        raise InvalidInputError(
            f"adjust_satellite(block=...): expected a blockgraph.SatelliteBlock (SatelliteBlock(models, "
            f"points, observations)), got {type(block).__module__}.{type(block).__name__}"
        )
    if options is not None and not isinstance(options, SatelliteOptions):
        hint = f" (write SatelliteOptions(**{options!r}))" if isinstance(options, Mapping) else ""
        raise InvalidInputError(
            f"adjust_satellite(options=...): expected a SatelliteOptions or None, got "
            f"{type(options).__name__}{hint}"
        )
    opts = options or SatelliteOptions()
    t0 = time.perf_counter()
    problem, info = block.problem(
        opts.bias,
        opts.scope,
        gcp_ids=opts.gcp_ids,
        default_sigma_xy_m=opts.gcp_sigma_xy_m,
        default_sigma_h_m=opts.gcp_sigma_h_m,
    )
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    try:
        result = adjust(
            problem, opts.solver_options(), callback=callback, wording=SATELLITE_WORDING
        )
    except UnderconstrainedError as exc:
        unseen = (
            _unobserved_gcps(block, opts.gcp_ids)
            if problem.gcp is None or not problem.gcp.size
            else []
        )
        if not unseen:
            raise
        raise UnderconstrainedError(
            f"{exc} ({len(unseen)} GCP(s) of the points table, e.g. {', '.join(unseen[:3])}, have no image "
            "observations: the observations table names other points or images, or an ASP .gcp lacks "
            "its image lines)",
            free=exc.free,
        ) from exc
    check_practically_determined(result, opts, problem)
    t_solve = time.perf_counter() - t1
    warnings = strip_shift_warnings(info.strip_shifts)
    warnings += control_warnings(
        result, problem, opts.robust.value, marks_source(block.observations)
    )
    models = corrected_models(block, info, result)
    pts = block.points
    pts = pts.with_gcp_subset(opts.gcp_ids)
    errors = point_errors(models, pts, block.observations, block.frame)
    seen = set(block.observations.point)
    unseen = [
        p for p, r in zip(pts.ids, pts.roles, strict=True) if r is PointRole.CHECK and p not in seen
    ]
    if unseen:
        logger.warning("%d check point(s) have no image observation and are not evaluated: %s",
                       len(unseen), ", ".join(unseen[:10]) + (", ..." if len(unseen) > 10 else ""))  # fmt: skip
    if "raw_point_errors" not in block.memo:  # the unadjusted RPCs' errors do not depend on the run
        raw = {m.name: m for m in block.models}
        block.memo["raw_point_errors"] = point_errors(
            raw, block.points, block.observations, block.frame
        )
    raw_errors = block.memo["raw_point_errors"]
    assert isinstance(raw_errors, PointErrors)
    initial = summarise(
        relabel(raw_errors, dict(zip(pts.ids, pts.roles, strict=True))), PointRole.CHECK
    )
    checkpoints = summarise(errors, PointRole.CHECK)
    most = rejected_control(result, problem, opts.robust.value) is not None
    warnings += solution_warnings(
        result, checkpoints, initial, opts.robust.value, rejected_most=most
    )
    wb: dict[str, WriteBack] = {}
    if write_back_rpcs:
        wb = {name: write_back(m, name=name) for name, m in models.items()}
    timing: dict[str, float | None] = {
        "build_s": t_build,
        "solve_s": t_solve,
        "total_s": time.perf_counter() - t0,
    }
    return SatelliteAdjustment(
        block=block, options=opts, info=info, result=result, models=models, errors=errors,
        checkpoints=checkpoints, gcps=summarise(errors, PointRole.GCP),
        initial_checkpoints=initial, writeback=wb, timing=timing, warnings=warnings,
    )  # fmt: skip


def solution_rejected_gcps(adj: SatelliteAdjustment) -> RejectedGcps:
    """:func:`rejected_gcps` of an adjustment (report.json ``gcps.rejected``, the console)."""
    points = [adj.block.observations.point[int(k)] for k in adj.info.obs_index]
    return rejected_gcps(adj.result, points, adj.info.gcp_ids)


def report_dict(adj: SatelliteAdjustment) -> dict[str, Any]:
    """The report.json content (see issue 3's contract)."""
    r = adj.result
    images = {}
    shifts = {name: s.shift_of(name) for s in adj.info.strip_shifts for name in s.images}
    groups = {g.name: g for g in adj.info.groups}
    for i, name in enumerate(r.image_names):
        est = r.image_bias(i)
        entry: dict[str, Any] = {
            "group": est.group,
            "bias_model": est.model.value,
            "parameters_px": {n: float(v) for n, v in zip(est.names, est.values, strict=True)},
            "sigmas_px": {n: float(s) for n, s in zip(est.names, est.sigmas, strict=True)},
        }
        g = groups.get(est.group)
        if g is not None:
            # what the parameters mean: Δcol = Σ a_n φ_n(u, v), Δrow = Σ b_n φ_n(u, v) with
            # u = (col + offset_col - col0) / scale, v = (row + offset_row - row0) / scale
            # (docs/conventions.md, "Bias models"), so the correction can be re-applied
            off = shifts.get(name, (0.0, 0.0))
            entry["bias_frame"] = {
                "col0_px": g.frame.col0_px, "row0_px": g.frame.row0_px, "scale_px": g.frame.scale_px,
                "offset_col_px": float(off[0]), "offset_row_px": float(off[1]),
                "basis": list(est.model.basis_functions),
            }  # fmt: skip
        if name in adj.writeback:
            w = adj.writeback[name]
            entry["rpc_writeback"] = {
                "exact": w.exact,
                "max_px": w.max_error_px,
                "rms_px": w.rms_error_px,
            }
        images[name] = entry
    return {
        "blockgraph_report": "satellite",
        "options": adj.options.as_dict(),
        "checkpoints": adj.checkpoints.as_dict(),
        "checkpoints_before_adjustment": adj.initial_checkpoints.as_dict(),
        "gcps": {**adj.gcps.as_dict(), **solution_rejected_gcps(adj).as_dict()},
        "images": images,
        "strips": [s.as_dict() for s in adj.info.strip_shifts],
        **solution_report(
            r, adj.block.observations, adj.info.obs_index, adj.info.gcp_ids, adj.info.dropped_points
        ),  # fmt: skip
        "ties": tie_summary(
            r, adj.block.observations, adj.info.obs_index, adj.block.points.role_of()
        ),
        "timing": {
            "total_s": adj.timing.get("total_s"),
            "solve_s": adj.timing.get("solve_s"),
            "build_s": adj.timing.get("build_s"),
        },
        "rpc_writeback_max_px": adj.rpc_writeback_max_px if adj.writeback else None,
        "warnings": list(adj.warnings),
    }


def write_satellite_outputs(
    adj: SatelliteAdjustment,
    out_dir: str | Path,
    *,
    plots: bool = True,
    input_options: dict[str, Any] | None = None,
    session: bool = False,
    fresh: bool = True,
) -> Path:
    """Write report.json, residuals.csv, points.csv, rpc/<image>_RPC.TXT and residuals.png atomically.

    ``fresh`` (a new adjustment, the default): the session the folder held before and its
    ``history/`` reports are stale and removed (``session`` writes the new one); ``blockgraph
    update`` writes with ``fresh=False`` (it continues that session).

    ``input_options`` (e.g. the image sigma the reader gave observations without one) are
    recorded in ``report.json`` under ``options`` beside the adjustment's own options. With
    ``session`` the folder also holds ``session.pkl``, everything ``blockgraph update`` needs to
    continue the adjustment incrementally (iSAM2) when new GCPs or observations arrive.
    """
    from blockgraph.io.outputs import (
        other_kind_warning,
        staged_output,
        stale_session_outputs,
        write_json,
    )

    if not isinstance(adj, SatelliteAdjustment):
        hint = (
            ": adjust it first, write_satellite_outputs(adjust_satellite(block), out_dir)"
            if isinstance(adj, SatelliteBlock)
            else ""
        )
        raise InvalidInputError(
            f"write_satellite_outputs(adj=...): expected the SatelliteAdjustment adjust_satellite "
            f"returns, got {type(adj).__name__}{hint}"
        )
    if not isinstance(out_dir, (str, os.PathLike)):
        raise InvalidInputError(
            f"write_satellite_outputs(out_dir=...): expected a folder path (str or Path), got "
            f"{type(out_dir).__name__} {out_dir!r}"
        )
    out = Path(out_dir)
    remove = previous_outputs(out) + (stale_session_outputs(out) if fresh else [])
    other = other_kind_warning(out, "satellite")
    if other is not None:
        logger.warning("%s", other)
    with staged_output(out, remove) as stage:
        report = report_dict(adj)
        report["options"].update(input_options or {})
        if other is not None:
            report["warnings"] = [*report.get("warnings", []), other]
        block = adj.block
        written = write_block_files(
            stage, adj.result, block.observations, adj.info.obs_index,
            block.points.with_gcp_subset(adj.options.gcp_ids), block.frame, adj.models,
            {name: back.rpc for name, back in adj.writeback.items()}, adj.errors, plots=plots,
            gcp_ids=adj.info.gcp_ids,
        )  # fmt: skip
        if written:
            report["plots"] = written
        if session:
            from blockgraph.solvers.incremental import save_session

            save_session(adj, stage)
            report["session"] = "session.pkl"
        write_json(stage / "report.json", report)
    return out


def predicted_check_rmse(
    adj: SatelliteAdjustment, survey_sigma_xy_m: float | F64, survey_sigma_h_m: float | F64
) -> dict[str, float]:
    """Covariance-predicted RMSE of the check-point image residuals (px: col, row, radial).

    For a check observation ``k`` the residual ``measured − projection(surveyed point)`` has the
    covariance ``σ_k² I + J_θ Σ_θ J_θᵀ + J_X Σ_survey J_Xᵀ``: image noise, the posterior
    uncertainty of its group's bias parameters, and the survey noise of the check point (given
    here: per point or scalar sigmas, horizontal per axis and vertical). The prediction is the
    square root of the mean of these variances over the check observations.
    """
    from blockgraph.sensors.intersection import projection_jacobian_enu

    block, r = adj.block, adj.result
    pts = block.points
    roles = pts.with_gcp_subset(adj.options.gcp_ids).role_of()
    o = block.observations
    chk = np.array([roles[p] is PointRole.CHECK for p in o.point], dtype=bool)
    if not chk.any():
        return {
            "count": 0,
            "rmse_col_px": float("nan"),
            "rmse_row_px": float("nan"),
            "rmse_px": float("nan"),
        }
    sxy = np.broadcast_to(np.asarray(survey_sigma_xy_m, dtype=float), (len(pts),))
    sh = np.broadcast_to(np.asarray(survey_sigma_h_m, dtype=float), (len(pts),))
    groups = adj.info.groups
    offsets = np.concatenate([[0], np.cumsum([g.n_params for g in groups])])
    shifts = {name: s.shift_of(name) for s in adj.info.strip_shifts for name in s.images}
    var_c = []
    var_r = []
    for name in o.image_names:
        ks = np.flatnonzero(chk & (np.array(o.image) == name))
        if ks.size == 0:
            continue
        i = block.image_names.index(name)
        g = adj.info.image_group[i]
        grp = groups[g]
        m = block.model(name)
        j = pts.index_of([o.point[k] for k in ks])
        x = block.frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        col, row, jx = projection_jacobian_enu(m, block.frame, x)
        sx, sy = shifts.get(name, (0.0, 0.0))
        cr = np.column_stack([col + sx, row + sy])
        theta = np.broadcast_to(r.bias[g].values, (ks.size, grp.n_params))
        _, d_theta, d_cr = evaluate_bias(
            grp.model, grp.frame.col0_px, grp.frame.row0_px, grp.frame.scale_px, cr, theta
        )
        assert d_theta is not None and d_cr is not None
        cov_t = r.bias_covariance[offsets[g] : offsets[g + 1], offsets[g] : offsets[g + 1]]
        jxx = (np.eye(2)[None] + d_cr) @ jx
        cov_x = np.zeros((ks.size, 3, 3))
        cov_x[:, 0, 0] = cov_x[:, 1, 1] = sxy[j] ** 2
        cov_x[:, 2, 2] = sh[j] ** 2
        cov = (
            np.einsum("kap,pq,kbq->kab", d_theta, cov_t, d_theta)
            + np.einsum("kai,kij,kbj->kab", jxx, cov_x, jxx)
            + (o.sigma_px[ks] ** 2)[:, None, None] * np.eye(2)[None]
        )
        var_c.append(cov[:, 0, 0])
        var_r.append(cov[:, 1, 1])
    vc, vr = np.concatenate(var_c), np.concatenate(var_r)
    return {
        "count": int(vc.size),
        "rmse_col_px": float(np.sqrt(vc.mean())),
        "rmse_row_px": float(np.sqrt(vr.mean())),
        "rmse_px": float(np.sqrt((vc + vr).mean())),
    }

"""Incremental GCPs on a UAV frame block (issue 6): :class:`FrameSession`, iSAM2 on GTSAM built-ins.

Why not iSAM2 on the robust factors themselves: a robust (Huber / Tukey) noise model re-weights
only when its factor is relinearised, at the factor's *linearisation point*. A new GCP moves the
whole block (GPS at σ 1 m: up to 14 cm and 6e-4 rad for 20 GCPs on the benchmark block), so
either every variable is relinearised (a batch-sized update) or the variables relinearised are
few and their robust weights are evaluated at an inconsistent configuration (a relinearised point
against its cameras' stale linearisation points: residuals of several px, Tukey weights wrong);
measured 8–30 mm errors. Freezing the weights (IRLS at the old optimum) is also wrong by 10–20 mm:
the GPS priors carry the datum and IRLS's curvature ``w = ρ'/s`` is not Tukey's ``ρ''``.

So the session holds each robust factor's exact second-order model at the batch optimum (in
residual space, so the geometry stays nonlinear and relinearisation needs no re-weighting):

* image observations: the built-in projection factor with a full 2×2 Gaussian information
  ``(w (I - r̂r̂ᵀ) + ρ'' r̂r̂ᵀ) / σ²`` and the measurement shifted so that the gradient is the robust
  one (``ρ''`` clamped at a small positive floor where Tukey's curvature is negative or past the
  threshold: such a factor must stay positive semi-definite);
* GPS and GCP priors (unary): a ``LinearContainerFactor`` holding the exact (possibly indefinite)
  ``HessianFactor``: the datum is set by the GPS priors, so their curvature is not clamped (the
  GCP priors, which are re-expanded, clamp Tukey's negative curvature at 0: an indefinite prior
  on a weakly intersected point made iSAM2's system indeterminate).

The tie points' observations are linearised once and eliminated at the start: what they leave on
the poses is summed into one ``HessianFactor`` per pose and per co-observing pose pair (4·10³
on the benchmark block; iSAM2 would otherwise re-sum one 90×90 marginal per tie point whenever
the poses are re-eliminated, and back-substitute through 8·10³ point cliques per delta), and the
points are recovered by their per-point back-substitution. Elimination order: poses, then the
GCP points (in the root clique, so that re-expanding a GCP prior re-eliminates the root only).

:meth:`add_gcps` adds the new factors as models expanded at the current (consistent) estimate,
then re-expands — at the new estimate, replacing them in iSAM2 (``removeFactorIndices``) — every
GCP prior whose whitened residual moved more than ``tol_sigma`` since its expansion, and the new
points' image observations past ``tol_obs_sigma``, until none does. Nothing is relinearised by
default. The new GCP points start at their rays' intersection, so that a blundered survey gets
Tukey weight 0 and is flagged (:meth:`FrameSession.gcp_outliers`), as in batch.

GPS priors are re-expanded too past ``tol_gps_sigma`` (off by default) and, with Huber, where
their residual crossed the kink (ρ'' jumps there: 2.6 mm error on the small test block without).

The new factors go through the schedule's intermediate robust stage first (Huber, with the IRLS
majoriser on the new GCP priors), then the final loss, as the batch reaches them: control far
more precise than the block's datum (the first RTK GCPs on a GPS-only block, 30–100 σ off it) is
then accepted as in batch instead of rejected outright. An update that moves a camera centre more
than ``max_move_m`` from where the models were expanded expands them again there (measured: the
first RTK GCPs on a 1 m GPS block, a 1.6 m move, 14 mm from the batch with the models frozen,
1.0 mm re-expanded once). On a 3 m GPS block those GCPs move it 4 m and the undamped updates
diverge before a re-expansion (4, 7, 76 m): detected, the update is replaced by the batch
re-solve of the grown block and the session rebuilt on it (``add_gcps(on_failure="batch")``).

Measured (benchmarks/results/incremental_uav.md, 208 images): +1/+5/+20 GCPs in 0.06–0.13 s,
24–48× faster than the batch re-solve (session 6), ≤ 0.0009 px and ≤ 0.04 mm from the tightly converged
optimum. The error floor is the tie observations' models (linearised once at the batch optimum;
no relinearisation): 0.26 mm for L2 and 0.3–0.8 mm for Tukey / Huber on the 48-image test block
after a 15 cm move. A tie point cannot become a GCP with ``marginalize_ties=True`` (it has no
variable): open the session with ``marginalize_ties=False``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import ConvergenceError, InvalidInputError, UnderconstrainedError
from blockgraph.graphs.observations import check_sigmas
from blockgraph.solvers.session_report import UNCONVERGED_NOTICE, UpdateReport

F64 = NDArray[np.float64]
logger = logging.getLogger(__name__)

#: outer re-expansions of an update's models at most (see FrameSession.add_gcps)
MAX_REEXPANSIONS = 3
#: an update whose move grows past this many times its first iSAM2 update's (and past
#: max_move_m) with growing increments is diverging
DIVERGE_FACTOR = 3.0
#: the attribute (True) of this module's log records that announce an update the session cannot
#: follow and its batch re-solve: a caller that reports the fallback itself (``blockgraph
#: update``: ``warning: ...`` on stderr, report.json ``update.fallback``) filters them out so
#: that the user reads it once
FALLBACK_NOTICE = "blockgraph_fallback_notice"
B = NDArray[np.bool_]

__all__ = [
    "FrameSession",
    "FRAME_SESSION_FILE",
    "save_frame_session",
    "open_frame_session",
    "load_frame_session_state",
    "with_new_points",
]

#: File name of a saved UAV frame session inside an output folder.
FRAME_SESSION_FILE = "frame_session.pkl"
#: a survey whose E, N are within this of the point's longitude and latitude (degrees, either
#: order) and whose U within LONLAT_AS_ENU_H_M of its height is taken for lon/lat given as ENU
#: (:meth:`FrameSession._check_survey_near`; 1e-3 deg is ~100 m)
LONLAT_AS_ENU_DEG = 1e-3
LONLAT_AS_ENU_H_M = 100.0
_FORMAT = "blockgraph-frame-session/1"

#: floor of the clamped curvature of the image-observation models (whitened units)
CURVATURE_FLOOR = 1e-6


def _threshold_map(thr: float | Mapping[str, Sequence[float]]) -> Any:
    if isinstance(thr, (int, float)):
        return float(thr)
    m = gtsam.ISAM2ThresholdMap()
    for ch, v in thr.items():
        m.insert((ch, np.asarray(v, dtype=float)))
    return m


def _robust_derivatives(s: F64, loss: Any, c: float) -> tuple[F64, F64, F64]:
    """``(ρ(s), w = ρ'(s)/s, ρ''(s))`` of GTSAM's M-estimator on whitened norms ``s``."""
    from blockgraph.factors.frame import RobustLoss

    s = np.asarray(s, dtype=float)
    if loss is RobustLoss.NONE:
        return 0.5 * s**2, np.ones_like(s), np.ones_like(s)
    if loss is RobustLoss.HUBER:
        inl = s <= c
        with np.errstate(divide="ignore"):
            w = np.where(inl, 1.0, c / s)
        return np.where(inl, 0.5 * s**2, c * s - 0.5 * c**2), w, np.where(inl, 1.0, 0.0)
    u = (s / c) ** 2
    inl = u <= 1.0
    rho = np.where(inl, c**2 / 6.0 * (1.0 - (1.0 - u) ** 3), c**2 / 6.0)
    w = np.where(inl, (1.0 - u) ** 2, 0.0)
    d2 = np.where(inl, (1.0 - u) * (1.0 - 5.0 * u), 0.0)
    return rho, w, d2


def _newton_unary(plain: Any, values: Any, loss: Any, c: float, clamp: bool = False, irls: bool = False) -> Any:  # fmt: skip
    """Second-order model of the robust version of the unary Gaussian factor ``plain`` at
    ``values``: a ``LinearContainerFactor`` holding the ``HessianFactor``, exact (possibly
    indefinite) or, with ``clamp``, with Tukey's negative curvature clamped to 0, or, with
    ``irls``, the IRLS curvature ``w`` (a majoriser of Huber and Tukey: a safe, slower step)."""
    jf = plain.linearize(values)
    a, b = jf.jacobian()
    r = -np.asarray(b, dtype=float)
    s = float(np.linalg.norm(r))
    rho, w, d2 = (float(v) for v in _robust_derivatives(np.array(s), loss, c))
    rh = r / s if s > 0 else np.zeros_like(r)
    if clamp:
        d2 = max(d2, 0.0)
    if irls:
        d2 = w
    m = w * (np.eye(r.size) - np.outer(rh, rh)) + d2 * np.outer(rh, rh)
    hf = gtsam.HessianFactor(plain.keys()[0], a.T @ m @ a, -a.T @ (w * r), 2.0 * rho)
    return gtsam.LinearContainerFactor(hf, values)  # keeps the factor's key's value only


def _newton_projection(r: F64, sigma: F64, loss: Any, c: float) -> tuple[F64, F64]:
    """Second-order models of K robust image observations with whitened residuals
    ``r (K, 2)`` (predicted − measured, over ``sigma (K,)``): information ``(K, 2, 2)`` (px⁻²)
    and the shift ``(K, 2)`` (px) to add to the measurements."""
    s = np.linalg.norm(r, axis=1)
    _, w, d2 = _robust_derivatives(s, loss, c)
    a_par = np.maximum(d2, CURVATURE_FLOOR)
    a_perp = np.maximum(w, CURVATURE_FLOOR)
    with np.errstate(invalid="ignore", divide="ignore"):
        rh = np.where(s[:, None] > 0, r / s[:, None], 0.0)
    outer = rh[:, :, None] * rh[:, None, :]
    info = a_perp[:, None, None] * (np.eye(2) - outer) + a_par[:, None, None] * outer
    m = r * (1.0 - w / a_par)[:, None]  # minimiser of the model in whitened residual space
    return info / (sigma**2)[:, None, None], m * sigma[:, None]


class _TieSchur:
    """The tie points' image observations (frozen models) linearised once and eliminated:
    the reduced camera system they leave on the poses, as ``LinearContainerFactor``\\ s (one
    ``HessianFactor`` per pose and one per co-observing pose pair: 10² fewer entries than a
    marginal per point, which iSAM2 would re-sum at every re-elimination of the poses), and the
    per-point back-substitution ``δp = G_pp⁻¹ (g_p − G_px δx)``."""

    def __init__(self, graph: Any, values: Any, image: NDArray[np.int64], point: NDArray[np.int64], n_images: int) -> None:  # fmt: skip
        from scipy import sparse

        gfg = graph.linearize(values)
        k = gfg.size()
        a = np.empty((k, 2, 9))
        bv = np.empty((k, 2))
        for q in range(k):
            a[q], bv[q] = gfg.at(q).jacobian()
        for _ in range(2):
            ax, ap = a[:, :, :6], a[:, :, 6:]
            self.points, u = np.unique(point, return_inverse=True)
            n_p = self.points.size
            hpp = np.zeros((n_p, 3, 3))
            gp = np.zeros((n_p, 3))
            np.add.at(hpp, u, np.einsum("kri,krj->kij", ap, ap))
            np.add.at(gp, u, np.einsum("kri,kr->ki", ap, bv))
            # a point its rays do not determine (one ray left with weight, the others rejected:
            # measured on the real NGI aerial block) tells the poses nothing once eliminated:
            # it is left out (its position stays the batch's)
            ev = np.linalg.eigvalsh(hpp) if n_p else np.zeros((0, 3))
            ok = ev[:, 0] > 1e-10 * np.maximum(ev[:, -1], 1e-300)
            self.dropped = self.points[~ok]
            if ok.all():
                break
            keep = ok[u]
            a, bv, image, point = a[keep], bv[keep], image[keep], point[keep]
            k = int(keep.sum())
        gpx = np.einsum("kri,krj->kij", ap, ax)
        linv = np.linalg.inv(np.linalg.cholesky(hpp))  # G_pp⁻¹ = Lᵀ L
        w = np.einsum("kij,kjl->kil", linv[u], gpx)
        rows3 = (3 * u[:, None, None] + np.arange(3)[None, :, None]) * np.ones((1, 1, 6), int)
        cols6 = (6 * image[:, None, None] + np.arange(6)[None, None, :]) * np.ones((1, 3, 1), int)
        m = sparse.csr_matrix(
            (w.ravel(), (rows3.ravel(), cols6.ravel())), shape=(3 * n_p, 6 * n_images)
        )
        rows2 = (2 * np.arange(k)[:, None, None] + np.arange(2)[None, :, None]) * np.ones(
            (1, 1, 6), int
        )
        cols6b = (6 * image[:, None, None] + np.arange(6)[None, None, :]) * np.ones((1, 2, 1), int)
        n = sparse.csr_matrix(
            (ax.ravel(), (rows2.ravel(), cols6b.ravel())), shape=(2 * k, 6 * n_images)
        )
        # block-sparse (6×6 per pose pair): never dense, it scales with the co-observing pairs
        h = sparse.bsr_matrix(n.T @ n - m.T @ m, blocksize=(6, 6))
        h.sort_indices()
        g = n.T @ bv.ravel() - m.T @ np.einsum("pij,pj->pi", linv, gp).ravel()
        self.h, self.g = h, g
        self.hpp, self.gp, self.gpx, self.image, self.u = hpp, gp, gpx, image, u
        self.theta = np.array(
            [values.atPoint3(gtsam.symbol("p", int(j))) for j in self.points.tolist()]
        )
        self.poses = [values.atPose3(gtsam.symbol("x", i)) for i in range(n_images)]

    def factors(self, values: Any, pose_key: Any) -> list[Any]:
        """One ``HessianFactor`` per pose (its diagonal block and gradient) and one per
        co-observing pair ``i < k`` (the off-diagonal block only), each in a ``LinearContainerFactor``."""
        h, g = self.h, self.g
        out = []
        z6, zv = np.zeros((6, 6)), np.zeros(6)
        for i in range(h.shape[0] // 6):
            for q in range(h.indptr[i], h.indptr[i + 1]):
                k = int(h.indices[q])
                if k == i:
                    hf = gtsam.HessianFactor(pose_key(i), h.data[q], g[6 * i : 6 * i + 6], 0.0)
                elif k > i:
                    hf = gtsam.HessianFactor(pose_key(i), pose_key(k), z6, h.data[q], zv, z6, zv, 0.0)  # fmt: skip
                else:
                    continue
                out.append(gtsam.LinearContainerFactor(hf, values))
        return out

    def points_at(self, dx: F64) -> F64:
        """Tie points ``(P, 3)`` for pose deltas ``dx (I, 6)``."""
        rhs = self.gp.copy()
        np.add.at(rhs, self.u, -np.einsum("kij,kj->ki", self.gpx, dx[self.image]))
        return self.theta + np.linalg.solve(self.hpp, rhs[:, :, None])[:, :, 0]


def _naming(what: str, names: Sequence[str], pj: Sequence[int]) -> Callable[[int], str]:
    """``q`` → ``"what[q] (point 'name')"``, a message's name of entry ``q`` of an argument."""
    return lambda q: f"{what}[{q}] (point {names[pj[q]]!r})"


def _gcp_arguments(block: Any, point_index: Any, control_enu: Any, sigma_h_m: Any, sigma_v_m: Any,
                  caller: str = "FrameSession.add_gcps") -> tuple[list[int], F64, F64, F64]:  # fmt: skip
    """The GCP arguments of :meth:`FrameSession.add_gcps` (and :func:`block_with_gcps`) checked
    against ``block`` and normalised: ``(point indices, control_enu (N, 3), sigma_h_m (N,),
    sigma_v_m (N,))``. ``point_index``: N distinct integer indices into the block's points;
    ``control_enu``: ``(N, 3)`` finite ENU coordinates (m; ``(3,)`` for one point); the sigmas
    (m): positive and finite, a scalar or ``(N,)``. Anything else is an
    :class:`~blockgraph.errors.InvalidInputError` naming ``caller``'s argument and the bad value."""
    names = block.point_names
    if isinstance(point_index, (str, bytes)) or not hasattr(point_index, "__iter__"):
        raise InvalidInputError(f"{caller}: point_index must be a sequence of point indices, got {point_index!r}")  # fmt: skip
    pj: list[int] = []
    seen: dict[int, int] = {}
    n_pts = len(names)
    for q, v in enumerate(point_index):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise InvalidInputError(f"{caller}: point_index[{q}] must be an integer point index, got {v!r}")  # fmt: skip
        j = int(v)
        if not 0 <= j < n_pts:
            raise InvalidInputError(
                f"{caller}: point_index[{q}] = {j} is out of range: the block has {n_pts} points "
                f"(indices 0..{n_pts - 1}{'; negative indices are not accepted' if j < 0 else ''})"
            )
        if j in seen:
            raise InvalidInputError(
                f"{caller}: point_index lists point {j} ({names[j]!r}) twice (point_index[{seen[j]}] "
                f"and point_index[{q}]): one survey per point"
            )
        seen[j] = q
        pj.append(j)
    n = len(pj)
    try:
        xyz = np.array(control_enu, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{caller}: control_enu must be an (N, 3) array of ENU coordinates (m), got {control_enu!r}") from None  # fmt: skip
    if n == 1 and xyz.shape == (3,):
        xyz = xyz.reshape(1, 3)
    if n == 0 and xyz.size == 0:
        xyz = xyz.reshape(0, 3)
    if xyz.shape != (n, 3):
        raise InvalidInputError(
            f"{caller}: control_enu must have shape ({n}, 3), one ENU row per point of point_index "
            f"({n} points), got shape {xyz.shape}"
        )
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        q = int(np.flatnonzero(bad)[0])
        raise InvalidInputError(f"{caller}: control_enu[{q}] (point {names[pj[q]]!r}) must be finite, got {xyz[q].tolist()}")  # fmt: skip
    sig: list[F64] = []
    for arg, value in (("sigma_h_m", sigma_h_m), ("sigma_v_m", sigma_v_m)):
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(f"{caller}: {arg} must be a positive sigma (m) or one per point, got {value!r}") from None  # fmt: skip
        if a.ndim == 0:
            if n and not (np.isfinite(a) and a > 0):  # (no points: no sigma used)
                raise InvalidInputError(f"{caller}: {arg} must be positive and finite, got {float(a)}")  # fmt: skip
            a = np.full(n, float(a))
        elif a.shape != (n,):
            raise InvalidInputError(
                f"{caller}: {arg} must be a scalar or have shape ({n},), one sigma per point of "
                f"point_index, got shape {a.shape}"
            )
        bad = ~(np.isfinite(a) & (a > 0))
        if bad.any():
            q = int(np.flatnonzero(bad)[0])
            raise InvalidInputError(f"{caller}: {arg}[{q}] (point {names[pj[q]]!r}) must be positive and finite, got {float(a[q])}")  # fmt: skip
        # (before: 1e-300 "converged")
        check_sigmas(a, "m", _naming(f"{caller}: {arg}", names, pj))
        sig.append(a)
    return pj, xyz, sig[0], sig[1]


def block_with_gcps(block: Any, point_index: Sequence[int], control_enu: ArrayLike, sigma_h_m: ArrayLike,
                    sigma_v_m: ArrayLike) -> Any:  # fmt: skip
    """``block`` with points ``point_index`` made GCPs at ``control_enu`` (ENU, m) with the given
    horizontal / vertical sigmas (m): what :meth:`FrameSession.add_gcps` adds, for a batch too."""
    from blockgraph.graphs.frame_block import PointRole

    pj, xyz, sh, sv = _gcp_arguments(block, point_index, control_enu, sigma_h_m, sigma_v_m, "block_with_gcps")  # fmt: skip
    roles = list(block.point_roles)
    ctrl = block.control_enu.copy()
    csh, csv = block.control_sigma_h_m.copy(), block.control_sigma_v_m.copy()
    for q, j in enumerate(pj):
        roles[j] = PointRole.GCP
        ctrl[j], csh[j], csv[j] = xyz[q], sh[q], sv[q]
    return replace(block, point_roles=tuple(roles), control_enu=ctrl, control_sigma_h_m=csh,
                   control_sigma_v_m=csv)  # fmt: skip


def _isam_call(block: Any, fn: Any, *args: Any) -> Any:
    """``fn(*args)`` (an iSAM2 update, delta or estimate); GTSAM's indeterminate-system exception
    becomes an :class:`UnderconstrainedError` naming the image or point it was eliminating."""
    try:
        return fn(*args)
    except RuntimeError as exc:
        from blockgraph.graphs.keys import indeterminate_symbol, is_indeterminate

        if not is_indeterminate(exc):
            raise
        sym = indeterminate_symbol(exc)
        near = "a variable"
        if sym is not None and sym[0] == "x" and sym[1] < len(block.image_names):
            near = f"image {block.image_names[sym[1]]!r}"
        elif sym is not None and sym[0] == "p" and sym[1] < len(block.point_names):
            near = f"point {block.point_names[sym[1]]!r}"
        raise UnderconstrainedError(
            f"FrameSession: iSAM2 finds the linear system indeterminate near {near}: the block's "
            "datum (GPS / GCPs) or that variable is too weakly determined for an undamped "
            "incremental update (the batch's Levenberg-Marquardt damping copes); re-solve in batch "
            "(`blockgraph adjust frame`), or add GCPs / GPS",
            free=[near],
        ) from None


class FrameSession:
    """Incremental GCPs on a UAV frame block: iSAM2 on GTSAM built-in factors (see the module
    docstring for the model).

    ``block``, ``options`` (:class:`~blockgraph.solvers.frame_adjust.FrameAdjustOptions`): the
    batch solve that seeds the session (``batch``, ``batch_s``). ``tol_sigma`` /
    ``tol_obs_sigma``: a GCP prior's / a new point's observations' model is re-expanded when its
    whitened residual moved more than this since its expansion (the model's gradient error is
    about ρ''' δ²/2); ``extra_updates``: at most this many re-expansions per :meth:`add_gcps`.
    ``relinearize_threshold`` (float, or per GTSAM symbol character a tangent-sized sequence,
    e.g. ``{"x": (6 values), "p": (3 values)}``): enable iSAM2 relinearisation (off by default:
    the models are in residual space and the moves are cm on 100 m rays; eliminated tie points
    stay linearised at the start either way). ``wildfire_threshold``: iSAM2's back-substitution
    threshold (0: the delta is exact after every update). ``tol_gps_sigma``: re-expand a GPS
    prior whose whitened residual moved more than this (re-eliminates its pose's path; Huber's
    kink crossings are always re-expanded). ``gcp_root``: GCP points last in the
    elimination order. ``marginalize_ties``: eliminate the tie points once at the start.
    ``max_move_m``: an update that moves a camera centre farther than this from where the models
    (the tie elimination above all) were expanded expands them all again at the moved estimate and
    settles from there, at most ``MAX_REEXPANSIONS`` times (their error grows with the square of
    the move); still moving after that, or diverging, the update is replaced by a batch re-solve
    of the grown block (see :meth:`add_gcps`, ``on_failure``).
    ``trace``: per iSAM2 update of the last :meth:`add_gcps`, (factors added, variables
    re-eliminated, seconds).
    """

    def __init__(
        self,
        block: Any,
        options: Any = None,
        *,
        relinearize_threshold: float | Mapping[str, Sequence[float]] | None = None,
        extra_updates: int = 30,
        tol_sigma: float = 0.01,
        tol_obs_sigma: float = 0.25,
        tol_gps_sigma: float = np.inf,
        relinearize_skip: int = 1,
        wildfire_threshold: float = 0.0,
        gcp_root: bool = True,
        marginalize_ties: bool = True,
        result: Any = None,
        max_move_m: float = 0.4,
    ) -> None:
        from blockgraph.factors.frame import (
            calibration_from_intrinsics,
            gcp_prior_factor,
            gps_factor,
        )
        from blockgraph.graphs.frame_block import (
            FrameBlock,
            build_frame_graph,
            initial_values,
            point_key,
            pose_key,
        )
        from blockgraph.solvers.frame_adjust import (
            FrameAdjustOptions,
            adjust_frame_block,
            stage_losses,
        )

        if not isinstance(block, FrameBlock):
            hint = (
                ": build one with FrameBlock(...) or from a COLMAP / OpenSfM model (blockgraph.io)"
            )
            raise InvalidInputError(f"FrameSession(block=...): expected a FrameBlock, got {type(block).__name__}{hint}")  # fmt: skip
        if options is not None and not isinstance(options, FrameAdjustOptions):
            raise InvalidInputError(
                f"FrameSession(options=...): expected a FrameAdjustOptions (the UAV solver's), got "
                f"{type(options).__name__}"
            )
        self.options = options or FrameAdjustOptions()
        self.max_move_m = max_move_m
        self._init_kwargs: dict[str, Any] = dict(
            relinearize_threshold=relinearize_threshold, extra_updates=extra_updates,
            tol_sigma=tol_sigma, tol_obs_sigma=tol_obs_sigma, tol_gps_sigma=tol_gps_sigma,
            relinearize_skip=relinearize_skip, wildfire_threshold=wildfire_threshold,
            gcp_root=gcp_root, marginalize_ties=marginalize_ties, max_move_m=max_move_m,
        )  # fmt: skip
        #: while an update runs: (the loss of its current phase, its new GCPs, its new points)
        self._phase: tuple[Any, set[int], set[int]] | None = None
        if result is not None:  # a solved block (a reopened session): no batch solve
            self.batch = result
            self.batch_s = float(result.solve_s)
        else:
            t0 = time.perf_counter()
            self.batch = adjust_frame_block(block, self.options)
            self.batch_s = time.perf_counter() - t0
        self.block = block
        self.losses = lo = stage_losses(self.options)[-1]
        fg = build_frame_graph(block, lo)
        if fg.any_calibrated:
            raise NotImplementedError("FrameSession: self-calibration is not supported")
        self._used = fg.point_used.copy()
        self._cals = [calibration_from_intrinsics(c, m) for c, m in zip(block.cameras, fg.calibration_models, strict=True)]  # fmt: skip
        self._rot = self.batch.world_from_cam_rotation.copy()
        self._cen = self.batch.centre_enu.copy()
        self._pts = np.where(self._used[:, None], self.batch.points_enu, np.nan)
        values = initial_values(self.batch.adjusted_block(), fg)
        graph = gtsam.NonlinearFactorGraph()
        is_tie = ~np.isin(block.obs_point[fg.obs_rows], fg.gcp_rows)
        self._var = self._used.copy()  # points with an iSAM2 variable
        self._ties: _TieSchur | None = None
        if marginalize_ties and is_tie.any():
            k_tie = fg.obs_rows[is_tie]
            tie_graph = gtsam.NonlinearFactorGraph()
            self._add_projections(tie_graph, k_tie)
            self._ties = _TieSchur(
                tie_graph, values, block.obs_image[k_tie], block.obs_point[k_tie], block.n_images
            )
            for f in self._ties.factors(values, pose_key):
                graph.add(f)
            self._var[self._ties.points] = False
            self._var[self._ties.dropped] = False
            values = initial_values(self.batch.adjusted_block(), fg)
            for j in np.concatenate([self._ties.points, self._ties.dropped]).tolist():
                values.erase(point_key(j))
            self._add_projections(graph, fg.obs_rows[~is_tie])
        else:
            self._add_projections(graph, fg.obs_rows)
        n_g = graph.size()
        for i in fg.gps_rows.tolist():
            plain = gps_factor(pose_key(i), block.gps_enu[i], float(block.gps_sigma_h_m[i]),
                               float(block.gps_sigma_v_m[i]), block.lever_arm_cam)  # fmt: skip
            graph.add(_newton_unary(plain, values, lo.gps, lo.threshold))
        self._gps_rows = fg.gps_rows
        self._gps_slot: dict[int, int] = {i: n_g + q for q, i in enumerate(fg.gps_rows.tolist())}
        self._gps_at = self._gps_whitened(fg.gps_rows)
        n0 = graph.size()
        for j in fg.gcp_rows.tolist():
            plain = gcp_prior_factor(point_key(j), block.control_enu[j],
                                     float(block.control_sigma_h_m[j]), float(block.control_sigma_v_m[j]))  # fmt: skip
            graph.add(_newton_unary(plain, values, lo.gcp, lo.threshold))
        #: factor slots that add_gcps re-expands: GCP priors (point j -> slot) and the image
        #: observations of points that entered with add_gcps (j -> slots)
        self._prior_slot: dict[int, int] = {j: n0 + q for q, j in enumerate(fg.gcp_rows.tolist())}
        self._obs_slots: dict[int, list[int]] = {}
        params = gtsam.ISAM2Params()
        params.enableRelinearization = relinearize_threshold is not None
        if relinearize_threshold is not None:
            params.setRelinearizeThreshold(_threshold_map(relinearize_threshold))
        params.relinearizeSkip = relinearize_skip
        opt = gtsam.ISAM2GaussNewtonParams()
        opt.setWildfireThreshold(wildfire_threshold)
        params.setOptimizationParams(opt)
        params.findUnusedFactorSlots = True
        self._isam = gtsam.ISAM2(params)
        # elimination groups: tie points (leaves), then poses, then the GCP points (in the root
        # clique, so that re-expanding a GCP prior re-eliminates the root only)
        self.gcp_root = gcp_root
        self.wildfire_threshold = wildfire_threshold
        groups = gtsam.KeyGroupMap()
        for j in np.flatnonzero(
            self._var & ~np.isin(np.arange(block.n_points), fg.gcp_rows)
        ).tolist():
            groups.insert2(point_key(j), 0)
        for i in range(block.n_images):
            groups.insert2(pose_key(i), 1)
        for j in fg.gcp_rows.tolist() if gcp_root else []:
            groups.insert2(point_key(j), 2)
        _isam_call(block, self._isam.update, graph, values, [], groups)
        self.extra_updates = extra_updates
        self.tol_sigma = tol_sigma
        self.tol_obs_sigma = tol_obs_sigma
        self.tol_gps_sigma = tol_gps_sigma
        self._prior_at: dict[int, F64] = {j: self._pts[j].copy() for j in self._prior_slot}
        self._obs_at: dict[int, F64] = {}
        self._obs_of: dict[int, NDArray[np.int64]] = {}
        self.history: list[UpdateReport] = []
        #: camera centres where the models (tie elimination, priors) were last expanded
        self._expanded_at = self._cen.copy()
        self._settling = False
        self._settle_ref = 0.0
        #: seconds of the batch re-solve that replaced the last update (see add_gcps), or None
        self.fallback_batch_s: float | None = None
        #: iSAM2's estimate after the last update (None: none yet on these models)
        self.estimate: Any = None
        self.trace: list[tuple[int, int, float]] = []

    # ------------------------------------------------------------------ models
    def _whitened_obs(self, ks: NDArray[np.int64]) -> F64:
        """Whitened residuals (predicted − measured) ``(K, 2)`` of observations ``ks`` at the
        current estimate."""
        from blockgraph.factors.frame import project_with_intrinsics

        b = self.block
        i, j = b.obs_image[ks], b.obs_point[ks]
        uv = np.empty((len(ks), 2))
        cam_of = b.camera_index[i]
        for c, cam in enumerate(b.cameras):
            sel = np.flatnonzero(cam_of == c)
            if sel.size:
                uv[sel], _ = project_with_intrinsics(
                    self._rot[i[sel]], self._cen[i[sel]], self._pts[j[sel]], cam
                )
        return (uv - b.obs_uv_px[ks]) / b.obs_sigma_px[ks][:, None]

    def _add_projections(self, graph: Any, ks: NDArray[np.int64]) -> F64:
        """Append the second-order models of observations ``ks`` at the current estimate;
        returns their whitened residuals there."""
        from blockgraph.factors.frame import projection_factor_maker
        from blockgraph.graphs.frame_block import point_key, pose_key

        b = self.block
        r = self._whitened_obs(ks)
        if not len(ks):
            return r
        sig = b.obs_sigma_px[ks]
        lo = self.losses
        if self._phase is not None and set(b.obs_point[ks].tolist()) <= self._phase[2]:
            lo = self._phase[0]  # a new point's rays follow the update's phase
        info, shift = _newton_projection(r, sig, lo.image, lo.threshold)
        uv = b.obs_uv_px[ks] + shift
        makers = [projection_factor_maker(cal) for cal in self._cals]
        cam_of = b.camera_index[b.obs_image[ks]].tolist()
        gauss = gtsam.noiseModel.Gaussian.Information
        for q, (i, j) in enumerate(
            zip(b.obs_image[ks].tolist(), b.obs_point[ks].tolist(), strict=True)
        ):
            graph.add(makers[cam_of[q]](uv[q], gauss(info[q]), pose_key(i), point_key(j)))
        return r

    def _gps_whitened(self, rows: NDArray[np.int64]) -> F64:
        """Whitened GPS residuals (antenna − measured) ``(len(rows), 3)`` at the current estimate."""
        b = self.block
        ant = self._cen[rows] + np.einsum("iab,b->ia", self._rot[rows], b.lever_arm_cam)
        sig = np.column_stack([b.gps_sigma_h_m[rows], b.gps_sigma_h_m[rows], b.gps_sigma_v_m[rows]])
        return np.asarray((ant - b.gps_enu[rows]) / sig, dtype=float)

    def _gps(self, i: int) -> Any:
        from blockgraph.factors.frame import gps_factor
        from blockgraph.graphs.frame_block import pose_key

        b = self.block
        plain = gps_factor(pose_key(i), b.gps_enu[i], float(b.gps_sigma_h_m[i]), float(b.gps_sigma_v_m[i]), b.lever_arm_cam)  # fmt: skip
        v = gtsam.Values()
        v.insert(pose_key(i), gtsam.Pose3(gtsam.Rot3(self._rot[i]), self._cen[i]))
        return _newton_unary(plain, v, self.losses.gps, self.losses.threshold)

    def _gps_to_refresh(self) -> list[int]:
        """GPS priors whose model is stale: moved past ``tol_gps_sigma``, or across Huber's kink
        (where ρ'' jumps from 1 to 0, so the second-order model is wrong on the other side)."""
        from blockgraph.factors.frame import RobustLoss

        huber = self.losses.gps is RobustLoss.HUBER
        if not (huber or np.isfinite(self.tol_gps_sigma)):
            return []
        rows = self._gps_rows
        self._refresh_state(rows.tolist(), [])
        now = self._gps_whitened(rows)
        stale = np.linalg.norm(now - self._gps_at, axis=1) > self.tol_gps_sigma
        if huber:
            k = self.losses.threshold
            stale |= (np.linalg.norm(now, axis=1) <= k) != (
                np.linalg.norm(self._gps_at, axis=1) <= k
            )
        return rows[stale].tolist()

    def _prior(self, j: int, irls: bool = False) -> Any:
        from blockgraph.factors.frame import gcp_prior_factor
        from blockgraph.graphs.frame_block import point_key

        b = self.block
        plain = gcp_prior_factor(point_key(j), b.control_enu[j], float(b.control_sigma_h_m[j]), float(b.control_sigma_v_m[j]))  # fmt: skip
        v = gtsam.Values()
        v.insert(point_key(j), self._pts[j])
        lo, majorise = self.losses, irls
        if self._phase is not None and j in self._phase[1] and self._phase[0] is not self.losses:
            # a new prior in an intermediate phase: the IRLS majoriser (w·I), which never
            # overshoots — Newton's curvature is 0 along a residual in Huber's linear zone, where
            # a new survey far from the block's datum starts (measured: the points ran off by km)
            lo, majorise = self._phase[0], True
        return _newton_unary(plain, v, lo.gcp, lo.threshold, clamp=True, irls=majorise)

    def _refresh_state(self, images: Sequence[int], points: Sequence[int]) -> None:
        """Current estimate of ``images`` and ``points`` (iSAM2's delta at its linearisation point)."""
        from blockgraph.graphs.frame_block import point_key, pose_key

        lin, delta = self._isam.getLinearizationPoint(), _isam_call(self.block, self._isam.getDelta)
        for i in images:
            k = pose_key(i)
            p = lin.atPose3(k).retract(delta.at(k))
            self._rot[i] = p.rotation().matrix()
            self._cen[i] = p.translation()
        for j in points:
            k = point_key(j)
            self._pts[j] = lin.atPoint3(k) + delta.at(k)

    def _prior_change(self, j: int) -> float:
        """Whitened move of GCP ``j`` since its prior's model was expanded."""
        b = self.block
        d = self._pts[j] - self._prior_at[j]
        h2 = (d[0] ** 2 + d[1] ** 2) / b.control_sigma_h_m[j] ** 2
        return float(np.sqrt(h2 + d[2] ** 2 / b.control_sigma_v_m[j] ** 2))

    # ------------------------------------------------------------------ update
    def add_gcps(self, point_index: Sequence[int], control_enu: ArrayLike, sigma_h_m: ArrayLike,
                 sigma_v_m: ArrayLike, *, on_failure: str = "batch") -> UpdateReport:  # fmt: skip
        """Make block points ``point_index`` GCPs (surveyed ENU, sigmas); a check point's image
        observations join the graph with it (its variable starts at its rays' intersection, so
        that a blundered survey is rejected by the robust loss as in batch). A point that is a
        GCP already gets the new survey: its prior is replaced.

        The arguments are checked before anything in the session changes (an
        :class:`~blockgraph.errors.InvalidInputError` naming the argument and the bad value):
        distinct integer indices of the block's points, ``control_enu`` one finite ENU row per
        index (``(N, 3)``), sigmas positive and finite (a scalar or one per index), no tie point
        eliminated at the start (``marginalize_ties``).

        When the incremental update cannot follow — iSAM2 finds the system indeterminate, or the
        update ends unconverged (still moving after ``MAX_REEXPANSIONS`` re-expansions) — then with
        ``on_failure="batch"`` the grown block is re-solved in batch and the session rebuilt on
        that solution; the report says why (``fallback``), ``update_s`` includes the batch
        (``fallback_batch_s``: the batch alone) and ``iterations`` are the batch's LM iterations.
        Should iSAM2 not factor the re-solved block either, an
        :class:`~blockgraph.errors.UnderconstrainedError` carries the batch solution
        (``batch_result``, ``batch_s``); the session is then left mid-update (reopen or rebuild it).
        Measured: the first RTK GCPs on a 3 m / 5 m GPS-only block move it by 4 m and more; the
        undamped updates on the once-expanded tie models then diverge (detected when the move
        grows past ``DIVERGE_FACTOR`` times the first iSAM2 update's). ``on_failure="raise"``
        raises :class:`~blockgraph.errors.UnderconstrainedError` or
        :class:`~blockgraph.errors.ConvergenceError` instead, leaving the session mid-update
        (reopen it from its saved folder or rebuild it), and returns an unconverged update as it
        ended."""
        if on_failure not in ("batch", "raise"):
            raise InvalidInputError(f"FrameSession.add_gcps: on_failure must be 'batch' or 'raise', not {on_failure!r}")  # fmt: skip
        t0 = time.perf_counter()
        # every argument checked before anything in the session changes
        point_index, control_enu, sigma_h_m, sigma_v_m = _gcp_arguments(self.block, point_index, control_enu, sigma_h_m, sigma_v_m)  # fmt: skip
        tied = [j for j in point_index if self._used[j] and not self._var[j]]
        if tied:
            raise InvalidInputError(
                f"FrameSession: points {tied} ({', '.join(repr(self.block.point_names[j]) for j in tied[:5])}) "
                "are tie points eliminated at the start (marginalize_ties=True); open the session with "
                "marginalize_ties=False to make them GCPs"
            )  # fmt: skip
        self._check_survey_near(point_index, control_enu, sigma_h_m, sigma_v_m)
        self.fallback_batch_s = None
        history, batch, batch_s, block0 = list(self.history), self.batch, self.batch_s, self.block
        try:
            rep = self._add_gcps(point_index, control_enu, sigma_h_m, sigma_v_m)
            if rep.converged:
                self.check_datum()
        except (UnderconstrainedError, ConvergenceError) as exc:
            if on_failure == "raise":
                raise
            reason = str(exc).removeprefix("FrameSession: ")
        else:
            if rep.converged or on_failure == "raise":
                if not rep.converged:  # (the CLI warns too; an API user would see nothing)
                    logger.warning(
                        "FrameSession.add_gcps: not converged after %d iterations (the block "
                        "still moved %.3g m; on_failure='raise' keeps this estimate)",
                        rep.iterations, self._moved(), extra={UNCONVERGED_NOTICE: True},
                    )  # fmt: skip
                return rep
            reason = (f"the update did not converge: the block still moved {self._moved():.3g} m after "
                      f"{MAX_REEXPANSIONS} re-expansions of its models (max_move_m = {self.max_move_m:g} m)")  # fmt: skip
        from blockgraph.solvers.frame_adjust import Termination, adjust_frame_block

        logger.warning("FrameSession: %s; re-solving the grown block in batch", reason,
                       extra={FALLBACK_NOTICE: True})  # fmt: skip
        grown = block_with_gcps(block0, point_index, control_enu, sigma_h_m, sigma_v_m)
        t_b = time.perf_counter()
        try:
            solved = adjust_frame_block(grown, self.options)
        except UnderconstrainedError as exc:
            # the grown block is undetermined for the batch too: nothing to fall back on (the
            # error says so, with both reasons; a caller must not re-solve it again)
            err = UnderconstrainedError(
                f"FrameSession: {reason}; the batch re-solve of the grown block is undetermined "
                f"too: {exc}",
                free=exc.free,
            )
            err.batch_failed = True  # type: ignore[attr-defined]
            raise err from exc
        t_batch = time.perf_counter() - t_b
        try:
            fresh = FrameSession(grown, self.options, result=solved, **self._init_kwargs)
        except UnderconstrainedError as exc:
            # the batch solved the grown block but iSAM2 cannot factor it: no session to go on
            # with (this one is left mid-update); the solution travels with the error
            err = UnderconstrainedError(
                f"FrameSession: {reason}; the batch re-solve of the grown block converged, but "
                f"a session cannot be rebuilt on it: {str(exc).removeprefix('FrameSession: ')}",
                free=exc.free,
            )
            err.batch_result = solved  # type: ignore[attr-defined]
            err.batch_s = t_batch  # type: ignore[attr-defined]
            raise err from None
        self.__dict__.update(fresh.__dict__)  # the rebuilt session, in place
        self.trace = []
        self.batch, self.batch_s = batch, batch_s
        self.fallback_batch_s = t_batch
        rep = UpdateReport("add_gcps", solved.iterations, len(point_index), 0,
                           solved.termination is Termination.CONVERGED, float("nan"), float("nan"),
                           time.perf_counter() - t0, 0.0, fallback=reason)  # fmt: skip
        self.history = history + [rep]
        return rep

    def _check_survey_near(self, pj: Sequence[int], xyz: F64, sh: F64, sv: F64) -> None:
        """Refuse a survey further than ``IMPOSSIBLE_SURVEY_M`` and ``IMPOSSIBLE_SURVEY_SIGMAS``
        of its sigmas from where the session puts the point: its current estimate, or for a
        point not in the graph yet (a check point) the intersection of its rays through the
        current poses (a point with fewer than two rays cannot be checked so), as the satellite
        session does (:meth:`~blockgraph.solvers.incremental.AdjustmentSession._check_survey_near`).
        Before: a survey 1e7 m off, or lon/lat given as ENU, "converged"."""
        from blockgraph.graphs.frame_block import triangulate_points
        from blockgraph.solvers.incremental import (
            IMPOSSIBLE_SURVEY_M,
            IMPOSSIBLE_SURVEY_SIGMAS,
            ImplausibleObservationError,
        )

        b = self.block
        est = np.full((len(pj), 3), np.nan)
        what = ["where the session puts the point"] * len(pj)
        for q, j in enumerate(pj):
            if self._used[j] and np.isfinite(self._pts[j]).all():
                est[q] = self._pts[j]
        new = [j for q, j in enumerate(pj) if not np.isfinite(est[q]).all()]
        if new:
            start, _ = triangulate_points(b, self._rot, self._cen, None, np.isin(b.obs_point, new))
            for q, j in enumerate(pj):
                if j in new:
                    est[q] = start[j]
                    what[q] = "the intersection of its rays through the session's poses"
        ok = np.isfinite(est).all(axis=1)
        geo = np.full((len(pj), 3), np.nan)
        if ok.any():
            geo[ok] = np.column_stack(b.frame.geodetic_from_enu(est[ok]))
        for q, j in enumerate(pj):
            if not ok[q]:
                continue
            d = xyz[q] - est[q]
            dist = float(np.linalg.norm(d))
            norm = float(np.hypot(np.hypot(d[0], d[1]) / sh[q], d[2] / sv[q]))
            # a UAV block near its frame's origin has lon/lat given as ENU only some 100 m off:
            # recognised as the point's own degrees (either order) and height
            lon, lat, h = geo[q]
            degrees = abs(xyz[q, 2] - h) < LONLAT_AS_ENU_H_M and any(
                abs(xyz[q, 0] - a) < LONLAT_AS_ENU_DEG and abs(xyz[q, 1] - c) < LONLAT_AS_ENU_DEG
                for a, c in ((lon, lat), (lat, lon))
            )
            if (dist > IMPOSSIBLE_SURVEY_M or degrees) and norm > IMPOSSIBLE_SURVEY_SIGMAS:
                detail = (
                    f"the survey of {b.point_names[j]!r} (control_enu[{q}]) lies {dist:.4g} m from "
                    f"{what[q]} ({norm:.3g} of its sigmas)"
                    + (
                        f"; it is the point's longitude, latitude (deg) and height ({lon:.6f}, {lat:.6f}, {h:.2f} m)"
                        if degrees
                        else ""
                    )  # fmt: skip
                )
                raise ImplausibleObservationError(
                    f"FrameSession.add_gcps: {detail}: control_enu are ENU metres in the block's "
                    "frame (not lon/lat or map coordinates: block.frame.enu_from_geodetic), or the "
                    "point index is wrong",
                    detail=detail,
                    rows=[q],
                )

    def _add_gcps(self, point_index: Sequence[int], control_enu: ArrayLike, sigma_h_m: ArrayLike, sigma_v_m: ArrayLike) -> UpdateReport:  # fmt: skip
        from blockgraph.graphs.frame_block import point_key, triangulate_points

        t0 = time.perf_counter()
        pj = [int(j) for j in point_index]
        self.block = b = block_with_gcps(self.block, pj, control_enu, sigma_h_m, sigma_v_m)
        ctrl = b.control_enu
        new = [j for j in pj if not self._used[j]]
        # (tie points eliminated at the start are refused by add_gcps, before anything changes)
        values = gtsam.Values()
        if new:
            mask = np.isin(b.obs_point, new)
            start, _ = triangulate_points(b, self._rot, self._cen, None, mask)
            for j in new:
                x0 = start[j] if np.isfinite(start[j]).all() else ctrl[j]
                self._pts[j] = x0
                values.insert(point_key(j), x0)
                self._used[j] = True
                self._var[j] = True
                self._obs_of[j] = np.flatnonzero(b.obs_point == j)
        # graduated robustness for the new factors, as the batch schedule reaches them: its
        # intermediate robust stages (Huber) first, then the final loss; the rest of the block
        # stays final. Without it, control far more precise than the block's datum (RTK GCPs on a
        # GPS-only block: residuals of 100 sigma and more) would be rejected outright by the
        # redescending loss where the batch accepts it (measured: 3 GCPs at 2 cm on a block with
        # 1 m / 2 m GPS, all flagged, the block moved 6 mm instead of the batch's 1.6 m). Not L2:
        # an unbounded blunder would drag the block while the old factors already run Tukey.
        from blockgraph.factors.robust import RobustLoss
        from blockgraph.solvers.frame_adjust import stage_losses

        phases = [lo for lo in stage_losses(self.options)[:-1] if lo.gcp is not RobustLoss.L2]
        phases.append(self.losses)
        self._phase = (phases[0], set(pj), set(new))
        priors, obs = list(pj), list(new)
        # a GCP again (a new survey): its prior is replaced
        remove = [self._prior_slot.pop(j) for j in pj if j in self._prior_slot]
        n_up, converged, step, first_move, last_inc = 0, False, 0.0, 0.0, 0.0
        irls: set[int] = set()
        last: dict[int, float] = {}
        gps: list[int] = []
        self.trace = []
        t1 = time.perf_counter()
        # the images the loop follows (and measures the move on): those seeing the update's points
        # (new ones or promoted tie points); every image in a pass that adds nothing (a settle)
        seen = np.isin(b.obs_point, list(set(pj) | set(self._obs_of)))
        images = sorted(set(b.obs_image[seen].tolist())) if pj else list(range(b.n_images))
        phase, n_phase = 0, 0
        while True:
            graph = gtsam.NonlinearFactorGraph()
            order: list[tuple[str, int]] = []
            for j in priors:
                graph.add(self._prior(j, j in irls))
                self._prior_at[j] = self._pts[j].copy()
                order.append(("prior", j))
            for i in gps:
                graph.add(self._gps(i))
                self._gps_at[self._gps_rows == i] = self._gps_whitened(np.array([i]))
                order.append(("gps", i))
            for j in obs:
                remove += self._obs_slots.pop(j, [])
                self._obs_at[j] = self._add_projections(graph, self._obs_of[j])
                order += [("obs", j)] * len(self._obs_of[j])
            tu = time.perf_counter()
            if self.gcp_root:
                cg = gtsam.KeyGroupMap()
                for j in self._prior_slot.keys() | set(priors):
                    cg.insert2(point_key(j), 1)
                res = _isam_call(b, self._isam.update, graph, values, remove, cg)
            else:
                res = _isam_call(b, self._isam.update, graph, values, remove)
            self.trace.append(
                (graph.size(), res.getVariablesReeliminated(), time.perf_counter() - tu)
            )
            self._record(res, order)
            n_up += 1
            values = gtsam.Values()
            gcps = list(self._prior_slot)
            before = self._pts[gcps].copy()
            cen_before = self._cen[images].copy()
            self._refresh_state(images, gcps)
            step = float(np.max(np.linalg.norm(self._pts[gcps] - before, axis=1)))
            moved = self._moved()
            inc = float(np.max(np.linalg.norm(self._cen[images] - cen_before, axis=1), initial=0.0))
            first_move = moved if n_up == 1 else first_move
            growing, last_inc = inc > last_inc, inc
            # (a settle pass carries the rest of a move: already its first update may run away)
            ref, n_ref = (self._settle_ref, 0) if self._settling else (first_move, 1)
            if n_up > n_ref and growing and moved > max(DIVERGE_FACTOR * ref, self.max_move_m):
                # the models re-expanded at a moved estimate against tie models expanded once
                # at the start: past their validity the undamped steps run away (measured: the
                # first RTK GCPs on a 3 m / 5 m GPS block, 4 m, then 7, 76, 326 m)
                raise ConvergenceError(
                    f"FrameSession: the update is diverging: the block moved {moved:.3g} m from where "
                    f"its models were expanded after {n_up} iSAM2 updates ("
                    + (
                        f"expanded again after a {ref:.3g} m move"
                        if self._settling
                        else f"the first moved it {ref:.3g} m"
                    )
                    + f"), beyond max_move_m = {self.max_move_m:g} m"
                )
            # re-expand the models whose residual moved enough for the model error to matter
            change = {j: self._prior_change(j) for j in gcps}
            # a Newton model that does not contract its move (Tukey's flat or negative curvature
            # past ~2σ) falls back to the IRLS majoriser for the rest of this update; IRLS
            # converges linearly, so its remaining error is the move times rate / (1 - rate)
            irls |= {j for j in gcps if j in last and change[j] > 0.5 * last[j]}
            for j in irls & last.keys():
                rate = min(change[j] / max(last[j], 1e-300), 0.95)
                change[j] = max(change[j], change[j] * rate / (1.0 - rate))
            priors = [j for j in gcps if change[j] > self.tol_sigma]
            last = {j: self._prior_change(j) for j in priors}
            obs = [j for j, ks in self._obs_of.items()
                   if np.max(np.abs(self._whitened_obs(ks) - self._obs_at[j])) > self.tol_obs_sigma]  # fmt: skip
            gps = self._gps_to_refresh()
            n_phase += 1
            settled = not priors and not obs and not gps
            if phase < len(phases) - 1 and (settled or n_phase > self.extra_updates):
                # the next phase: every new factor re-expanded with its loss
                phase, n_phase = phase + 1, 0
                self._phase = (phases[phase], set(pj), set(new))
                priors = sorted(set(priors) | set(pj))
                obs = sorted(set(obs) | set(new))
                irls, last = set(), {}
            elif settled:
                converged = True
                break
            elif n_up > self.extra_updates * len(phases):
                break
            remove = [self._prior_slot.pop(j) for j in priors] + [
                self._gps_slot.pop(i) for i in gps
            ]
        self._phase = None
        # with a zero wildfire threshold the last refresh's delta is the exact solution already
        wf0 = self.wildfire_threshold == 0.0
        self.estimate = _isam_call(
            b, self._isam.calculateEstimate if wf0 else self._isam.calculateBestEstimate
        )
        t_isam = time.perf_counter() - t1
        self._set_state(self.estimate)
        # the tie points' models are expanded once: their error grows with the square of the
        # block's move from there (measured on the 48-image test block: 0.26-0.78 mm after
        # 0.25 m; 14 mm after 1.6 m when RTK GCPs arrive on a 1 m GPS block; divergence after
        # ~5 m on a 3 m GPS block). Past max_move_m every model is expanded again at the moved
        # estimate (an outer relinearisation: the session rebuilt there) and the update settles
        # from it, until a round moves the block less than max_move_m
        rounds = 0
        while converged and self._moved() > self.max_move_m and not self._settling:
            if rounds == MAX_REEXPANSIONS:
                converged = False
                logger.warning("FrameSession: the block still moved %.3g m after %d re-expansions of "
                               "its models (> max_move_m = %.3g m): not an exact update; re-solve in "
                               "batch", self._moved(), rounds, self.max_move_m,
                               extra={FALLBACK_NOTICE: True})  # fmt: skip
                break
            rounds += 1
            t_r = time.perf_counter()
            sub = self._reexpand_and_settle()
            n_up += sub.iterations
            converged = sub.converged
            t_isam += time.perf_counter() - t_r
        rep = UpdateReport("add_gcps", n_up, len(pj), 0, converged, float("nan"), step,
                           time.perf_counter() - t0, t_isam)  # fmt: skip
        self.history.append(rep)
        return rep

    def check_datum(self) -> None:
        """Raise :class:`~blockgraph.errors.UnderconstrainedError` when the control the current
        solution's robust weights keep cannot fix the datum, as the batch solve tests after its
        robust stages (:func:`~blockgraph.graphs.frame_block.check_datum_after_weights`, naming
        the rejected control); :meth:`add_gcps` runs it after every converged update. The final
        loss's weights of the GPS and GCP priors and of the GCPs' rays, at the state the update
        ended in (a few ms: not the whole :meth:`result`, which projects every observation)."""
        from blockgraph.graphs.frame_block import check_datum_after_weights, used_observations
        from blockgraph.solvers.frame_adjust import _weights, _whitened_enu, stage_losses

        b = self.block
        last = stage_losses(self.options)[-1]
        gps_rows = self._gps_rows
        gps_res = np.full((b.n_images, 3), np.nan)
        sig = np.column_stack([b.gps_sigma_h_m[gps_rows], b.gps_sigma_h_m[gps_rows], b.gps_sigma_v_m[gps_rows]])  # fmt: skip
        gps_res[gps_rows] = -self._gps_whitened(gps_rows) * sig  # measured − adjusted (m)
        gps_w = np.zeros(b.n_images)
        gps_w[gps_rows] = _weights(_whitened_enu(gps_res[gps_rows], b.gps_sigma_h_m[gps_rows],
                                                 b.gps_sigma_v_m[gps_rows]), last.gps, last.threshold)  # fmt: skip
        gcp = np.flatnonzero(b.gcp_mask & self._used)
        gcp_res = np.full((b.n_points, 3), np.nan)
        gcp_res[gcp] = b.control_enu[gcp] - self._pts[gcp]
        gcp_w = np.zeros(b.n_points)
        gcp_w[gcp] = _weights(_whitened_enu(gcp_res[gcp], b.control_sigma_h_m[gcp],
                                            b.control_sigma_v_m[gcp]), last.gcp, last.threshold)  # fmt: skip
        obs_w = np.zeros(b.obs_image.size)  # only the GCPs' rays count in the test
        ks = np.flatnonzero(used_observations(b) & np.isin(b.obs_point, gcp))
        if ks.size:
            obs_w[ks] = _weights(np.linalg.norm(self._whitened_obs(ks), axis=1), last.image, last.threshold)  # fmt: skip
        check_datum_after_weights(b, obs_w, gps_w, gcp_w, gps_res, gcp_res)

    def _moved(self) -> float:
        """How far (m) a camera centre moved from where the models were last expanded."""
        return float(np.max(np.linalg.norm(self._cen - self._expanded_at, axis=1), initial=0.0))

    def _reexpand_and_settle(self) -> UpdateReport:
        """Rebuild the session (tie elimination, prior and observation models, iSAM2) at the
        current estimate of the current block, then converge from it (an update with nothing new:
        the rebuilt models' gradients carry the rest of the move). The batch solution, the
        history and the options stay the session's."""
        batch, batch_s, history = self.batch, self.batch_s, self.history
        current = self.result()
        ref = self._moved()
        self.__init__(self.block, self.options, result=current, **self._init_kwargs)  # type: ignore[misc]
        self.batch, self.batch_s = batch, batch_s
        self._settle_ref = ref  # the move that called for this re-expansion
        self._settling = True
        try:
            sub = self._add_gcps([], np.zeros((0, 3)), 0.0, 0.0)
        finally:
            self._settling = False
        self.history = history  # (add_gcps appended sub to the rebuilt session's own history)
        return sub

    def _record(self, res: Any, order: Sequence[tuple[str, int]]) -> None:
        idx = list(res.getNewFactorsIndices())
        for (kind, j), f in zip(order, idx, strict=True):
            if kind == "prior":
                self._prior_slot[j] = int(f)
            elif kind == "gps":
                self._gps_slot[j] = int(f)
            else:
                self._obs_slots.setdefault(j, []).append(int(f))

    def _set_state(self, est: Any) -> None:
        from blockgraph.graphs.frame_block import pose_key

        poses = np.asarray(gtsam.utilities.extractPose3(est), dtype=float)
        self._rot = poses[:, :9].reshape(-1, 3, 3)
        self._cen = poses[:, 9:].copy()
        self._pts = np.full((self.block.n_points, 3), np.nan)
        self._pts[self._var] = np.asarray(gtsam.utilities.extractPoint3(est), dtype=float)
        if self._ties is not None:  # pose deltas from the ties' linearisation point
            lin = self._ties.poses
            dx = np.array(
                [lin[i].localCoordinates(est.atPose3(pose_key(i))) for i in range(len(lin))]
            )
            self._pts[self._ties.points] = self._ties.points_at(dx)

    def poses_points(self) -> tuple[F64, F64, F64]:
        """Current ``world_from_cam_rotation (I, 3, 3)``, ``centre_enu (I, 3)``, ``points_enu (J, 3)`` (NaN unused)."""
        est = getattr(self, "estimate", None) or _isam_call(
            self.block, self._isam.calculateBestEstimate
        )
        self._set_state(est)
        return self._rot.copy(), self._cen.copy(), self._pts.copy()

    def gcp_outliers(self) -> B:
        """``(J,)`` GCP priors flagged at the current estimate, as
        :func:`~blockgraph.solvers.frame_adjust.adjust_frame_block` flags them (whitened norm
        of surveyed − adjusted over ``options.flag_threshold(3)``); False for non-GCPs."""
        _, _, pts = self.poses_points()
        b = self.block
        d = b.control_enu - pts
        with np.errstate(invalid="ignore"):
            h2 = (d[:, 0] ** 2 + d[:, 1] ** 2) / b.control_sigma_h_m**2
            norm = np.sqrt(h2 + d[:, 2] ** 2 / b.control_sigma_v_m**2)
        return np.asarray(b.gcp_mask & self._used & ~(norm <= self.options.flag_threshold(3)))

    def result(self) -> Any:
        """The current solution as a :class:`~blockgraph.solvers.frame_adjust.FrameAdjustmentResult`
        of the current block (new GCPs included): residuals, final-stage weights and outlier flags
        as the batch reports them; ``stages`` gain one entry per update."""
        from blockgraph.graphs.frame_block import factor_rows
        from blockgraph.solvers.frame_adjust import StageReport, Termination, assemble_frame_result

        rot, cen, pts = self.poses_points()
        obs_rows, gps_rows, gcp_rows, _ = factor_rows(self.block)
        stages = tuple(self.batch.stages) + tuple(
            StageReport(f"update:{r.kind}", r.iterations, float("nan"), float("nan"))
            for r in self.history
        )
        conv = all(r.converged for r in self.history)
        return assemble_frame_result(
            self.block, self.options, obs_rows, gps_rows, gcp_rows, rot, cen, pts,
            self.batch.cameras, stages, self.batch.termination if conv else Termination.MAX_ITERATIONS,
            self.batch.solve_s,
        )  # fmt: skip


def save_frame_session(out_dir: Any, result: Any, **extra: Any) -> Any:
    """Write ``out_dir/frame_session.pkl`` (atomically): the solved block (``result``, a
    :class:`~blockgraph.solvers.frame_adjust.FrameAdjustmentResult` — its block, options and
    solution) and ``extra`` (e.g. the output CRS and report options), so that
    ``blockgraph update out_dir ...`` can continue it with a :class:`FrameSession`. Only open
    files you wrote: this is a pickle."""
    import pickle
    from pathlib import Path

    Path(out_dir).mkdir(parents=True, exist_ok=True)  # (as save_session does)
    p = Path(out_dir) / FRAME_SESSION_FILE
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("wb") as fh:
        pickle.dump({"format": _FORMAT, "result": result, **extra}, fh, protocol=pickle.HIGHEST_PROTOCOL)  # fmt: skip
    tmp.replace(p)
    return p


def load_frame_session_state(out_dir: Any) -> tuple[Any, dict[str, Any]]:
    """The saved solution (a :class:`~blockgraph.solvers.frame_adjust.FrameAdjustmentResult`) and
    extras of ``out_dir/frame_session.pkl`` (see :func:`save_frame_session`)."""
    from pathlib import Path

    from blockgraph.io.outputs import load_pickle

    p = Path(out_dir) / FRAME_SESSION_FILE
    if not p.is_file():
        raise InvalidInputError(f"{out_dir}: no {FRAME_SESSION_FILE} (not the output of `blockgraph adjust frame --out`)")  # fmt: skip
    # a truncated or damaged file: named, with the remedy (not pickle's bare exception)
    remedy = "re-run `blockgraph adjust frame ... --out DIR` to write a new session"
    d = load_pickle(p, f"a blockgraph frame session ({_FORMAT})", remedy)
    if not isinstance(d, dict) or d.get("format") != _FORMAT:
        raise InvalidInputError(f"{p}: not a blockgraph frame session file ({_FORMAT}); {remedy}")
    if "result" not in d:
        raise InvalidInputError(f"{p}: frame session file without its solution (result); {remedy}")
    res = d.pop("result")
    d.pop("format")
    return res, d


def open_frame_session(out_dir: Any, **session_options: Any) -> tuple[FrameSession, dict[str, Any]]:  # fmt: skip
    """Reopen ``out_dir/frame_session.pkl`` as a :class:`FrameSession` on its saved solution (no
    batch re-solve); returns the session and the saved extras."""
    res, d = load_frame_session_state(out_dir)
    return FrameSession(res.block, res.options, result=res, **session_options), d


def with_new_points(result: Any, names: Sequence[str], control_enu: ArrayLike, sigma_h_m: ArrayLike,
                    sigma_v_m: ArrayLike, obs_image: ArrayLike, obs_point_name: Sequence[str],
                    obs_uv_px: ArrayLike, obs_sigma_px: ArrayLike) -> Any:  # fmt: skip
    """A solved frame block's result with new points (role check, surveyed ``control_enu``) and
    their image observations appended to its block, unsolved (NaN) — ready for
    :meth:`FrameSession.add_gcps` to make them GCPs. Each new point needs two or more rays."""
    from blockgraph.graphs.frame_block import PointRole

    b = result.block
    names = list(names)
    if len(set(names)) != len(names) or set(names) & set(b.point_names):
        raise InvalidInputError(f"new frame points must be new and unique: {names[:5]}")
    xyz = np.asarray(control_enu, dtype=float).reshape(-1, 3)
    j0 = b.n_points
    jn = {n: j0 + q for q, n in enumerate(names)}
    unknown = [p for p in obs_point_name if p not in jn]
    if unknown:
        raise InvalidInputError(f"observations of points that are neither new nor given: {unknown[:5]}")  # fmt: skip
    op = np.array([jn[p] for p in obs_point_name], dtype=np.int64)
    rays = np.bincount(op - j0, minlength=len(names)) if op.size else np.zeros(len(names), int)
    few = [n for n, c in zip(names, rays, strict=True) if c < 2]
    if few:
        raise InvalidInputError(f"new GCPs need image observations in two or more images: {few[:5]}")  # fmt: skip
    sh = np.broadcast_to(np.asarray(sigma_h_m, dtype=float), (len(names),))
    sv = np.broadcast_to(np.asarray(sigma_v_m, dtype=float), (len(names),))
    nb = replace(
        b,
        point_names=tuple(b.point_names) + tuple(names),
        point_roles=tuple(b.point_roles) + tuple(PointRole.CHECK for _ in names),
        points_enu=np.concatenate([b.points_enu, xyz]),
        control_enu=np.concatenate([b.control_enu, xyz]),
        control_sigma_h_m=np.concatenate([b.control_sigma_h_m, sh]),
        control_sigma_v_m=np.concatenate([b.control_sigma_v_m, sv]),
        obs_image=np.concatenate([b.obs_image, np.asarray(obs_image, dtype=np.int64)]),
        obs_point=np.concatenate([b.obs_point, op]),
        obs_uv_px=np.concatenate([b.obs_uv_px, np.asarray(obs_uv_px, dtype=float).reshape(-1, 2)]),
        obs_sigma_px=np.concatenate([b.obs_sigma_px, np.broadcast_to(np.asarray(obs_sigma_px, dtype=float), op.shape)]),
    )  # fmt: skip
    return replace(result, block=nb,
                   points_enu=np.concatenate([result.points_enu, np.full((len(names), 3), np.nan)]))  # fmt: skip

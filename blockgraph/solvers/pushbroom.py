"""Batch adjustment of a :class:`~blockgraph.graphs.pushbroom_block.PushbroomBlockProblem`.

:func:`solve_pushbroom` runs the engine of :func:`blockgraph.solvers.adjust.adjust` on a pushbroom
problem: the same IRLS stages of :func:`~blockgraph.solvers.lm.levenberg_marquardt` with Schur
elimination of the ground points (:func:`~blockgraph.solvers.adjust.run_stages`, whose
:class:`~blockgraph.solvers.adjust.RpcObjective` only needs the problem interface), the same rank
diagnosis plus :func:`check_sigmas`, and the same posterior (redundancy, σ0², covariances:
:func:`~blockgraph.solvers.adjust.posterior`); it returns a :class:`PushbroomSolution`, the
shared :class:`~blockgraph.solvers.result.BlockSolution` with the correction estimates.

Correction parameters are in theta units: attitude polynomial coefficients in µrad
(``roll_k_urad`` multiplies ``tau**k``, ``tau`` the group's normalised time), position bias in m
(orbital along/across/radial, radial up), look-angle scale in ppm.

Under-determination is tested twice before the first iteration: the shared rank test, and
:func:`check_sigmas` on the a-priori sigmas of the correction parameters expressed as ground
displacements (:func:`ground_scales`) relative to the observations' precision on the ground, so
that one threshold (``max_dilution``, default :data:`MAX_GROUND_DILUTION`) means the same for
µrad, m and ppm and for any observation sigma. Errors of either test carry
pushbroom advice (attitude order, priors), not the RPC adjustment's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, SensorModelError, UnderconstrainedError
from blockgraph.graphs.pushbroom_block import PushbroomBlockProblem
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.solvers.adjust import SolverOptions, posterior, run_stages
from blockgraph.solvers.lm import ProgressCallback
from blockgraph.solvers.rank import RankWording
from blockgraph.solvers.result import BlockSolution

F64 = NDArray[np.float64]

__all__ = [
    "CorrectionEstimate",
    "PushbroomSolution",
    "solve_pushbroom",
    "check_sigmas",
    "GroundScales",
    "ground_scales",
    "MAX_GROUND_DILUTION",
    "UNDERCONSTRAINED_ADVICE",
]

#: Default threshold of :func:`check_sigmas`: a direction of the correction parameters is
#: under-determined when its ground-equivalent a-priori sigma exceeds this many times the median
#: image observation's sigma on the ground (``sigma_px`` × GSD). The ratio, unlike a sigma in
#: metres, does not depend on the observation sigmas. Measured (tests/pushbroom, scratch runs):
#: the determined set-ups of the tests give at most 43 (the coupled roll/yaw drifts of the
#: oblique images of a triplet with GCPs on the nadir grid: 48 m against a median 1.1 m),
#: usually < 20 (real Pleiades/WorldView/CTX/LRO runs 2–20); degenerate set-ups give ≥ 800: an
#: orbital position bias without a prior on one image (synthetic 10 km swath, 800 m relief:
#: 530 m = 850 × 0.63 m; Pleiades 2018 with 1 px / 0.1 px observations: 4.0e3 / 2.9e4), a
#: position bias with a look-angle scale (~7e4), drifts with all GCPs on one image line (~2e5).
MAX_GROUND_DILUTION = 300.0

#: What to do about an under-determined pushbroom adjustment (appended to every such error).
UNDERCONSTRAINED_ADVICE = (
    "Add GCPs spread over the image rows and columns, lower --attitude-order "
    "(PushbroomOptions.attitude_order), or add zero-mean priors: --attitude-prior-sigma, "
    "--position-prior-sigma (the ephemeris accuracy), --look-scale-prior-sigma "
    "(PushbroomOptions.*_prior_sigma_*)."
)
#: the rank test's wording for the pushbroom corrections
PUSHBROOM_WORDING = RankWording(
    parameters="correction parameters", priors="correction priors", advice=UNDERCONSTRAINED_ADVICE
)


@dataclass(frozen=True)
class CorrectionEstimate:
    """One correction group's parameters (theta units: µrad, m, ppm) and posterior sigmas."""

    group: str
    images: tuple[str, ...]
    names: tuple[str, ...]
    values: F64
    sigmas: F64
    time_ref_s: float
    time_scale_s: float

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{param: (value, sigma)}``."""
        return {n: (float(v), float(s)) for n, v, s in zip(self.names, self.values, self.sigmas, strict=True)}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class PushbroomSolution(BlockSolution):
    """Outcome of :func:`solve_pushbroom`: the fields of
    :class:`~blockgraph.solvers.result.BlockSolution` (``residuals_px`` through the adjusted
    models, ``gcp_residuals_m``, points, σ0², ...) plus ``estimates``, one
    :class:`CorrectionEstimate` per group, and ``theta_covariance (nb, nb)`` in theta units.
    """

    estimates: tuple[CorrectionEstimate, ...]
    theta_covariance: F64

    @property
    def thetas(self) -> tuple[F64, ...]:
        return tuple(e.values for e in self.estimates)


@dataclass(frozen=True)
class GroundScales:
    """How the correction parameters of a problem move the ground (for :func:`check_sigmas`).

    ``per_param_m (nb,)``: ground displacement (m) per unit of each parameter, in
    ``problem.param_names`` order: roll and pitch (µrad) × 1e-6 × the range to the ground, yaw
    (µrad) and the look-angle scale (ppm) × 1e-6 × half the swath (they move the image edges),
    position biases 1 m/m, drift terms (``roll_k`` …, ``tau`` in [-1, 1]) like their base axis;
    a group takes the largest range and swath of its images. ``observation_sigma_m``: the median
    image observation sigma on the ground (``sigma_px`` × the across-track GSD of its image).
    """

    per_param_m: F64
    observation_sigma_m: float


def _image_geometry(model: PushbroomModel) -> tuple[float, float, float]:
    """``(range_m, half_swath_m, gsd_m)`` of an image: sensor-to-ground distance at the image
    centre, half the ground distance between its first and last columns on the middle row, and
    that distance per column (at the mid height of the model's extent)."""
    e = model.extent()
    h = 0.5 * (e.h_min_m + e.h_max_m)
    mid_c, mid_r = 0.5 * (model.n_cols - 1), 0.5 * (model.n_rows - 1)
    g = model.ground_from_image_ecef([0.0, mid_c, model.n_cols - 1.0], [mid_r] * 3, [h] * 3)
    rng = float(np.linalg.norm(g[1] - model.camera_position_ecef([mid_r])[0]))
    swath = float(np.linalg.norm(g[2] - g[0]))
    if not (np.isfinite(rng) and np.isfinite(swath) and rng > 0 and swath > 0):
        raise SensorModelError(f"image {model.name!r}: its middle row does not reach the ground")
    return rng, 0.5 * swath, swath / (model.n_cols - 1)


def ground_scales(problem: PushbroomBlockProblem) -> GroundScales:
    """The :class:`GroundScales` of a problem (from each image's unadjusted geometry)."""
    obs = problem.observations
    geom = [_image_geometry(im.model) for im in obs.images]
    out = []
    for q in range(obs.n_groups):
        rng = max(g[0] for g, im in zip(geom, obs.images, strict=True) if im.group == q)
        half = max(g[1] for g, im in zip(geom, obs.images, strict=True) if im.group == q)
        for n in problem.corrections.param_names:
            if n.startswith(("roll_", "pitch_")):
                out.append(1e-6 * rng)
            elif n.startswith("yaw_") or n == "look_scale_ppm":
                out.append(1e-6 * half)
            else:  # along_m, across_m, radial_m
                out.append(1.0)
    gsd = np.array([g[2] for g in geom])[obs.image_index]
    sigma_m = float(np.median(obs.sigma_px * gsd)) if gsd.size else 1.0
    return GroundScales(np.asarray(out, dtype=float), sigma_m)


def _eigen_sigmas(s: F64) -> tuple[F64, F64]:
    ev, vec = np.linalg.eigh(0.5 * (s + s.T))
    return 1.0 / np.sqrt(np.maximum(ev, 1e-300)), vec


def _loaded_names(v: F64, names: tuple[str, ...], loading: float) -> list[str]:
    a = np.abs(v)
    return [names[i] for i in np.flatnonzero(a >= loading * a.max())]


def check_sigmas(
    s: F64,
    names: tuple[str, ...],
    max_sigma: float,
    loading: float = 0.3,
    *,
    ground: GroundScales | None = None,
    max_dilution: float = MAX_GROUND_DILUTION,
) -> None:
    """Raise :class:`UnderconstrainedError` for directions of the reduced matrix ``S`` (theta
    units, whitened observations) that the observations do not determine.

    Two tests on the a-priori sigma ``1/sqrt(eigenvalue)`` of each eigen-direction:

    * with ``ground`` (:func:`ground_scales`): the parameters are expressed as ground
      displacements (m), ``D⁻¹ S D⁻¹`` with ``D = diag(ground.per_param_m)``, and a direction
      whose sigma exceeds ``max_dilution`` × ``ground.observation_sigma_m`` is reported (see
      :data:`MAX_GROUND_DILUTION` for the measured values). This is the meaningful test: e.g. a
      position bias without a prior on one Pleiades image trades against roll and pitch (roll
      1.4e4 ± 1.4e3 µrad against across 9.5 ± 0.9 km), while the yaw of an image without GCPs
      stays within metres;
    * in theta units (µrad / m / ppm mixed): sigmas above ``max_sigma`` (kept for callers that
      set it; the default 1e4 only catches gross cases, e.g. drift terms with all GCPs on one
      image line, sigmas 1e5–1e7 µrad).
    """
    if s.size == 0:
        return
    parts: list[str] = []
    free: list[str] = []
    sig, vec = _eigen_sigmas(s)
    bad = np.flatnonzero(sig > max_sigma)
    for q in bad[np.argsort(-sig[bad])]:
        ns = _loaded_names(vec[:, q], names, loading)
        free += [n for n in ns if n not in free]
        parts.append(f"[{', '.join(ns[:8])}{', ...' if len(ns) > 8 else ''}] (sigma {sig[q]:.1e} µrad / m / ppm)")  # fmt: skip
    limit = ""
    if ground is not None:
        d = np.asarray(ground.per_param_m, dtype=float).reshape(-1)
        if d.shape != (s.shape[0],) or not np.all(np.isfinite(d) & (d > 0)):
            raise InvalidInputError(f"ground scales must be {s.shape[0]} positive values, got {d!r}")  # fmt: skip
        unit = ground.observation_sigma_m
        limit = f"{max_dilution:g} × the median observation's {unit:.3g} m on the ground, or "
        sig_g, vec_g = _eigen_sigmas(s / np.outer(d, d))
        bad_g = np.flatnonzero(sig_g > max_dilution * unit)
        for q in bad_g[np.argsort(-sig_g[bad_g])]:
            ns = _loaded_names(vec_g[:, q], names, loading)
            if all(n in free for n in ns):
                continue  # already reported by the theta-unit test
            free += [n for n in ns if n not in free]
            v = sig_g[q] * vec_g[:, q] / d  # one sigma along the direction, theta units
            mix = ", ".join(f"{names[i]} {v[i]:+.3g}" for i in (names.index(n) for n in ns[:8]))
            parts.append(f"[{mix}{', ...' if len(ns) > 8 else ''}] (ground-equivalent sigma {sig_g[q]:.2g} m)")  # fmt: skip
    if not parts:
        return
    raise UnderconstrainedError(
        f"{len(parts)} direction(s) of the correction parameters are not determined by the observations "
        f"(a-priori sigma above {limit}{max_sigma:g} µrad / m / ppm): "
        + "; ".join(parts[:6]) + ". " + UNDERCONSTRAINED_ADVICE,
        free=free,
    )  # fmt: skip


def solve_pushbroom(
    problem: PushbroomBlockProblem,
    options: SolverOptions | None = None,
    *,
    max_sigma: float = 1e4,
    max_dilution: float = MAX_GROUND_DILUTION,
    images: tuple[tuple[str, ...], ...] | None = None,
    time_frames_s: tuple[tuple[float, float], ...] | None = None,
    callback: ProgressCallback | None = None,
) -> PushbroomSolution:
    """Adjust correction parameters and ground points (see the module docstring).

    ``max_sigma``, ``max_dilution``: see :func:`check_sigmas`. ``images``/``time_frames_s`` (per group) only
    label the estimates. Raises
    :class:`UnderconstrainedError` naming the free parameters when the observations and priors
    do not determine them (e.g. GCPs on one line with a drift term, an attitude order above what
    the GCPs support), before any iteration.
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    ground = ground_scales(problem)
    run = run_stages(
        problem,  # type: ignore[arg-type]  # the solver interface of a pushbroom problem
        opts,
        callback,
        has_control=problem.has_control,
        weak_rtol=None,
        check=lambda s0: check_sigmas(s0, problem.param_names, max_sigma, ground=ground,
                                      max_dilution=max_dilution),
        reuse_families=False,  # relinearised at every stage start, as always (warm-started projection)
        wording=PUSHBROOM_WORDING,
    )  # fmt: skip
    obj, state = run.objective, run.state
    t0 = time.perf_counter()
    fams = obj.families(state, jacobians=False)
    ws, _ = obj.weights_and_cost(fams)
    post = posterior(problem, opts, obj, state, run.neq, run.stages, fams, ws, 1, (t_start, run.linearize_s, run.solve_s, t0))  # type: ignore[arg-type]  # fmt: skip
    off = obj.layout.offsets
    names = problem.corrections.param_names
    groups_images = images or tuple((g,) for g in problem.group_names)
    frames = time_frames_s or tuple((float("nan"), float("nan")) for _ in problem.group_names)
    estimates = tuple(
        CorrectionEstimate(g, groups_images[q], names, state.theta[off[q] : off[q + 1]].copy(),
                           post.sigmas[off[q] : off[q + 1]].copy(), frames[q][0], frames[q][1])
        for q, g in enumerate(problem.group_names)
    )  # fmt: skip
    return PushbroomSolution(
        **post.fields,
        residuals_px=problem.observations.residual_px(state.points_enu, obj.thetas(state.theta)),
        residuals_whitened=fams[0].residual,
        weights=ws[0],
        outliers=opts.robust.outliers(fams[0].norms()),
        estimates=estimates,
        theta_covariance=post.covariance.bias,
    )

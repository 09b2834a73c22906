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
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import UnderconstrainedError
from blockgraph.graphs.pushbroom_block import PushbroomBlockProblem
from blockgraph.solvers.adjust import SolverOptions, posterior, run_stages
from blockgraph.solvers.lm import ProgressCallback
from blockgraph.solvers.result import BlockSolution

F64 = NDArray[np.float64]

__all__ = ["CorrectionEstimate", "PushbroomSolution", "solve_pushbroom", "check_sigmas"]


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


def check_sigmas(s: F64, names: tuple[str, ...], max_sigma: float, loading: float = 0.3) -> None:
    """Raise :class:`UnderconstrainedError` for directions of the reduced matrix ``S`` (theta
    units, whitened observations) whose a-priori sigma ``1/sqrt(eigenvalue)`` exceeds ``max_sigma``.

    The unit-diagonal rank test (:func:`~blockgraph.solvers.rank.check_determined`) catches exact
    singularities; this one catches the pushbroom's practical ones, e.g. drift terms with all
    GCPs on one image line, where the only information left is the few-pixel spread of their
    line times (measured: sigmas 1e5–1e7 µrad, relative eigenvalues ~1e-9, while weak but
    genuine directions such as the yaw of an image without GCPs stay below ~1e3 µrad).
    """
    if s.size == 0:
        return
    ev, vec = np.linalg.eigh(0.5 * (s + s.T))
    sig = 1.0 / np.sqrt(np.maximum(ev, 1e-300))
    bad = np.flatnonzero(sig > max_sigma)
    if bad.size == 0:
        return
    free: list[str] = []
    parts = []
    for q in bad[np.argsort(-sig[bad])]:
        a = np.abs(vec[:, q])
        ns = [names[i] for i in np.flatnonzero(a >= loading * a.max())]
        free += [n for n in ns if n not in free]
        parts.append(f"[{', '.join(ns[:8])}{', ...' if len(ns) > 8 else ''}] (sigma {sig[q]:.1e})")
    raise UnderconstrainedError(
        f"{bad.size} direction(s) of the correction parameters are not determined by the observations "
        f"(a-priori sigma above {max_sigma:g} µrad / m / ppm): " + "; ".join(parts[:6])
        + ". Use a lower attitude order, spread the GCPs in time (rows) and across the image, or add priors.",
        free=free,
    )  # fmt: skip


def solve_pushbroom(
    problem: PushbroomBlockProblem,
    options: SolverOptions | None = None,
    *,
    max_sigma: float = 1e4,
    images: tuple[tuple[str, ...], ...] | None = None,
    time_frames_s: tuple[tuple[float, float], ...] | None = None,
    callback: ProgressCallback | None = None,
) -> PushbroomSolution:
    """Adjust correction parameters and ground points (see the module docstring).

    ``max_sigma``: see :func:`check_sigmas`. ``images``/``time_frames_s`` (per group) only
    label the estimates. Raises
    :class:`UnderconstrainedError` naming the free parameters when the observations and priors
    do not determine them (e.g. GCPs on one line with a drift term, an attitude order above what
    the GCPs support), before any iteration.
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    run = run_stages(
        problem,  # type: ignore[arg-type]  # the solver interface of a pushbroom problem
        opts,
        callback,
        has_control=problem.has_control,
        weak_rtol=None,
        check=lambda s0: check_sigmas(s0, problem.param_names, max_sigma),
        reuse_families=False,  # relinearised at every stage start, as always (warm-started projection)
    )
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

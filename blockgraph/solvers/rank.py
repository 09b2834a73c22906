"""Detect free (undetermined) parameters of the reduced system and name them.

The reduced normal matrix ``S`` (points eliminated) is scaled to unit diagonal
(``Ŝ = D^-½ S D^-½``, so the test does not depend on units) and eigen-decomposed. Directions whose
eigenvalue is below ``rtol · λ_max`` are free; each is reported by the parameters carrying at
least ``loading`` of its largest component. A parameter with no information at all (zero
diagonal) is free on its own.

A block without any absolute control (no ground prior and no bias prior) is free by construction:
a common translation of the ground together with the image shifts it induces leaves every image
residual unchanged, up to the RPCs' slight non-linearity, so its eigenvalue is small but not zero.
:func:`check_determined` then names the three weakest directions (the datum) explicitly instead
of trusting a threshold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import UnderconstrainedError

F64 = NDArray[np.float64]

__all__ = ["free_directions", "check_determined", "check_bias_sigmas", "RankWording", "RPC_WORDING"]


@dataclass(frozen=True)
class RankWording:
    """How :func:`check_determined` names the parameters, their priors and what to do, per
    sensor model (the RPC bias or the pushbroom's corrections)."""

    parameters: str
    priors: str
    advice: str


#: the RPC bias block's wording (the default)
RPC_WORDING = RankWording(
    parameters="bias parameters",
    priors="bias priors",
    advice="Add GCPs, observations or weak bias priors (--bias-prior-sigma on the command line, "
    "SolverOptions.bias_prior_sigma_px in the API).",
)


def _loaded(v: F64, names: Sequence[str], idx: NDArray[np.int64], loading: float) -> list[str]:
    a = np.abs(v)
    return [names[idx[i]] for i in np.flatnonzero(a >= loading * a.max())]


def free_directions(
    s: F64, names: Sequence[str], rtol: float = 1e-10, loading: float = 0.3, force: int = 0
) -> list[tuple[float, list[str]]]:
    """Free directions of ``S`` as ``(relative eigenvalue, parameter names)``, weakest first.

    ``force`` reports at least that many of the weakest directions whatever their eigenvalue.
    """
    d = np.diag(s).copy()
    out: list[tuple[float, list[str]]] = []
    zero = ~(d > 0)
    for i in np.flatnonzero(zero):
        out.append((0.0, [names[int(i)]]))
    idx = np.flatnonzero(~zero)
    if idx.size == 0:
        return out
    sc = 1.0 / np.sqrt(d[idx])
    sh = s[np.ix_(idx, idx)] * sc[:, None] * sc[None, :]
    sh = 0.5 * (sh + sh.T)
    ev = np.linalg.eigvalsh(sh)
    top = max(float(ev[-1]), 1e-300)
    if force == 0 and float(ev[0]) >= rtol * top:
        return out  # nothing to name: skip the eigenvectors
    ev, vec = np.linalg.eigh(sh)
    for q in range(ev.size):
        rel = float(ev[q]) / top
        if rel < rtol or q < force:
            out.append((rel, _loaded(vec[:, q], names, idx, loading)))
        else:
            break
    return out


def check_determined(
    s: F64,
    names: Sequence[str],
    *,
    has_control: bool,
    rtol: float = 1e-10,
    weak_rtol: float | None = None,
    wording: RankWording = RPC_WORDING,
) -> list[str]:
    """Raise :class:`UnderconstrainedError` naming free parameters of the reduced matrix ``S``.

    With ``weak_rtol`` (> ``rtol``) returns the parameters of *weakly determined* directions
    (relative eigenvalue between ``rtol`` and ``weak_rtol``) instead of raising for them: e.g. an
    affine block with a single GCP, whose scale/rotation only the RPCs' slight non-linearity fixes
    (relative eigenvalue ~1e-7; bias sigmas of ~80 px in our simulation), is solved but reported.
    ``wording``: the parameters' names and the advice in the message (see :class:`RankWording`).
    """
    tol = rtol if weak_rtol is None else max(rtol, weak_rtol)
    dirs = free_directions(s, names, rtol=tol, force=0 if has_control else 3)
    weak = [(rel, ns) for rel, ns in dirs if has_control and rel >= rtol]
    dirs = [(rel, ns) for rel, ns in dirs if not (has_control and rel >= rtol)]
    if not dirs:
        out: list[str] = []
        for _, ns in weak:
            out.extend(n for n in ns if n not in out)
        return out
    free: list[str] = []
    for _, ns in dirs:
        for n in ns:
            if n not in free:
                free.append(n)
    parts = [
        f"[{', '.join(ns[:8])}{', ...' if len(ns) > 8 else ''}] (relative eigenvalue {rel:.1e})"
        for rel, ns in dirs[:6]
    ]
    why = (
        ""
        if has_control
        else f"the block has no ground control and no {wording.priors}, so its datum is free; "
    )
    raise UnderconstrainedError(
        f"{why}{len(dirs)} free direction(s) in the {wording.parameters}: "
        + "; ".join(parts)
        + f". {wording.advice}",
        free=free,
    )


def check_bias_sigmas(
    names: Sequence[str],
    sigmas: Sequence[float] | F64,
    limit_px: float,
    *,
    where: str = "",
    advice: str,
) -> None:
    """Raise :class:`UnderconstrainedError` naming the bias parameters whose posterior sigma is
    above ``limit_px`` (or not finite): a block the rank test lets through that is still
    ill-conditioned in practice. ``where`` qualifies the block in the message (e.g. " by the
    joint block"), ``advice`` ends it. Shared by the satellite engine
    (:func:`blockgraph.analysis.satellite.check_practically_determined`) and the joint solve."""
    loose = [(n, float(sg)) for n, sg in zip(names, sigmas, strict=True) if not sg <= limit_px]
    if not loose:
        return
    listed = ", ".join(f"{n} (sigma {sg:.3g} px)" for n, sg in loose[:12])
    listed += ", ..." if len(loose) > 12 else ""
    raise UnderconstrainedError(
        f"{len(loose)} bias parameter(s) are practically undetermined{where}, posterior sigma above "
        f"{limit_px:g} px: {listed}. {advice}",
        free=[n for n, _ in loose],
    )


def rejected_redundancy_message(
    loss: str,
    n_rejected: int,
    n_obs: int,
    g_rejected: int,
    n_gcp: int,
    redundancy: int,
    median_norm: float,
    named: str = "",
) -> str:
    """Why a robust solve's kept observations no longer determine the unknowns: ``n_rejected`` of
    ``n_obs`` image observations (``named``: some of them) and ``g_rejected`` of ``n_gcp`` GCP
    priors rejected, the redundancy left and the median normalised image residual. When the
    marks fit (median ≤ 3) and GCP priors were rejected, the surveyed coordinates are blamed
    (measured on real Pléiades: GCP heights in feet, every prior rejected, the marks fitted)."""
    why = (
        f"The data disagree with their sigmas (median normalised image residual {median_norm:.3g}; "
        "about 1 is expected): a table noisier than --image-sigma / --gcp-sigma-xy / --gcp-sigma-h say, "
        "or blunders"
    )
    if g_rejected and not median_norm > 3.0:
        why = (
            f"The image marks fit (median normalised residual {median_norm:.3g}) but the surveyed "
            f"coordinates of {g_rejected} GCP(s) disagree with them: another datum, CRS, unit (feet?) or "
            "height reference (--geoid-undulation), mislabelled points, or --gcp-sigma-xy / --gcp-sigma-h "
            "too small"
        )
    return (
        f"the {loss} loss rejected {n_rejected} of {n_obs} image observations{named} and {g_rejected} of "
        f"{n_gcp} GCP priors: the rest no longer determine the unknowns (redundancy {redundancy}). {why}. "
        "Give realistic sigmas, or use --robust huber, which down-weights without rejecting."
    )

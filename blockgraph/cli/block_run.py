"""What the ``blockgraph adjust satellite`` and ``adjust pushbroom`` commands share: their common
options, progress output, reading points.csv/obs.csv and the closing summary of a block adjustment."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from blockgraph.analysis.accuracy import AccuracySummary
    from blockgraph.graphs.observations import GroundPoints, ImageObservations
    from blockgraph.solvers.result import BlockSolution

__all__ = [
    "add_robust_arguments",
    "add_sigma_arguments",
    "add_run_arguments",
    "add_output_arguments",
    "progress_output",
    "read_points_and_observations",
    "add_height_arguments",
    "check_positive",
    "SIGMA_FLAG_UNITS",
    "MIN_PRIOR_SIGMA",
    "check_needed_options",
    "INPUT_OPTIONS",
    "input_options",
    "ellipsoidal_heights",
    "print_summary",
    "CostFall",
    "CostTrace",
    "RECENT_ITERATIONS",
]


def add_robust_arguments(p: Any) -> None:
    """``--robust`` and ``--tukey-threshold``."""
    p.add_argument("--robust", default="tukey", choices=["none", "huber", "tukey"], help="robust loss (default: %(default)s, reached via L2 -> Huber -> Tukey)")  # fmt: skip
    p.add_argument("--tukey-threshold", type=float, default=4.685, metavar="C", help="Tukey threshold on whitened residuals (default: %(default)s)")  # fmt: skip


def add_sigma_arguments(p: Any) -> None:
    """``--image-sigma``, ``--gcp-sigma-xy`` and ``--gcp-sigma-h`` (the defaults of missing sigmas)."""
    p.add_argument("--image-sigma", type=float, default=1.0, metavar="PX", help="image sigma where obs.csv gives none (default: %(default)s px)")  # fmt: skip
    p.add_argument("--gcp-sigma-xy", type=float, default=0.5, metavar="M", help="GCP horizontal sigma where points.csv gives none (default: %(default)s m)")  # fmt: skip
    p.add_argument("--gcp-sigma-h", type=float, default=1.0, metavar="M", help="GCP height sigma where points.csv gives none (default: %(default)s m)")  # fmt: skip


def add_height_arguments(p: Any, heights_of: str = "points.csv") -> None:
    """``--geoid-undulation``: the datum of the surveyed heights of ``heights_of`` (the files the
    command's ``--points`` takes: ``adjust satellite`` also an ASP .gcp file or a GeoJSON of GCP
    marks, ``adjust pushbroom`` points.csv only)."""
    p.add_argument("--geoid-undulation", type=float, metavar="N_M",
                   help=f"the surveyed heights of {heights_of} are geoid (orthometric, "
                        "e.g. mean-sea-level) heights: h = H + N with this undulation N (m) for the whole "
                        "block (default: none, they are WGS84 ellipsoidal heights); every output stays ellipsoidal")  # fmt: skip


def ellipsoidal_heights(points: GroundPoints, geoid_undulation_m: float | None) -> GroundPoints:
    """``points`` with their surveyed heights made ellipsoidal, ``h = H + N`` (unchanged for None)."""
    import dataclasses
    import math

    from blockgraph.errors import InvalidInputError

    if geoid_undulation_m is None:
        return points
    if not math.isfinite(geoid_undulation_m) or abs(geoid_undulation_m) > 150.0:
        raise InvalidInputError(
            f"--geoid-undulation must be a finite undulation in metres (the geoid lies within about "
            f"-107..+86 m of the WGS84 ellipsoid), got {geoid_undulation_m}"
        )
    return dataclasses.replace(points, h_m=points.h_m + float(geoid_undulation_m))


def add_run_arguments(p: Any) -> None:
    """``--gcps`` and ``--max-iterations``."""
    p.add_argument("--gcps", nargs="+", metavar="ID", help="use only these surveyed points as control: the GCPs listed stay GCPs, check points listed become GCPs, "
                   "the other GCPs become check points (default: the roles of the points table)")  # fmt: skip
    p.add_argument("--max-iterations", type=int, default=50, metavar="N", help="LM iterations per robust stage (default: %(default)s)")  # fmt: skip


#: the reading options of `adjust satellite` / `adjust pushbroom` that report.json records (under
#: ``options``) and `blockgraph update` keeps: the defaults of what new rows do not give
INPUT_OPTIONS = ("image_sigma_px", "points_geoid_undulation_m")


def input_options(args: Any) -> dict[str, Any]:
    """:data:`INPUT_OPTIONS` of a run's arguments (``--image-sigma``, ``--geoid-undulation``)."""
    return {"image_sigma_px": args.image_sigma, "points_geoid_undulation_m": args.geoid_undulation}


#: the unit of each sigma flag: a sigma flag is also held to the smallest sigma of its unit
#: (:data:`~blockgraph.graphs.observations.MIN_SIGMA_PX` / ``MIN_SIGMA_M``, the bound every
#: observation and prior is built with); bias priors are in image pixels
SIGMA_FLAG_UNITS = {
    "--image-sigma": "px",
    "--bias-prior-sigma": "px",
    "--gcp-sigma-xy": "m",
    "--gcp-sigma-h": "m",
    "--gcp-sigma-v": "m",
    "--gps-sigma-h": "m",
    "--gps-sigma-v": "m",
    "--position-prior-sigma": "m",
    "--look-scale-prior-sigma": "ppm",
    "--attitude-prior-sigma": "urad",
}

#: the smallest prior sigma of a pushbroom look-angle scale (ppm) and attitude coefficient (µrad)
#: (the px / m bounds are :data:`~blockgraph.graphs.observations.MIN_SIGMA_PX` / ``MIN_SIGMA_M``).
#: The best look-angle calibrations are good to about 1 ppm and the best attitude knowledge (star
#: trackers, after calibration) to about 1 µrad: these bounds are a thousand times tighter, so no
#: real prior is refused. Below them a prior is a typo or a "hold it fixed" hack (leave --look-scale
#: out instead), and its weight 1/sigma² breaks the solve (measured on a simulated strip: 1e-7 ppm
#: made the rank test call the weakly determined yaw "not determined, sigma 1e+150", 1e-300 ppm /
#: µrad overflowed to a numpy LinAlgError traceback; 1e-6 ppm still solved, a decade from it).
MIN_PRIOR_SIGMA = {"ppm": 1e-3, "urad": 1e-3}
_BEST_PRIOR = {
    "ppm": "the best look-angle calibrations are good to about 1 ppm",
    "urad": "the best attitude knowledge is about 1 µrad",
}


def flag_sigma_problem(value: float, unit: str) -> str | None:
    """:func:`~blockgraph.graphs.observations.sigma_problem` for a sigma flag of ``unit``
    (:data:`SIGMA_FLAG_UNITS`), with the bounds of :data:`MIN_PRIOR_SIGMA` for ppm and µrad."""
    from blockgraph.graphs.observations import sigma_problem

    if unit not in MIN_PRIOR_SIGMA:
        return sigma_problem(value, unit)
    low = MIN_PRIOR_SIGMA[unit]
    shown = "µrad" if unit == "urad" else unit
    if value < low:
        return (
            f"must be at least {low:g} {shown}, got {value:g}: {_BEST_PRIOR[unit]}, and a smaller prior "
            "weights its parameter so far above the observations that the adjustment cannot be solved "
            "in float64"
        )
    return None


def check_positive(args: Any, flags: Sequence[str], prefix: str = "") -> None:
    """Each of ``flags`` (``"--image-sigma"``, read as ``args.image_sigma``) a positive finite
    number when given, and a sigma flag (:data:`SIGMA_FLAG_UNITS`) no smaller than the smallest
    sigma of its unit; otherwise an :class:`~blockgraph.errors.InvalidInputError` naming the flag
    (before: ``--image-sigma 1e-300`` passed, then numpy's "Eigenvalues did not converge")."""
    import math

    from blockgraph.errors import InvalidInputError

    for flag in flags:
        v = getattr(args, flag[2:].replace("-", "_"), None)
        if v is None:
            continue
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidInputError(f"{prefix}{flag} must be a positive number, got {v!r}")
        unit = SIGMA_FLAG_UNITS.get(flag)
        why = None if unit is None else flag_sigma_problem(v, unit)
        if why is not None:
            raise InvalidInputError(f"{prefix}{flag} {why}")


def check_options(args: Any) -> None:
    """The numeric options of `adjust satellite` / `adjust pushbroom`, named by their flag, before
    any file is read (before: ``--image-sigma -1`` was accepted when obs.csv gives every sigma,
    and blamed on "obs.csv, line 2" when it does not)."""
    from blockgraph.errors import InvalidInputError

    check_positive(args, ("--image-sigma", "--gcp-sigma-xy", "--gcp-sigma-h", "--tukey-threshold", "--bias-prior-sigma",
                          "--position-prior-sigma", "--look-scale-prior-sigma", "--attitude-prior-sigma"))  # fmt: skip
    n = getattr(args, "max_iterations", None)
    if n is not None and n < 1:
        raise InvalidInputError(f"--max-iterations must be at least 1, got {n}")


def check_needed_options(args: Any, pairs: Sequence[tuple[str, str]]) -> None:
    """Refuse an option given without the one it applies to: for each ``(flag, needed)``
    (``("--position-prior-sigma", "--position")``, read as ``args.position_prior_sigma``), an
    :class:`~blockgraph.errors.InvalidInputError` "FLAG applies to NEEDED, which is not given"
    when ``flag`` is given (not None) and ``needed`` is not (None or False). Before: such options
    did nothing, without a word (``--position-prior-sigma`` without ``--position``)."""
    from blockgraph.errors import InvalidInputError

    def given(flag: str) -> bool:
        v = getattr(args, flag[2:].replace("-", "_"), None)
        return v is not None and v is not False

    for flag, needed in pairs:
        if given(flag) and not given(needed):
            raise InvalidInputError(
                f"{flag} applies to {needed}, which is not given: add {needed}, or leave {flag} out"
            )


def add_output_arguments(p: Any) -> None:
    """``--no-plots``, ``--quiet`` and ``--out``."""
    p.add_argument("--no-plots", action="store_true", help="skip both plots, residuals.png and residuals_hist.png (default: both drawn)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr (default: progress shown)")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder, written atomically (required)")  # fmt: skip


def progress_output(
    quiet: bool,
) -> tuple[Callable[[str], None], Callable[[int, float, float], None] | None]:
    """``say`` (a line on stderr unless ``quiet``) and the LM progress callback (None if quiet)."""

    def say(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    def progress(iteration: int, cost: float, lam: float) -> None:
        say(f"  iteration {iteration:3d}  cost {cost:.6g}  lambda {lam:.2g}")

    def stage(q: int, n: int, st: Any) -> None:
        # the solver announces each robust stage (before: "iteration 1" restarted unlabelled)
        loss = getattr(getattr(st, "loss", None), "value", str(st))
        thr = getattr(st, "threshold", None)
        what = (
            "none (least squares)"
            if loss == "none"
            else loss + (f" (threshold {thr:g})" if thr else "")
        )
        say(f"stage {q + 1}/{n}: {what}")

    progress.stage = stage  # type: ignore[attr-defined]
    return say, None if quiet else progress


def read_points_and_observations(
    points: Path, observations: Path, image_sigma_px: float
) -> tuple[GroundPoints, ImageObservations]:
    """points.csv and obs.csv (``image_sigma_px`` where obs.csv gives no sigma)."""
    from blockgraph.io.tables import read_observations_csv, read_points_csv

    pts = read_points_csv(points)
    return pts, read_observations_csv(observations, default_sigma_px=image_sigma_px)


def say_promoted(points: GroundPoints, gcp_ids: Sequence[str] | None) -> None:
    """A note on stderr naming the check points ``--gcps`` makes control (allowed: a GCP-subset
    experiment; before, silent)."""
    if not gcp_ids:
        return
    from blockgraph.graphs.observations import PointRole

    role = dict(zip(points.ids, points.roles, strict=True))
    made = [p for p in gcp_ids if role.get(p) is PointRole.CHECK]
    if made:
        listed = ", ".join(made[:5]) + (f" and {len(made) - 5} more" if len(made) > 5 else "")
        print(f"note: --gcps makes {len(made)} check point(s) of the points table control: {listed}", file=sys.stderr)  # fmt: skip


#: the iterations over which the iteration-limit warning measures how much the cost still fell
RECENT_ITERATIONS = 10


class CostFall(NamedTuple):
    """How much the cost of a solve stopped at its iteration limit still fell: from ``before`` to
    ``after`` over its last ``iterations`` iterations, or (``further``) over that many further
    iterations tried from its solution and not kept (the frame solve reports no cost per
    iteration)."""

    iterations: int
    before: float
    after: float
    further: bool = False

    @property
    def relative(self) -> float:
        """The fall relative to ``before`` (0.01: 1 %)."""
        return (self.before - self.after) / self.before if self.before > 0 else float("nan")


def unconverged_message(
    termination: str, iterations: int, advice: str, fall: CostFall | None = None
) -> str | None:
    """What :func:`warn_unconverged` says (without ``warning:``), or None when the solve did not
    stop at its iteration limit: for report.json ``warnings``. With ``fall``, how much the cost
    still fell over the last iterations (relative), so that the user can judge how far from the
    optimum the solution may be (before: always "may be far from the optimum", also for the real
    Berlin block, whose cost still fell by 0.0013 % over its last 10 of 124 iterations and ended
    0.16 (9e-5) above the optimum)."""
    if termination != "max_iterations":
        return None
    head = f"the adjustment stopped at its iteration limit after {iterations} iterations without converging"
    if fall is None or not (np.isfinite(fall.relative) and fall.iterations > 0):
        return (f"{head}: its solution and the figures reported for it may be far from the optimum; {advice}")  # fmt: skip
    r = fall.relative
    how = f"by {100.0 * r:.2g} %" if r > 0 else "no further"
    span = (
        f"{fall.iterations} further iteration{'s' * (fall.iterations != 1)} from its solution (tried, not kept) "
        f"lower the cost {how}"
        if fall.further
        else f"over its last {fall.iterations} iteration{'s' * (fall.iterations != 1)} the cost still fell {how}"
    )
    return (f"{head}; {span} ({fall.before:.7g} -> {fall.after:.7g}): the smaller that fall, the closer "
            "the solution and the figures reported for it probably are to the optimum's (a large one: they "
            f"may be far from it); {advice}")  # fmt: skip


def warn_unconverged(
    termination: str, iterations: int, advice: str, fall: CostFall | None = None
) -> None:
    """A warning on stderr when a solve stopped at its iteration limit (``termination``
    ``"max_iterations"``): its solution, and every figure printed after it, may be far from the
    optimum (before: only the summary's first word said so, and the exit status was 0); with
    ``fall``, how much the cost still fell (:func:`unconverged_message`)."""
    msg = unconverged_message(termination, iterations, advice, fall)
    if msg is not None:
        print(f"warning: {msg}", file=sys.stderr)


class CostTrace:
    """An LM progress callback (``callback(iteration, cost, lambda)``, with the ``stage`` hook of
    the CLI's) that records the cost after each iteration of the current robust stage and passes
    everything on to ``inner`` (the progress output, or None when quiet): :meth:`fall` is the
    :class:`CostFall` of a solve stopped at its iteration limit."""

    def __init__(self, inner: Callable[[int, float, float], None] | None) -> None:
        self.inner = inner
        self.costs: list[float] = []

    def __call__(self, iteration: int, cost: float, lam: float) -> None:
        self.costs.append(float(cost))
        if self.inner is not None:
            self.inner(iteration, cost, lam)

    def stage(self, q: int, n: int, st: Any) -> None:
        self.costs = []  # a new stage: its own costs
        announce = getattr(self.inner, "stage", None)
        if callable(announce):
            announce(q, n, st)

    def fall(self, sol: BlockSolution, n: int = RECENT_ITERATIONS) -> CostFall | None:
        """The fall of the cost over the last ``n`` iterations of ``sol``'s last stage, or None
        when the trace is not that stage's (its last cost is not ``sol.final_cost``)."""
        stages = getattr(sol, "stages", ())
        if not stages or not self.costs:
            return None
        trace = [float(stages[-1].initial_cost), *self.costs]
        if not np.isclose(trace[-1], sol.final_cost, rtol=1e-9, atol=0.0):
            return None
        k = min(n, len(trace) - 1)
        return CostFall(k, trace[-1 - k], trace[-1])


def print_summary(
    sol: BlockSolution,
    checkpoints: AccuracySummary,
    initial_checkpoints: AccuracySummary,
    gcps: AccuracySummary,
    *,
    details: Sequence[str],
    outliers_note: str,
    out: Path,
    t0: float,
    solve_s: float | None,
    gcps_rejected: Sequence[str] | None = None,
    trace: CostTrace | None = None,
) -> None:
    """Termination, ``details`` (e.g. the estimates), check point and GCP accuracy (with how many
    GCPs, ``gcps_rejected``, the robust loss took no control from, when given), outliers
    (followed by ``outliers_note``) and where the outputs went, on stdout; a solve stopped at its
    iteration limit warned about on stderr, with how much the cost still fell by ``trace`` (the
    solve's callback) when given."""
    from blockgraph.solvers.lm import Termination

    ended = Termination(sol.termination.value).phrase  # the words, not report.json's value
    print(f"{ended} after {sol.iterations} iterations; cost {sol.initial_cost:.6g} -> {sol.final_cost:.6g}")  # fmt: skip
    warn_unconverged(sol.termination.value, sol.iterations,
                     "raise --max-iterations (per robust stage), or check the GCPs, the bias model and the outliers",
                     None if trace is None else trace.fall(sol))  # fmt: skip
    for line in details:
        print(line)
    c, g = checkpoints, gcps
    if c.count:
        b = initial_checkpoints
        # one image cannot intersect: plane at the surveyed height, no height (null in report.json)
        ground = f"; plane {c.rmse_plane_m:.3f} m" if np.isfinite(c.rmse_plane_m) else ""
        # no height: one ray per check point, or rays too nearly parallel to intersect (images
        # of one pass looking the same way, a pan + multispectral pair of one acquisition;
        # before, that case was also said to be "seen by one image")
        why = ("the check points are seen by one image" if c.n_observations <= c.count else
               "their rays are too nearly parallel to intersect in height (e.g. images of one pass, "
               "or pan + multispectral of one acquisition)")  # fmt: skip
        ground += (
            f", height {c.rmse_h_m:.3f} m" if np.isfinite(c.rmse_h_m) else f" (no height: {why})"
        )
        print(
            f"check points ({c.count}): {b.rmse_px:.3f} px before, {c.rmse_px:.3f} px after{ground}"
        )
    if g.count:
        plane = f", plane {g.rmse_plane_m:.3f} m" if np.isfinite(g.rmse_plane_m) else ""
        rej = ""
        if gcps_rejected is not None:
            ids = list(gcps_rejected)
            rej = f"; {len(ids)} rejected by the robust loss" + (
                f" ({', '.join(ids[:5])}{', ...' if len(ids) > 5 else ''}; see the warnings)" if ids else ""
            )  # fmt: skip
        print(f"GCPs ({g.count}): {g.rmse_px:.3f} px{plane}{rej}")
    n_out = int(sol.outliers.sum() + sol.gcp_outliers.sum())
    stages = getattr(sol, "stages", ())
    last = getattr(stages[-1], "loss", None) if stages else None
    # Huber flags residuals beyond Tukey's 4.685 sigma but keeps them, down-weighted (review: "33
    # outliers" read as 33 rejected GCP marks, though Huber rejects nothing)
    kept = " (beyond 4.685 sigma; Huber down-weights them, it rejects nothing)" if getattr(last, "value", "") == "huber" and n_out else ""  # fmt: skip
    print(f"outliers: {n_out}{kept}{outliers_note}")
    print(f"wrote {out} in {time.perf_counter() - t0:.2f} s (solve {solve_s:.2f} s)")

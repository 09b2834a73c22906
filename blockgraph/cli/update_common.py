"""Helpers shared by ``blockgraph update``'s satellite and UAV paths (:mod:`blockgraph.cli.update`,
:mod:`blockgraph.cli.update_frame`): the session's recorded options, the report archive, console
lines."""

from __future__ import annotations

import json
import logging
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np


def _m(v: Any) -> str:
    """A length in m for the console, ``n/a`` where the report has none (null: e.g. no heights
    from a single-image block)."""
    return f"{float(v):.3f} m" if isinstance(v, (int, float)) and np.isfinite(v) else "n/a"


def _s(v: Any) -> str:
    return f"{float(v):.3f} s" if isinstance(v, (int, float)) and np.isfinite(v) else "n/a"


def require_report(out_dir: str | Path) -> None:
    """Refuse a session folder (``adjust satellite|frame --out DIR``) without its report.json: an
    update takes the options its session was run with from it (the image sigma of observations
    without one, the geoid undulation of the survey heights) and its update count (review: with
    it deleted, the update ran with no word and weighted the new marks at 1 px). A folder that
    holds no session, or a bare API session, is left to the caller, which names what it needs."""
    d = Path(out_dir)
    rep = d / "report.json"
    if rep.exists():
        return
    from blockgraph.errors import InvalidInputError
    from blockgraph.solvers.frame_session import FRAME_SESSION_FILE
    from blockgraph.solvers.incremental import SESSION_FILE

    if (d / FRAME_SESSION_FILE).is_file():
        kind = "frame"
    elif (d / SESSION_FILE).is_file():
        from blockgraph.solvers.incremental import open_session

        ctx = open_session(d)[1]
        if not all(k in ctx for k in ("block", "satellite_options", "info")):
            return  # a bare AdjustmentSession: `blockgraph update` refuses it, saying so
        kind = "satellite"
    else:
        return
    hist = sorted((int(m.group(1)), f) for f in (d / "history").glob("report_*.json")
                  if (m := re.fullmatch(r"report_(\d+)\.json", f.name)))  # fmt: skip
    restore = (f"restore it (e.g. copy {hist[-1][1]} back: the report before the last update, with the "
               "session's options)" if hist else "restore it")  # fmt: skip
    raise InvalidInputError(
        f"{rep}: missing: an update takes the options its session was run with from it (the image "
        "sigma of new observations without sigma_px, the geoid undulation of the survey heights, "
        f"the update count) and replaces it; {restore}, or re-run `blockgraph adjust {kind} ... "
        f"--out {d}`"
    )


def _previous_report(out_dir: str | Path) -> dict[str, Any]:
    """The report.json in ``out_dir`` (the one an update replaces), ``{}`` if it cannot be read;
    a session folder without one is refused (:func:`require_report`)."""
    require_report(out_dir)
    try:
        rep = json.loads((Path(out_dir) / "report.json").read_text())
    except (OSError, ValueError):
        return {}
    return rep if isinstance(rep, dict) else {}


def _unchanged(previous: dict[str, Any], **update: Any) -> dict[str, Any]:
    """What an update whose every row equals the session's returns: the previous report, its
    ``update`` saying so (nothing is solved, archived or rewritten)."""
    info = {"summary": "nothing to update (every row equals the session's)", "unchanged": True,
            "steps": [], **update}  # fmt: skip
    return {**previous, "update": info}


def session_options(out_dir: str | Path) -> dict[str, Any]:
    """``options`` of the report.json in ``out_dir`` (what the session was run with: among them
    ``image_sigma_px``, the image sigma its observations without one were given); ``{}`` if none.
    A session folder without report.json is refused (:func:`require_report`)."""
    opts = _previous_report(out_dir).get("options")
    return dict(opts) if isinstance(opts, dict) else {}


def _positive(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and np.isfinite(v) and v > 0 else None


def _image_sigma(out_dir: str | Path, given: float | None) -> float:
    """The image sigma of new observations without one: ``given`` (``--image-sigma``), else the
    session's (its report.json ``options.image_sigma_px``), else 1 px with a warning. A session
    folder without report.json is refused even when ``given`` (the update needs it besides)."""
    require_report(out_dir)
    if given is not None:
        return float(given)
    v = _positive(session_options(out_dir).get("image_sigma_px"))
    if v is None:
        print(f"warning: {out_dir}/report.json records no image sigma (options.image_sigma_px); new "
              "observations without sigma_px get 1 px (give --image-sigma)", file=sys.stderr)  # fmt: skip
        return 1.0
    return v


#: what the advice of a batch re-solve that replaced an update and stopped at its limit says
FALLBACK_UNCONVERGED_ADVICE = ("(the batch re-solve that replaced the update) re-run `blockgraph adjust` on the grown "
                               "tables with a larger --max-iterations, or look at the datum and the outliers")  # fmt: skip


@contextmanager
def cli_reports(logger_name: str, *tags: str) -> Iterator[None]:
    """While it runs: the log records of ``logger_name`` carrying any of the attributes
    ``tags`` (e.g. :data:`~blockgraph.solvers.session_report.UNCONVERGED_NOTICE`) are dropped,
    for the command prints that warning itself (else the API's log line, then the same again
    as ``warning:``)."""
    log = logging.getLogger(logger_name)

    def keep(record: logging.LogRecord) -> bool:
        return not any(getattr(record, t, False) for t in tags)

    log.addFilter(keep)
    try:
        yield
    finally:
        log.removeFilter(keep)


def unconverged_warnings(update: dict[str, Any], out_dir: Path) -> list[str]:
    """The warnings (without ``warning:``) for every step of an update (``update``: report.json's
    ``update`` section) that ended at its budget, and for a batch re-solve that replaced the
    update and stopped at its iteration limit: on the console (:func:`_warn_unconverged`) and in
    report.json ``warnings``."""
    from blockgraph.cli.block_run import unconverged_message

    out: list[str] = []
    for st in update.get("steps") or []:
        if not st["converged"] and not st.get("fallback"):  # (a replaced step: the batch's below)
            out.append(f"{st['kind']} ended after {st['iterations']} iterations without converging "
                       f"(last step {st['max_step_px']:.2g} px, {st['max_step_m']:.2g} m); the saved estimate is "
                       f"that of its last iteration. A larger budget: `blockgraph update {out_dir} --max-iterations N "
                       "...` next time; the batch optimum: `blockgraph adjust` on the grown block")  # fmt: skip
    fb = update.get("fallback")
    if isinstance(fb, dict) and isinstance(fb.get("iterations"), int):
        w = unconverged_message(
            str(fb.get("termination")), fb["iterations"], FALLBACK_UNCONVERGED_ADVICE
        )
        if w is not None:
            out.append(w)
    return out


def _warn_unconverged(report: dict[str, Any], out_dir: Path) -> None:
    """A warning on stderr for every step of the update that ended at its budget, and for a batch
    re-solve that replaced the update and stopped at its iteration limit."""
    for w in unconverged_warnings(report["update"], out_dir):
        print(f"warning: {w}", file=sys.stderr)


#: a new mark equal to one the session holds (same image and point) within this (px) is the
#: same observation, satellite and UAV (a table written again with 3 decimals repeats its marks)
SAME_MARK_PX = 1e-3

#: an update whose tie-point RMSE grew by more than this fraction over the session's ...
WORSE_TIE_RMSE = 0.10
#: ... or whose outliers are this many times the session's (and at least WORSE_OUTLIERS_MIN more)
WORSE_OUTLIER_FACTOR = 2.0
WORSE_OUTLIERS_MIN = 10


def worse_than_session(previous: dict[str, Any], report: dict[str, Any]) -> str | None:
    """A warning when the updated solution ``report`` is clearly worse than the session's
    (``previous``: the report it replaces): tie-point RMSE up by more than
    :data:`WORSE_TIE_RMSE`, outliers multiplied (:data:`WORSE_OUTLIER_FACTOR`,
    :data:`WORSE_OUTLIERS_MIN`), with the solve's termination when it stopped unconverged; None
    otherwise or when the previous report lacks the figures. Measured on the real COPR kite block
    (GCP-only, nearly collinear GCPs): its update with gcp04 fell back to a batch re-solve that
    stopped at 208 iterations, tie RMSE 0.573 -> 0.671 px, outliers 27 -> 361, and said nothing."""

    def tie(r: dict[str, Any]) -> float | None:
        v = (r.get("tie_points") or {}).get("rmse_px")
        return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None

    def n_out(r: dict[str, Any]) -> int | None:
        o = r.get("outliers")
        return len(o) if isinstance(o, list) else None

    t0, t1, o0, o1 = tie(previous), tie(report), n_out(previous), n_out(report)
    worse = []
    if t0 is not None and t1 is not None and t1 > (1.0 + WORSE_TIE_RMSE) * t0:
        worse.append(f"tie-point RMSE {t0:.3f} -> {t1:.3f} px (+{100.0 * (t1 / t0 - 1.0):.0f} %)")
    if (
        o0 is not None
        and o1 is not None
        and o1 >= WORSE_OUTLIER_FACTOR * o0
        and o1 - o0 >= WORSE_OUTLIERS_MIN
    ):
        worse.append(f"outliers {o0} -> {o1}" + (f" (x{o1 / o0:.3g})" if o0 else ""))
    if not worse:
        return None
    fb = (report.get("update") or {}).get("fallback")
    ended = ""
    if report.get("termination") == "max_iterations":
        by = "the batch re-solve that replaced the update" if isinstance(fb, dict) else "the update"
        ended = f", and {by} stopped at its iteration limit ({report.get('iterations')} iterations)"
    return (f"the updated solution is clearly worse than the session's: {', '.join(worse)}{ended}. The "
            "session's report is kept in history/; check the new GCPs' coordinates and marks, or re-run "
            "`blockgraph adjust` on the grown tables (with a larger --max-iterations)")  # fmt: skip


def _steps_summary(reports: list[Any], *, bias_blocks: bool = False) -> str:
    """One line per update step for report.json's ``update.summary`` ("" for none)."""
    return "; ".join(
        f"{r.kind}: {r.touched_points} points, "
        + (f"{r.touched_blocks} bias blocks, " if bias_blocks else "")
        + f"{r.iterations} iterations, {'converged' if r.converged else 'NOT converged'}"
        for r in reports
    )


def _archive_report(out: Path) -> Path:
    """Copy ``out/report.json`` to ``out/history/report_NNN.json`` (the next number; not again when
    the newest one holds the same report: an update that failed after archiving, then re-run);
    returns the path of ``out/report.json``, which the update's outputs then replace atomically.
    A copy, not a move: an update whose outputs fail to write leaves the folder with its report
    (review: the move left it without one, and the next update without the session's options)."""
    hist = out / "history"
    old_report = out / "report.json"
    if old_report.is_file():
        hist.mkdir(exist_ok=True)
        # after the highest number there (not the count: a deleted report must not make the
        # next one overwrite a kept one)
        nums = [int(m.group(1)) for f in hist.glob("report_*.json") if (m := re.fullmatch(r"report_(\d+)\.json", f.name))]  # fmt: skip
        data = old_report.read_bytes()
        last = hist / f"report_{max(nums):03d}.json" if nums else None
        if last is None or not last.is_file() or last.read_bytes() != data:
            tmp = hist / f".report_{max(nums, default=0) + 1:03d}.json.tmp"
            tmp.write_bytes(data)
            os.replace(tmp, hist / f"report_{max(nums, default=0) + 1:03d}.json")
    return old_report


def _next_update_count(previous: dict[str, Any]) -> int:
    """report.json ``update.n_updates`` for the update about to be written: the previous report's
    count (0 after `adjust`) plus this one — cumulative over the folder's updates, whichever
    path (incremental or a batch fallback, which writes a fresh session) each took."""
    upd = previous.get("update")
    prev = upd.get("n_updates", 0) if isinstance(upd, dict) else 0
    return (int(prev) if isinstance(prev, int) and prev >= 0 else 0) + 1


def _print_update(report: dict[str, Any], out_dir: Path, *, checks: str | None, prior_rejected: Any,
                  hint: str, fallback_s: Any) -> int:  # fmt: skip
    """The console report of an update, both paths: its summary (or that nothing changed), the
    unconverged steps, ``checks`` (the check-point line), the GCPs against their survey, the
    outliers — naming new or corrected GCPs whose survey the robust loss rejected
    (``prior_rejected(outlier)``: the path's mark of a prior outlier; ``hint``: what to check) —
    and the time (``fallback_s``: the batch re-solve that replaced it, if one did)."""
    u = report["update"]
    if u.get("unchanged"):
        print(f"update: {u['summary']}; {out_dir} unchanged")
        return 0
    t = report["timing"]
    print(f"update: {u['summary']}")
    _warn_unconverged(report, out_dir)
    if u.get("worse_than_session"):
        print(f"warning: {u['worse_than_session']}", file=sys.stderr)
    if checks:
        print(checks)
    g = report.get("gcps") or {}
    if g.get("count"):
        ids = g.get("rejected")
        rej = (
            f"; {len(ids)} rejected by the robust loss"
            + (f" ({', '.join(map(str, ids[:5]))}{', ...' if len(ids) > 5 else ''}; see the warnings)" if ids else "")
            if isinstance(ids, list) else ""
        )  # fmt: skip
        print(f"GCPs ({g['count']}): {g['rmse_px']:.3f} px, plane {_m(g.get('rmse_plane_m'))}, "
              f"height {_m(g.get('rmse_h_m'))} (against their survey){rej}")  # fmt: skip
    outl = report.get("outliers") or []
    changed = set(u.get("new_gcps", [])) | set(u.get("corrected_gcps", []))
    rejected = sorted({o["point"] for o in outl if prior_rejected(o) and o.get("point") in changed})
    print(f"outliers: {len(outl)}" + (f"; the robust loss rejected the survey of the new GCP(s) {', '.join(rejected)}: "
          f"check their {hint}" if rejected else ""))  # fmt: skip
    took = f"replaced by a batch re-solve ({_s(fallback_s)})" if isinstance(fallback_s, (int, float)) else f"update {t['update_s']:.3f} s"  # fmt: skip
    print(f"{took} (batch solve was {_s(t.get('solve_s'))}); wrote {out_dir}")
    return 0

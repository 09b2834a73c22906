"""Shared helpers of the benchmark scripts (not a benchmark): where results go, where the shared
real data lives, the thread-limit note every ``--help`` carries, the machine block every result
records, refused/under-constrained cells."""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import sys
from pathlib import Path
from typing import Any

#: the committed results folder (absolute: independent of the working directory)
RESULTS = Path(__file__).resolve().parent / "results"
REPO_ROOT = Path(__file__).resolve().parents[1]

#: one line for the --help epilog of every script that limits the BLAS threads
THREAD_NOTE = (
    "Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set (single-threaded BLAS)."
)
THREAD_NOTE_OPENBLAS = "Sets OPENBLAS_NUM_THREADS=1 unless already set (single-threaded BLAS)."


#: distributions a package name of :func:`machine` is looked up under (the first installed one)
_DISTRIBUTIONS = {
    "opencv": ("opencv-python", "opencv-python-headless", "opencv-contrib-python",
               "opencv-contrib-python-headless"),
}  # fmt: skip


def package_version(name: str) -> str | None:
    """The installed version of package ``name`` (``"opencv"``: any OpenCV wheel), None if absent."""
    for dist in _DISTRIBUTIONS.get(name, (name,)):
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def machine(*packages: str) -> dict[str, Any]:
    """The machine block every benchmark's JSON records under ``"machine"`` (call it when the run
    starts: the load average is the start's): platform string, processor, cores, Python, numpy and
    gtsam versions plus those of ``packages`` (e.g. ``"pycolmap"``, ``"scipy"``; None when not
    installed), the BLAS thread variables and the 1/5/15-min load average."""
    versions = {p: package_version(p) for p in ("numpy", "gtsam", *packages)}
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        **versions,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "load_avg_1_5_15_start": [round(x, 2) for x in os.getloadavg()],
    }


def machine_line(m: dict[str, Any]) -> str:
    """One line saying what :func:`machine` recorded (for the console and the md files)."""
    fixed = ("platform", "processor", "cores", "python", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
             "load_avg_1_5_15_start")  # fmt: skip
    versions = ", ".join(f"{k} {v or 'not installed'}" for k, v in m.items() if k not in fixed)
    load = m.get("load_avg_1_5_15_start") or []
    return (f"machine: {m['platform']}, {m['cores']} cores; Python {m['python']}, {versions}; "
            f"load average {' / '.join(f'{x:.2f}' for x in load)} at the start")  # fmt: skip


def record_machine(*packages: str) -> dict[str, Any]:
    """:func:`machine` of ``packages``, printed as :func:`machine_line` (stdout): what a benchmark
    calls first in its ``main``."""
    m = machine(*packages)
    print(machine_line(m), flush=True)
    return m


def shared_data_path() -> Path:
    """``$BLOCKGRAPH_SHARED_DATA``, else ``../shared/data`` next to the repository (as
    tests/conftest.py)."""
    env = os.environ.get("BLOCKGRAPH_SHARED_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


def add_data_arg(ap: argparse.ArgumentParser) -> None:
    """``--data DIR``: the shared data folder (None: :func:`shared_data_path`)."""
    ap.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"shared data folder (default: $BLOCKGRAPH_SHARED_DATA or {shared_data_path()})",
    )


def add_out_arg(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--out",
        type=Path,
        default=RESULTS,
        metavar="DIR",
        help=f"folder for the results (default: {RESULTS}); non-default runs get a distinct name",
    )


def out_dir(path: Path) -> Path:
    """``path`` created if needed, saying so in one line when it did not exist."""
    if not path.is_dir():
        if path.exists():
            print(f"error: --out {path} is not a folder", file=sys.stderr)
            raise SystemExit(2)
        path.mkdir(parents=True)
        print(f"created output folder {path}", file=sys.stderr)
    return path


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


#: why a cell was not solved (a row's ``cause``): the robust loss rejected the GCP marks (an
#: ``UnderconstrainedError`` for the redundancy left, or a ``ConvergenceError`` for the implausible
#: solution: either way clean marks the model cannot fit), the GCP geometry leaves parameters free
#: or undetermined (``UnderconstrainedError``), another implausible solution (``ConvergenceError``)
CAUSE_ROBUST, CAUSE_GEOMETRY, CAUSE_IMPLAUSIBLE = "robust rejection", "geometry", "implausible"
#: the table text of a cell none of whose runs solved, per cause
CAUSE_TEXT = {
    CAUSE_ROBUST: "rejected (robust loss)",
    CAUSE_GEOMETRY: "under-constrained",
    CAUSE_IMPLAUSIBLE: "refused (implausible)",
}
#: the same in the ``[k/n ...]`` list of a cell some of whose runs solved
CAUSE_SHORT = {**CAUSE_TEXT, CAUSE_IMPLAUSIBLE: "refused"}
#: the legend of those texts, for the md files
CAUSE_LEGEND = (
    "under-constrained = the GCP geometry leaves parameters free or undetermined "
    "(UnderconstrainedError); rejected (robust loss) = the robust loss rejected the GCP marks "
    "(clean here: the model cannot fit them) and the library refused the rest (UnderconstrainedError "
    "for the redundancy left, ConvergenceError for an implausible solution); refused (implausible) "
    "= another implausible solution (ConvergenceError)"
)


def refusal_cause(row: dict) -> str | None:
    """The :data:`CAUSE_TEXT` key of a refused row (``underconstrained`` or ``refused``: the
    message; ``cause`` when recorded), None for a solved row."""
    if "cause" in row:
        return str(row["cause"])
    msg = row.get("underconstrained", row.get("refused"))
    if msg is None:
        return None
    if "loss rejected" in msg:
        return CAUSE_ROBUST
    return CAUSE_GEOMETRY if "underconstrained" in row else CAUSE_IMPLAUSIBLE


def refusal_fields(exc: Exception) -> dict:
    """A row's fields for a refused run: ``underconstrained`` (an ``UnderconstrainedError``,
    200 characters) or ``refused`` (otherwise, 300 characters) with the message, and ``cause``."""
    from blockgraph.errors import UnderconstrainedError

    msg = str(exc)
    if isinstance(exc, UnderconstrainedError):
        row, other = {"underconstrained": msg[:200]}, CAUSE_GEOMETRY
    else:
        row, other = {"refused": msg[:300]}, CAUSE_IMPLAUSIBLE
    row["cause"] = CAUSE_ROBUST if "loss rejected" in msg else other
    return row


def refusal_cell(rows: list[dict]) -> tuple[dict, str]:
    """Summary of the runs of one table cell (over seeds): the mean of the solved runs, the count
    of unsolved runs per cause (:func:`refusal_cause`; ``n_refused`` counts ``ConvergenceError``
    rows, ``n_underconstrained`` ``UnderconstrainedError`` rows, whatever their cause), and the
    text of the cell: ``"m (t)"`` when every run solved, the cause's :data:`CAUSE_TEXT` when none
    did, ``"m (t) [k/n <cause>]"`` (:data:`CAUSE_SHORT`) otherwise (the mean over the solved runs only)."""
    ok = [r for r in rows if "check_rmse_px" in r]
    causes = [c for c in (refusal_cause(r) for r in rows) if c is not None]
    by_cause = {c: causes.count(c) for c in CAUSE_TEXT if c in causes}
    summary: dict = {
        "check_rmse_px": sum(r["check_rmse_px"] for r in ok) / len(ok) if ok else None,
        "truth_error_px": sum(r["truth_error_px"] for r in ok) / len(ok) if ok else None,
        "n_runs": len(rows),
        "n_solved": len(ok),
        "n_refused": sum("refused" in r for r in rows),
        "n_underconstrained": sum("underconstrained" in r for r in rows),
        "unsolved_by_cause": by_cause,
    }
    if not ok:
        text = " / ".join(
            CAUSE_TEXT[c] + (f" ({k})" if len(by_cause) > 1 else "") for c, k in by_cause.items()
        )
        return summary, text
    text = f"{summary['check_rmse_px']:.2f} ({summary['truth_error_px']:.2f})"
    if len(ok) < len(rows):
        text += (
            " [" + ", ".join(f"{k}/{len(rows)} {CAUSE_SHORT[c]}" for c, k in by_cause.items()) + "]"
        )
    return summary, text


def refused_notes(rows: list[dict]) -> str:
    """The markdown list of the runs the robust loss or the plausibility check refused (rows whose
    :func:`refusal_cause` is not geometry), one line per table cell (``gcps``, ``method``) with its
    seeds and the first 160 characters of the reason; "" if none."""
    refused = [r for r in rows if refusal_cause(r) not in (None, CAUSE_GEOMETRY)]
    notes = ""
    for g, m in dict.fromkeys((r["gcps"], r["method"]) for r in refused):
        rs = [r for r in refused if (r["gcps"], r["method"]) == (g, m)]
        why = rs[0].get("refused", rs[0].get("underconstrained", ""))
        notes += f"\n- {m}, {g} (seed {', '.join(str(r['seed']) for r in rs)}): {why[:160]}…"
    return f"\nRefused runs:{notes}\n" if refused else ""

"""Shared helpers of the benchmark scripts (not a benchmark): where results go, where the shared
real data lives, the thread-limit note every ``--help`` carries, refused/under-constrained cells."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

#: the committed results folder (absolute: independent of the working directory)
RESULTS = Path(__file__).resolve().parent / "results"
REPO_ROOT = Path(__file__).resolve().parents[1]

#: one line for the --help epilog of every script that limits the BLAS threads
THREAD_NOTE = (
    "Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set (single-threaded BLAS)."
)
THREAD_NOTE_OPENBLAS = "Sets OPENBLAS_NUM_THREADS=1 unless already set (single-threaded BLAS)."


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


def refusal_cell(rows: list[dict]) -> tuple[dict, str]:
    """Summary of the runs of one table cell (over seeds): the mean of the solved runs, the count of
    refused (``ConvergenceError``: implausible solution) and under-constrained runs, and the text of
    the cell: ``"m (t)"`` when every run solved, ``"under-constrained"`` / ``"refused"`` when none
    did, ``"m (t) [k/n refused]"`` otherwise (the mean over the solved runs only)."""
    ok = [r for r in rows if "check_rmse_px" in r]
    n_ref = sum("refused" in r for r in rows)
    n_und = sum("underconstrained" in r for r in rows)
    summary: dict = {
        "check_rmse_px": sum(r["check_rmse_px"] for r in ok) / len(ok) if ok else None,
        "truth_error_px": sum(r["truth_error_px"] for r in ok) / len(ok) if ok else None,
        "n_runs": len(rows),
        "n_solved": len(ok),
        "n_refused": n_ref,
        "n_underconstrained": n_und,
    }
    if not ok:
        text = "refused (implausible)" if n_ref and not n_und else "under-constrained"
        if n_ref and n_und:
            text = f"under-constrained ({n_und}) / refused ({n_ref})"
        return summary, text
    text = f"{summary['check_rmse_px']:.2f} ({summary['truth_error_px']:.2f})"
    if len(ok) < len(rows):
        parts = []
        if n_ref:
            parts.append(f"{n_ref}/{len(rows)} refused")
        if n_und:
            parts.append(f"{n_und}/{len(rows)} under-constrained")
        text += " [" + ", ".join(parts) + "]"
    return summary, text


def refused_notes(rows: list[dict]) -> str:
    """The markdown list of refused runs (rows with a ``refused`` reason), one line per table cell
    (``gcps``, ``method``) with its seeds and the first 160 characters of the reason; "" if none."""
    refused = [r for r in rows if "refused" in r]
    notes = ""
    for g, m in dict.fromkeys((r["gcps"], r["method"]) for r in refused):
        rs = [r for r in refused if (r["gcps"], r["method"]) == (g, m)]
        notes += f"\n- {m}, {g} (seed {', '.join(str(r['seed']) for r in rs)}): {rs[0]['refused'][:160]}…"
    return f"\nRefused runs:{notes}\n" if refused else ""

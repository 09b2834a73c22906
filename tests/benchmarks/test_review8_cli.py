"""Benchmark scripts' command lines (review 8): refused cells, bad options and missing data end in
one-line errors (exit 2), not tracebacks; non-default runs do not replace the committed results."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.bench_modules import BENCH, load_benchmark


def test_refusal_cell_counts_refused_and_underconstrained() -> None:
    util = load_benchmark("_util")
    ok = {"check_rmse_px": 1.0, "truth_error_px": 0.5}
    summary, text = util.refusal_cell([ok, dict(ok, check_rmse_px=3.0), {"refused": "why"}])
    assert summary["n_solved"] == 2 and summary["n_refused"] == 1
    assert summary["check_rmse_px"] == pytest.approx(2.0)
    assert text == "2.00 (0.50) [1/3 refused]"
    assert util.refusal_cell([{"refused": "x"}] * 3)[1] == "refused (implausible)"
    assert util.refusal_cell([{"underconstrained": "x"}])[1] == "under-constrained"
    assert util.refusal_cell([ok])[1] == "1.00 (0.50)"


def test_uav_bal_notes() -> None:
    bal = load_benchmark("uav_bal")

    def row(r0: float, r1: float, it: int) -> dict:
        return {"initial": {"rms_px": r0}, "final": {"rms_px": r1}, "iterations": it}

    assert bal.note(row(1.304, 1.304, 1)) == "no progress"
    assert bal.note(row(7.3, 13.8, 2)) == "worse than start"
    assert bal.note(row(7.3, 0.96, 100)) == "iteration cap"
    assert bal.note(row(7.3, 0.96, 20)) == ""


def _run(script: str, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=120,
    )


@pytest.mark.parametrize("script", ["rpc_throughput.py", "uav_bal.py", "pushbroom_realdata.py"])
def test_missing_shared_data_is_a_one_line_error(script: str, tmp_path: Path) -> None:
    p = _run(script, env={"BLOCKGRAPH_SHARED_DATA": str(tmp_path / "nonexistent")})
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "not found" in p.stderr and "nonexistent" in p.stderr


def test_non_positive_sizes_are_argparse_errors() -> None:
    for script, args in (("pushbroom_speed.py", ["--ties", "0"]), ("solver_scaling.py", ["--sizes", "0"]),
                         ("pushbroom_strip_scenes.py", ["--seeds", "0"])):  # fmt: skip
        p = _run(script, *args)
        assert p.returncode == 2 and "must be >= 1" in p.stderr and "Traceback" not in p.stderr


def test_default_outputs_are_absolute_results_paths() -> None:
    for name in ("uav_speed", "uav_bal", "uav_robust"):
        mod = load_benchmark(name)
        assert mod.RESULTS == BENCH / "results"
        assert (BENCH / "results" / f"{name}.json").is_file()
        assert not (BENCH / f"{name}.json").exists()

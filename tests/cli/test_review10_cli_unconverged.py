"""Review 10: the "stopped at its iteration limit" warning says how much the cost still fell over
the last iterations (relative), so that the user can judge how far from the optimum the solution
may be, and advises --max-iterations. Before: always "may be far from the optimum", also for the
real Berlin block, whose default run stops after 124 iterations at cost 1763.15 while
``--max-iterations 1000`` converges at 1762.99 (9e-5 lower). The solver defaults are unchanged."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from blockgraph.cli.block_run import RECENT_ITERATIONS, CostFall, CostTrace, unconverged_message
from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files

HEAD = "the adjustment stopped at its iteration limit after 124 iterations without converging"


def test_the_message_says_how_much_the_cost_still_fell() -> None:
    msg = unconverged_message("max_iterations", 124, "raise --max-iterations", CostFall(10, 1763.1747, 1763.1513))  # fmt: skip
    assert msg is not None and msg.startswith(HEAD + "; over its last 10 iterations the cost still fell by 0.0013 % (1763.175 -> 1763.151): the smaller")  # fmt: skip
    assert msg.endswith("; raise --max-iterations")
    ahead = unconverged_message("max_iterations", 124, "x", CostFall(10, 1763.151, 1763.131, further=True))  # fmt: skip
    assert ahead is not None and "; 10 further iterations from its solution (tried, not kept) lower the cost by 0.0011 % (" in ahead  # fmt: skip
    big = unconverged_message("max_iterations", 3, "x", CostFall(1, 412.1, 206.05))
    assert big is not None and "fell by 50 %" in big and "may be far from it" in big


def test_without_a_fall_the_message_is_the_old_one_and_converged_is_silent() -> None:
    assert unconverged_message("max_iterations", 7, "advice") == (
        "the adjustment stopped at its iteration limit after 7 iterations without converging: its "
        "solution and the figures reported for it may be far from the optimum; advice"
    )
    assert unconverged_message("converged", 7, "advice", CostFall(1, 2.0, 1.0)) is None


def test_the_trace_keeps_the_last_stage_and_checks_it_is_the_solutions() -> None:
    seen: list[tuple[int, float]] = []
    t = CostTrace(lambda it, c, lam: seen.append((it, c)))
    t.stage(0, 2, None)
    for it, c in enumerate([50.0, 40.0], 1):
        t(it, c, 1e-3)
    t.stage(1, 2, None)  # the last stage: its own costs only
    costs = [30.0 - k for k in range(1, 13)]  # 29 .. 18
    for it, c in enumerate(costs, 1):
        t(it, c, 1e-3)
    sol = SimpleNamespace(stages=(SimpleNamespace(initial_cost=40.0), SimpleNamespace(initial_cost=30.0)), final_cost=18.0)  # fmt: skip
    assert t.fall(sol) == CostFall(RECENT_ITERATIONS, costs[-11], 18.0)
    assert len(seen) == 14  # passed on to the progress output
    short = CostTrace(None)
    short.stage(0, 1, None)
    short(1, 9.0, 1.0)
    assert short.fall(SimpleNamespace(stages=(SimpleNamespace(initial_cost=10.0),), final_cost=9.0)) == CostFall(1, 10.0, 9.0)  # fmt: skip
    assert short.fall(SimpleNamespace(stages=(SimpleNamespace(initial_cost=10.0),), final_cost=8.0)) is None  # fmt: skip


def test_satellite_run_at_its_limit_says_the_fall_of_its_last_iterations(tmp_path: Path, capsys) -> None:  # fmt: skip
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
    from blockgraph.simulation.writers import write_satellite_block

    spec = Zy3BlockSpec(scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=12, n_check=20, n_tie=300))  # fmt: skip
    d = write_satellite_block(simulate_zy3_block(spec, seed=3), tmp_path / "in")
    argv = ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(d / "points.csv"),
            "--observations", str(d / "obs.csv"), "--max-iterations", "2", "--no-plots", "--quiet",
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: the adjustment stopped at its iteration limit after 6 iterations without converging; over its last 2 iterations the cost still fell by " in err, err  # fmt: skip
    assert "raise --max-iterations (per robust stage)" in err


def test_frame_run_at_its_limit_says_the_fall_of_further_iterations(tmp_path: Path, capsys) -> None:  # fmt: skip
    _, d = uav_block_files(tmp_path / "in")
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"), "--gcps", str(d / "gcp_list.txt"),
            "--max-iterations", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    err = " ".join(capsys.readouterr().err.split())
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    (w,) = [w for w in rep["warnings"] if "iteration limit" in w]
    assert f"warning: {w}" in err  # the console says what report.json records, once
    assert err.count("stopped at its iteration limit") == 1
    assert (
        "further iteration" in w and "from its solution (tried, not kept) lower the cost by" in w
    ), w
    assert "raise --max-iterations" in w


@pytest.mark.slow
def test_real_berlin_block_says_its_cost_barely_falls(shared_data: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    b = shared_data / "opensfm_berlin"
    argv = ["adjust", "frame", "--opensfm", str(b / "reconstruction_example.json"), "--tracks", str(b / "tracks_example.csv"),
            "--gps", "opensfm", "--no-plots", "--quiet", "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 0
    err = " ".join(capsys.readouterr().err.split())
    # measured: 124 iterations, 1763.151 -> 1763.131 over 10 further ones (the optimum: 1762.99)
    assert "stopped at its iteration limit after 124 iterations without converging; 10 further iterations from its solution (tried, not kept) lower the cost by 0.0011 % (1763.151 -> 1763.131)" in err, err  # fmt: skip
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["final_cost"] == pytest.approx(1763.1513, abs=1e-3)  # the solver's solution, kept
    assert rep["options"]["max_iterations"] == 100

"""Review 8: the console says how the solve ended in words ("converged (cost change below
tolerance) after 26 iterations"), not "termination cost after 26 iterations"; report.json keeps
the enum value (the contract)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.solvers.lm import Termination
from tests.satellite_files import one_scene_block_files


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("sim"))


def test_every_termination_has_a_phrase() -> None:
    for t in Termination:
        assert t.phrase and t.value not in ("", t.phrase)
        assert t.phrase.startswith("converged (") == t.converged
    assert Termination.COST_CONVERGED.phrase == "converged (cost change below tolerance)"


@pytest.mark.parametrize("extra", [(), ("--max-iterations", "1")])
def test_the_satellite_summary_says_how_the_solve_ended(sim_dir: Path, tmp_path: Path, capsys, extra: tuple) -> None:  # fmt: skip
    out = tmp_path / "out"
    args = ["adjust", "satellite", "--rpc", *map(str, sorted(sim_dir.glob("*_RPC.TXT"))),
            "--points", str(sim_dir / "points.csv"), "--observations", str(sim_dir / "obs.csv"),
            "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip
    assert main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    report = json.loads((out / "report.json").read_text())
    term = Termination(report["termination"])  # the contract: the enum's value
    assert first.startswith(f"{term.phrase} after {report['iterations']} iterations; cost ")
    assert not first.startswith("termination ")
    if extra:
        assert first.startswith("stopped at the iteration limit after")

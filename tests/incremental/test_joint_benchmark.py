"""benchmarks/joint_block.py: ``--out`` (the committed results are not overwritten by trial
runs) and the seed table."""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.bench_modules import BENCH, load_benchmark


def test_out_directory_and_seeds_are_passed(tmp_path, monkeypatch) -> None:
    jbm = load_benchmark("joint_block")
    calls: list[tuple[Any, ...]] = []

    def fake_run(*args: Any) -> dict[str, Any]:
        calls.append(args)
        return {"grade": args[3]}

    monkeypatch.setattr(jbm, "run", fake_run)
    monkeypatch.setattr(jbm, "markdown", lambda r: f"table {r['grade']}\n")
    committed = {p: p.stat().st_mtime_ns for p in (BENCH / "results").glob("joint_block.*")}
    out = tmp_path / "trial" / "nested"
    assert jbm.main(["--out", str(out), "--seeds", "3, 5", "--blunder-sat-gcps", "0"]) == 0
    assert json.loads((out / "joint_block.json").read_text()) == {g: {"grade": g} for g in jbm.GRADES}  # fmt: skip
    assert (out / "joint_block.md").read_text() == "table rtk\n\ntable consumer\n"
    assert [c[3:] for c in calls] == [("rtk", None, (3, 5)), ("consumer", None, (3, 5))]
    assert {p: p.stat().st_mtime_ns for p in committed} == committed  # untouched
    assert jbm.main(["--out", str(out), "--seeds", ""]) == 0 and calls[-1][5] == ()
    with pytest.raises(SystemExit):
        jbm.main(["--out", str(out), "--seeds", "one"])


@pytest.mark.slow
def test_seed_table_counts_the_orderings(tmp_path) -> None:
    jbm = load_benchmark("joint_block")
    res = jbm.run(7, 60, 2, "consumer", None, (1, 7))
    sd = res["seeds"]
    assert sd["n"] == 2 and [p["seed"] for p in sd["per_seed"]] == [1, 7]
    seed7 = {short: r["check_rmse_px"] for (_, short), r in zip(jbm.CASES, res["cases"], strict=True)}  # fmt: skip
    assert sd["per_seed"][1]["check_rmse_px"] == pytest.approx(seed7)
    worse = sum(p["check_rmse_px"]["fixed GCPs"] > p["check_rmse_px"]["no UAV"] + jbm.SAME_PX for p in sd["per_seed"])  # fmt: skip
    assert sd["orderings_held"]["fixed GCPs worse than no UAV"] == worse
    md = jbm.markdown(res)
    assert "one simulated block (seed 7" in md and "of 2 seeds" in md

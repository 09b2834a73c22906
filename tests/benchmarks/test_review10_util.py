"""benchmarks/_util.py (review 10): one machine block for every benchmark's JSON, and refused cells
labelled by their cause (robust rejection vs GCP geometry vs another implausible solution)."""

from __future__ import annotations

import json

from blockgraph.errors import ConvergenceError, UnderconstrainedError
from tests.bench_modules import load_benchmark


def test_machine_block_is_json_and_names_versions(capsys) -> None:
    util = load_benchmark("_util")
    m = util.record_machine("scipy", "not-a-package-xyz")
    assert json.loads(json.dumps(m)) == m
    for key in ("platform", "cores", "python", "numpy", "gtsam", "load_avg_1_5_15_start"):
        assert key in m
    assert m["numpy"] and m["scipy"] and m["not-a-package-xyz"] is None
    assert len(m["load_avg_1_5_15_start"]) == 3
    line = capsys.readouterr().out
    assert line.startswith("machine: ") and "not-a-package-xyz not installed" in line
    assert f"{m['cores']} cores" in line


def test_refusal_cause_robust_rejection_vs_geometry() -> None:
    util = load_benchmark("_util")
    tukey = UnderconstrainedError("the tukey loss rejected 4 of 4 image observations (...)")
    free = UnderconstrainedError("3 free direction(s) in the correction parameters: [...]")
    plaus = ConvergenceError("the adjustment reached an implausible solution: the robust loss "
                             "rejected 4 of the 4 image observations. Most likely ...")  # fmt: skip
    worse = ConvergenceError("the check points got much worse")
    rows = [util.refusal_fields(e) for e in (tukey, free, plaus, worse)]
    assert [r["cause"] for r in rows] == [util.CAUSE_ROBUST, util.CAUSE_GEOMETRY, util.CAUSE_ROBUST,
                                          util.CAUSE_IMPLAUSIBLE]  # fmt: skip
    assert "underconstrained" in rows[0] and "refused" in rows[2]
    # the same label for the same cause, whichever exception carried it
    assert (
        util.refusal_cell([rows[0]])[1]
        == util.refusal_cell([rows[2]])[1]
        == "rejected (robust loss)"
    )
    assert util.refusal_cell([rows[1]])[1] == "under-constrained"
    assert util.refusal_cell([rows[3]])[1] == "refused (implausible)"
    # old rows without "cause" are classified from their message
    assert util.refusal_cause({"underconstrained": str(tukey)}) == util.CAUSE_ROBUST
    ok = {"check_rmse_px": 1.0, "truth_error_px": 0.5}
    summary, text = util.refusal_cell([ok, ok, rows[2]])
    assert text == "1.00 (0.50) [1/3 rejected (robust loss)]"
    assert summary["unsolved_by_cause"] == {util.CAUSE_ROBUST: 1}
    mixed = util.refusal_cell([rows[0], rows[1]])[1]
    assert mixed == "rejected (robust loss) (1) / under-constrained (1)"
    assert util.refused_notes([{"gcps": "4", "method": "m", "seed": 0, **rows[1]}]) == ""
    assert "tukey loss rejected" in util.refused_notes(
        [{"gcps": "4", "method": "m", "seed": 0, **rows[0]}]
    )

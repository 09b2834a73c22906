"""pushbroom_attitude_order's main claims on its --quick configuration (review 10; one seed, a
12000-row strip, ~3 s): attitude order 2 roughly halves the RPC affine's error once the GCPs lie on
3 lines, order 0 and the 4-corner RPC shift are refused because the robust loss rejects the clean
GCP marks (not for their geometry), and --quick refuses --seeds instead of ignoring it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from tests.bench_modules import BENCH, load_benchmark


def test_order_2_halves_the_rpc_affine_error_and_refusals_by_cause() -> None:
    pao = load_benchmark("pushbroom_attitude_order")
    util = load_benchmark("_util")
    rows, sets = pao.run_experiment(1, pao.QUICK_ROWS)
    cell = {(r["method"], r["gcps"]): r for r in rows}
    # order 2 vs RPC affine, truth error, every set with GCPs on 3 or more lines (6+ GCPs)
    ratios = [cell["rigorous order 2", s]["truth_error_px"] / cell["RPC affine", s]["truth_error_px"]
              for s in sets[1:]]  # fmt: skip
    assert max(ratios) < 0.7 and np.mean(ratios) < 0.55, ratios
    # order 1 is the affine's equivalent for one scene (same degrees of freedom)
    for s in sets:
        o1, af = (
            cell["rigorous order 1", s]["truth_error_px"],
            cell["RPC affine", s]["truth_error_px"],
        )
        assert abs(o1 - af) < 0.15 * af
    # refusals labelled by cause
    assert all(util.refusal_cause(cell["rigorous order 0", s]) == util.CAUSE_ROBUST for s in sets)
    assert util.refusal_cause(cell["RPC shift", sets[0]]) == util.CAUSE_ROBUST  # 2 unknowns, 8 eq.
    assert util.refusal_cause(cell["rigorous order 2", sets[0]]) == util.CAUSE_GEOMETRY
    assert util.refusal_cause(cell["RPC poly2", sets[1]]) == util.CAUSE_GEOMETRY


def test_quick_refuses_seeds(tmp_path) -> None:
    p = subprocess.run([sys.executable, str(BENCH / "pushbroom_attitude_order.py"), "--quick", "--seeds", "2",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and "--seeds" in p.stderr and "Traceback" not in p.stderr
    assert not list(tmp_path.iterdir())

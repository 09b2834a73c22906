"""uav_bal (review 10): a run continued from another's result starts there — the "Huber from the L2
result" row reports the L2 result as its start, not the file's values (a tiny BAL file, < 1 s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.bench_modules import load_benchmark


def _write_bal(path: Path, seed: int = 0) -> None:
    """3 cameras (BAL: p = -P.xy / P.z, P = R X + t, f, k1, k2) and 30 points, noisy marks and a
    perturbed start."""
    rng = np.random.default_rng(seed)
    f = 500.0
    cams = [np.r_[rng.normal(0, 0.01, 3), 0.5 * i - 0.5, 0.0, -10.0, f, 0.0, 0.0] for i in range(3)]
    pts = rng.uniform(-2, 2, (30, 3))
    obs = []
    for i, c in enumerate(cams):
        for j, x in enumerate(pts):
            p = x + c[3:6]  # (rotation ~0 for the marks; the start's rotation is perturbed)
            uv = -f * p[:2] / p[2] + rng.normal(0, 0.5, 2)
            obs.append(f"{i} {j} {uv[0]:.6f} {uv[1]:.6f}")
    start = pts + rng.normal(0, 0.05, pts.shape)
    lines = [f"{len(cams)} {len(pts)} {len(obs)}", *obs]
    lines += [f"{v:.9f}" for c in cams for v in c]
    lines += [f"{v:.9f}" for x in start for v in x]
    path.write_text("\n".join(lines) + "\n")


def test_schedule_row_starts_at_the_l2_result(tmp_path: Path) -> None:
    bal = load_benchmark("uav_bal")
    path = tmp_path / "problem-3-30.txt"
    _write_bal(path)
    l2, values = bal.bal(path, bal.RobustLoss.NONE)
    sched, _ = bal.bal(path, bal.RobustLoss.HUBER, start=values)
    assert l2["final"]["rms_px"] < l2["initial"]["rms_px"]
    assert sched["initial"]["rms_px"] == l2["final"]["rms_px"]
    assert sched["initial"]["median_px"] == l2["final"]["median_px"]
    assert sched["loss"].endswith("(from L2)")
    # the note compares the end with that start
    assert bal.note(
        {"initial": {"rms_px": 0.960}, "final": {"rms_px": 1.058}, "iterations": 100}
    ) == ("worse than start, iteration cap")

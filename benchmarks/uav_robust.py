"""Robust UAV adjustment on the shared simulator: schedule vs GNC vs plain Tukey vs L2.

The issue-5 criterion: one 10–50 px blunder in 20 % of the tie points and 10 m GPS jumps in 10 %
of the images; the check-point RMSE should stay within 1.2x of the clean run, every GPS jump and
>= 95 % of the tie blunders flagged. The start is perturbed by ``--start-m`` metres and
``--start-deg`` degrees (a poor start: plain Tukey is expected to lock onto a wrong minimum).

Usage: ``python benchmarks/uav_robust.py [--seeds 3 4] [--start-m 5] [--start-deg 2] [--out FILE]``;
the JSON goes to ``benchmarks/results/uav_robust.json`` by default.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from blockgraph.analysis.frame_report import frame_accuracy
from blockgraph.factors.frame import RobustLoss
from blockgraph.simulation.uav import UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, RobustStrategy, adjust_frame_block

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks._util import record_machine  # noqa: E402
from tests.uav.sim_adapter import frame_block_from_simulation  # noqa: E402  (shared adapter)

RESULTS = Path(__file__).resolve().parent / "results"

RUNS = {
    "l2": FrameAdjustOptions(robust=RobustLoss.NONE),
    "tukey_direct": FrameAdjustOptions(robust=RobustLoss.TUKEY, strategy=RobustStrategy.DIRECT),
    "schedule_l2_huber_tukey": FrameAdjustOptions(),
    "gnc_tls": FrameAdjustOptions(strategy=RobustStrategy.GNC),
}


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    ap.add_argument("--start-m", type=float, default=5.0)
    ap.add_argument("--start-deg", type=float, default=2.0)
    ap.add_argument(
        "--out",
        type=Path,
        default=RESULTS / "uav_robust.json",
        metavar="FILE",
        help=f"JSON output (default: {RESULTS / 'uav_robust.json'})",
    )
    args = ap.parse_args()
    machine = record_machine()
    rows = []
    for seed in args.seeds:
        clean_sim = simulate_uav_block(UavSpec(n_tie=1500), seed=seed)
        bad_sim = simulate_uav_block(
            UavSpec(n_tie=1500, tie_blunder_fraction=0.2, gps_jump_fraction=0.1), seed=seed
        )
        clean_block, _ = frame_block_from_simulation(
            clean_sim, perturb_m=args.start_m, perturb_deg=args.start_deg
        )
        bad_block, _ = frame_block_from_simulation(
            bad_sim, perturb_m=args.start_m, perturb_deg=args.start_deg
        )
        ref = frame_accuracy(adjust_frame_block(clean_block)).checkpoints.rmse_3d_m
        o = bad_sim.observations
        blunder = (o.blunder_col_px != 0) | (o.blunder_row_px != 0)
        jump = bad_sim.gps_outlier
        for name, opts in RUNS.items():
            t0 = time.perf_counter()
            r = adjust_frame_block(bad_block, opts)
            dt = time.perf_counter() - t0
            acc = frame_accuracy(r)
            inl = r.obs_used & ~blunder
            row = {
                "seed": seed, "run": name, "images": bad_block.n_images, "observations": int(bad_block.obs_image.size),
                "clean_check_rmse_3d_m": ref, "check_rmse_3d_m": acc.checkpoints.rmse_3d_m,
                "ratio_to_clean": acc.checkpoints.rmse_3d_m / ref,
                "tie_blunders": int(blunder.sum()), "tie_blunders_flagged": int((r.obs_outlier & blunder).sum()),
                "false_flags": int((r.obs_outlier & ~blunder).sum()),
                "gps_jumps": int(jump.sum()), "gps_jumps_flagged": int((r.gps_outlier & jump).sum()),
                "gps_false_flags": int((r.gps_outlier & ~jump).sum()),
                "inlier_rmse_px": float(np.sqrt(np.nanmean(np.sum(r.obs_residual_px[inl] ** 2, axis=1)))),
                "iterations": r.iterations, "time_s": dt,
            }  # fmt: skip
            rows.append(row)
            print(f"seed {seed} {name}: check RMSE {row['check_rmse_3d_m']:.3f} m "
                  f"({row['ratio_to_clean']:.2f}x clean {ref:.3f} m), {dt:.1f} s", flush=True)  # fmt: skip
    print(
        f"{'seed':>4s} {'run':24s} {'chk3d':>7s} {'ratio':>6s} {'blund':>9s} {'false':>5s} {'gps':>7s} {'rms px':>7s} {'it':>4s} {'s':>6s}"
    )
    for r in rows:
        print(f"{r['seed']:4d} {r['run']:24s} {r['check_rmse_3d_m']:7.3f} {r['ratio_to_clean']:6.2f} "
              f"{r['tie_blunders_flagged']:4d}/{r['tie_blunders']:<4d} {r['false_flags']:5d} {r['gps_jumps_flagged']:3d}/{r['gps_jumps']:<3d} "
              f"{r['inlier_rmse_px']:7.3f} {r['iterations']:4d} {r['time_s']:6.2f}")  # fmt: skip
    if not args.out.parent.is_dir():
        args.out.parent.mkdir(parents=True)
        print(f"created output folder {args.out.parent}")
    args.out.write_text(
        json.dumps(
            {
                "machine": machine,
                "start_m": args.start_m,
                "start_deg": args.start_deg,
                "runs": rows,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()

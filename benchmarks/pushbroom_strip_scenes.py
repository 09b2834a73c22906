"""Where the rigorous model wins: one attitude law over a strip of scenes vs per-scene RPC biases.

A simulated 76 km nadir strip (5000 x 36000 px, 2.1 m GSD, 5.3 s) cut into 3 consecutive scenes of
12250 rows overlapping by 500 rows (the ZiYuan-3 product layout, ``split_strip``). The TRUE attitude
departs from the nominal by offsets, a smooth drift up to degree 3 over the strip and 1 µrad
jitter (as ``pushbroom_attitude_order.py``). Control: GCPs at the 4 corners of the strip (so the
middle scene has none), 4 corners + 2 mid-strip edge points, or 8 edge points on 4 rows; scored on
450 check points over the whole strip. No tie points: in the overlap of consecutive scenes of one
strip both "images" are the same acquisition (same detector, same time), so a tie point there has
two identical rays and cannot be intersected (the block drops them). Methods:

* **rigorous strip**: the 3 scenes share one correction (``groups``) whose time polynomial spans
  the strip — attitude order 1–3;
* **rigorous scenes**: one correction per scene (order 0 and 1);
* **RPC**: RPC00B fitted to each nominal scene, then the satellite pipeline's affine (and poly2)
  bias per scene (``BiasScope.SCENE``) or per virtual strip (``BiasScope.VIRTUAL_STRIP``: the
  scenes share one bias through shifts derived from the RPCs).

Figures: check RMSE and truth error (px; adjusted model at the TRUE point vs the TRUE image
position), mean over seeds. A cell the library refuses is recorded with its reason and labelled by its cause (as in
``pushbroom_attitude_order.py``: "under-constrained", "rejected (robust loss)", "refused
(implausible)"). Run: ``python benchmarks/pushbroom_strip_scenes.py [--seeds N] [--out DIR]``; the
default run (3 seeds) writes ``benchmarks/results/pushbroom_strip_scenes.{json,md}``, other seed
counts ``pushbroom_strip_scenes_seedsN.{json,md}``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(
    0, str(Path(__file__).resolve().parents[1])
)  # the simulation helper lives in tests/

from benchmarks._util import (  # noqa: E402
    CAUSE_LEGEND,
    THREAD_NOTE,
    add_out_arg,
    machine_line,
    out_dir,
    positive_int,
    record_machine,
    refusal_cell,
    refusal_fields,
    refused_notes,
)
from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom  # noqa: E402
from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite  # noqa: E402
from blockgraph.errors import ConvergenceError, UnderconstrainedError  # noqa: E402
from blockgraph.factors.bias import BiasModel  # noqa: E402
from blockgraph.graphs.observations import PointRole  # noqa: E402
from blockgraph.graphs.pushbroom_block import PushbroomBlock  # noqa: E402
from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock  # noqa: E402
from blockgraph.sensors.pushbroom.synthetic import (  # noqa: E402
    AttitudeJitter,
    CircularOrbit,
    split_strip,
    synthetic_pushbroom,
)
from blockgraph.sensors.rpc.fit import fit_rpc  # noqa: E402
from tests.pushbroom.simblock import grid_uv, simulate, truth_error_px, with_true_attitude  # noqa: E402

DEFAULT_SEEDS = 3
SCENE_ROWS, OVERLAP = 12250, 500


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=THREAD_NOTE)
    ap.add_argument("--seeds", type=positive_int, default=DEFAULT_SEEDS)
    add_out_arg(ap)
    args = ap.parse_args()
    results = out_dir(args.out)  # (checked before the run, not after it)
    machine = record_machine()
    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    strip = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=5000, n_rows=36000, gsd_m=2.1, name="strip")  # fmt: skip
    scenes = split_strip(strip, SCENE_ROWS, OVERLAP)
    names = [s.name for s in scenes]
    rpcs = tuple(fit_rpc(s, n_xy=15, n_h=7).rpc for s in scenes)
    drift_urad = np.array(
        [[25.0, 12.0, -6.0, 4.0], [-18.0, 9.0, 5.0, -3.0], [40.0, -10.0, 0.0, 0.0]]
    )
    corners = grid_uv(strip, 2, 2, 0.02)
    mid = (np.array([0.02, 0.98]) * (strip.n_cols - 1), np.full(2, 0.5 * (strip.n_rows - 1)))
    edge = np.array([0.02, 0.98]) * (strip.n_cols - 1)
    four_rows = np.array([0.02, 1 / 3, 2 / 3, 0.98]) * (strip.n_rows - 1)
    gcp_sets = {
        "4 strip corners": corners,
        "4 corners + 2 mid": (np.r_[corners[0], mid[0]], np.r_[corners[1], mid[1]]),
        "8 (edges, 4 rows)": (np.tile(edge, 4), np.repeat(four_rows, 2)),
    }
    rows = []
    t_start = time.perf_counter()
    for seed in range(args.seeds):
        rng = np.random.default_rng(200 + seed)
        jitter = AttitudeJitter.random(
            rng, n_harmonics=3, amplitude_rad=1e-6, f_min_hz=0.1, f_max_hz=2.0
        )
        truth_strip = with_true_attitude(
            strip, drift_urad * 1e-6 * rng.uniform(0.7, 1.3, (3, 1)), jitter
        )
        truth = split_strip(truth_strip, SCENE_ROWS, OVERLAP)
        for set_name, uv in gcp_sets.items():
            sim = simulate(scenes, truth, rng, gcp_uv=uv, check_uv=grid_uv(strip, 10, 45, 0.04), reference_model=truth_strip,
                           image_sigma_px=0.3, survey_sigma_xy_m=0.2, survey_sigma_h_m=0.3)  # fmt: skip
            ids = {
                p
                for p, r in zip(sim.block.points.ids, sim.block.points.roles, strict=True)
                if r is PointRole.CHECK
            }
            runs = [
                (f"rigorous strip order {o}", {n: "strip" for n in names}, o) for o in (1, 2, 3)
            ]
            runs += [(f"rigorous scenes order {o}", None, o) for o in (0, 1)]
            for label, groups, order in runs:
                block = PushbroomBlock(
                    sim.block.models, sim.block.points, sim.block.observations, groups
                )
                row = {"seed": seed, "gcps": set_name, "method": label}
                t0 = time.perf_counter()
                try:
                    adj = adjust_pushbroom(block, PushbroomOptions(attitude_order=order,
                                                                   gcp_sigma_xy_m=0.2, gcp_sigma_h_m=0.3, rpc_fit=False))  # fmt: skip
                    row |= {
                        "check_rmse_px": adj.checkpoints.rmse_px,
                        "truth_error_px": truth_error_px(adj.models, sim, ids),
                    }
                except (UnderconstrainedError, ConvergenceError) as exc:
                    row |= refusal_fields(exc)
                row["time_s"] = time.perf_counter() - t0
                rows.append(row)
            for scope in (BiasScope.SCENE, BiasScope.VIRTUAL_STRIP):
                sat = SatelliteBlock(
                    rpcs, sim.block.points, sim.block.observations, {n: "strip" for n in names}
                )
                for bias in (BiasModel.AFFINE, BiasModel.POLY2):
                    row = {
                        "seed": seed,
                        "gcps": set_name,
                        "method": f"RPC {bias.value} {scope.value}",
                    }
                    t0 = time.perf_counter()
                    try:
                        adj_s = adjust_satellite(sat, SatelliteOptions(bias=bias, scope=scope, gcp_sigma_xy_m=0.2,
                                                                       gcp_sigma_h_m=0.3), write_back_rpcs=False)  # fmt: skip
                        row |= {
                            "check_rmse_px": adj_s.checkpoints.rmse_px,
                            "truth_error_px": truth_error_px(adj_s.models, sim, ids),
                        }
                    except (UnderconstrainedError, ConvergenceError) as exc:
                        row |= refusal_fields(exc)
                    row["time_s"] = time.perf_counter() - t0
                    rows.append(row)
            print(f"seed {seed} {set_name}: done", file=sys.stderr, flush=True)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    sets = list(gcp_sets)
    table: dict[str, dict[str, dict]] = {}
    texts: dict[str, dict[str, str]] = {}
    for m in methods:
        table[m], texts[m] = {}, {}
        for s in sets:
            rs = [r for r in rows if r["method"] == m and r["gcps"] == s]
            table[m][s], texts[m][s] = refusal_cell(rs)
    suffix = "" if args.seeds == DEFAULT_SEEDS else f"_seeds{args.seeds}"
    meta = {"seeds": args.seeds,
            "strip_px": [strip.n_cols, strip.n_rows], "scene_rows": SCENE_ROWS, "overlap_rows": OVERLAP,
            "total_s": time.perf_counter() - t_start}  # fmt: skip
    (results / f"pushbroom_strip_scenes{suffix}.json").write_text(
        json.dumps({"machine": machine, "meta": meta, "table": table, "runs": rows}, indent=1)
    )
    lines = ["| method | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    for m in methods:
        lines.append(f"| {m} | " + " | ".join(texts[m][s] for s in sets) + " |")
    md = (
        f"check RMSE px (truth error px), mean of {args.seeds} seed(s); {CAUSE_LEGEND}; [k/n ...]: "
        f"mean over the other seeds\n\n{machine_line(machine)}\n\n"
        + "\n".join(lines)
        + "\n"
        + refused_notes(rows)
    )
    (results / f"pushbroom_strip_scenes{suffix}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()

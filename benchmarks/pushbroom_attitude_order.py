"""Attitude polynomial order experiment: rigorous pushbroom adjustment vs RPC bias compensation.

A simulated 63 km nadir strip (5000 x 30000 px, 2.1 m GSD, 505 km orbit, 4.4 s) whose TRUE attitude
departs from the nominal one (what both adjustments are given) by constant offsets, a smooth drift
up to the 3rd degree in time and sinusoidal jitter (0.1–2 Hz, ~1 µrad ≈ 0.25 px). For GCP sets of
4 (corners), 6 (corners + mid-edges), 9, 16 and 25 (grids), every adjustment is scored on the same
300 check points:

* **rigorous**: ``blockgraph.analysis.pushbroom`` with attitude order 0–3;
* **RPC**: an RPC00B fitted to the nominal rigorous model (``fit_rpc``, the vendor's RPC in
  practice), then the satellite pipeline's image-space bias compensation (shift, affine, poly2).

Figures: check RMSE (px; measured − projection of the surveyed point) and the truth error (px; the
adjusted model at the TRUE point vs the TRUE image position: no image or survey noise), mean over
seeds. Image noise 0.3 px, survey 0.2 m / 0.3 m.

A cell the library refuses is recorded with its reason and labelled by its cause
(``_util.refusal_cause``): "under-constrained" when the GCP geometry leaves parameters free or
undetermined (``UnderconstrainedError``), "rejected (robust loss)" when the robust loss rejected
the (clean) GCP marks the model cannot fit and the library refused what was left (an
``UnderconstrainedError`` for the redundancy, e.g. the RPC shift with 4 corners, or a
``ConvergenceError`` for the implausible solution, e.g. attitude order 0), "refused
(implausible)" for another ``ConvergenceError``.

Run: ``python benchmarks/pushbroom_attitude_order.py [--seeds N] [--quick] [--out DIR]``; the
default run (3 seeds) writes ``benchmarks/results/pushbroom_attitude_order.{json,md,png}``,
``--quick`` (one seed, 12000-row strip; not with ``--seeds``) ``..._quick.*``, other seed counts ``..._seedsN.*`` (the committed results are only
replaced by a default run).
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
from blockgraph.graphs.satellite_block import SatelliteBlock  # noqa: E402
from blockgraph.sensors.pushbroom.synthetic import (
    AttitudeJitter,
    CircularOrbit,
    synthetic_pushbroom,
)  # noqa: E402
from blockgraph.sensors.rpc.fit import fit_rpc  # noqa: E402
from tests.pushbroom.simblock import grid_uv, simulate, truth_error_px, with_true_attitude  # noqa: E402

DEFAULT_SEEDS = 3
ORDERS = (0, 1, 2, 3)
RPC_BIASES = (BiasModel.SHIFT, BiasModel.AFFINE, BiasModel.POLY2)
#: Realistic navigation error over the strip (µrad, coefficients of tau^k, tau in [-1, 1]).
DRIFT_URAD = np.array([[25.0, 12.0, -6.0, 4.0], [-18.0, 9.0, 5.0, -3.0], [40.0, -10.0, 0.0, 0.0]])


def gcp_sets(model):
    c = grid_uv(model, 2, 2, 0.03)
    mid = (np.array([0.03, 0.97]) * (model.n_cols - 1), np.full(2, 0.5 * (model.n_rows - 1)))
    return {
        "4 corners": c,
        "6 corners+mid": (np.r_[c[0], mid[0]], np.r_[c[1], mid[1]]),
        "9 (3x3)": grid_uv(model, 3, 3, 0.03),
        "16 (4x4)": grid_uv(model, 4, 4, 0.03),
        "25 (5x5)": grid_uv(model, 5, 5, 0.03),
    }


QUICK_ROWS, FULL_ROWS = 12000, 30000  # strip length (rows) of --quick / the default run


def run_experiment(seeds: int, n_rows: int) -> tuple[list[dict], list[str]]:
    """Every method on every GCP set for ``seeds`` seeds on a strip of ``n_rows`` rows: one row
    per run (``check_rmse_px``/``truth_error_px``, or the :func:`refusal_fields` of a refusal),
    and the GCP set names in table order."""
    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    nominal = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=5000, n_rows=n_rows, gsd_m=2.1, name="strip")  # fmt: skip
    rpc = fit_rpc(nominal, n_xy=(15, 41), n_h=7).rpc
    rows = []
    for seed in range(seeds):
        rng = np.random.default_rng(100 + seed)
        jitter = AttitudeJitter.random(
            rng, n_harmonics=3, amplitude_rad=1e-6, f_min_hz=0.1, f_max_hz=2.0
        )
        truth = with_true_attitude(
            nominal, DRIFT_URAD * 1e-6 * rng.uniform(0.7, 1.3, (3, 1)), jitter
        )
        checks = grid_uv(nominal, 10, 30, 0.05)
        for set_name, uv in gcp_sets(nominal).items():
            sim = simulate([nominal], [truth], rng, gcp_uv=uv, check_uv=checks, image_sigma_px=0.3,
                           survey_sigma_xy_m=0.2, survey_sigma_h_m=0.3, relief_m=800.0)  # fmt: skip
            ids = {
                p
                for p, r in zip(sim.block.points.ids, sim.block.points.roles, strict=True)
                if r is PointRole.CHECK
            }
            for order in ORDERS:
                row = {"seed": seed, "gcps": set_name, "method": f"rigorous order {order}"}
                t0 = time.perf_counter()
                try:
                    adj = adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=order, gcp_sigma_xy_m=0.2,
                                                                       gcp_sigma_h_m=0.3, rpc_fit=False))  # fmt: skip
                    row |= {"check_rmse_px": adj.checkpoints.rmse_px, "check_max_px": adj.checkpoints.max_px,
                            "truth_error_px": truth_error_px(adj.models, sim, ids),
                            "iterations": adj.solution.iterations}  # fmt: skip
                except (UnderconstrainedError, ConvergenceError) as exc:
                    row |= refusal_fields(exc)
                row["time_s"] = time.perf_counter() - t0
                rows.append(row)
            sat = SatelliteBlock((rpc,), sim.block.points, sim.block.observations)
            for bias in RPC_BIASES:
                row = {"seed": seed, "gcps": set_name, "method": f"RPC {bias.value}"}
                t0 = time.perf_counter()
                try:
                    adj_s = adjust_satellite(sat, SatelliteOptions(bias=bias, gcp_sigma_xy_m=0.2,
                                                                   gcp_sigma_h_m=0.3), write_back_rpcs=False)  # fmt: skip
                    row |= {"check_rmse_px": adj_s.checkpoints.rmse_px, "check_max_px": adj_s.checkpoints.max_px,
                            "truth_error_px": truth_error_px(adj_s.models, sim, ids),
                            "iterations": adj_s.result.iterations}  # fmt: skip
                except (UnderconstrainedError, ConvergenceError) as exc:
                    row |= refusal_fields(exc)
                row["time_s"] = time.perf_counter() - t0
                rows.append(row)
            print(f"seed {seed} {set_name}: done", file=sys.stderr, flush=True)
    return rows, list(gcp_sets(nominal))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=THREAD_NOTE)
    ap.add_argument("--seeds", type=positive_int, default=None,
                    help=f"number of seeds (default {DEFAULT_SEEDS}; not with --quick)")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="one seed, smaller strip")
    add_out_arg(ap)
    args = ap.parse_args()
    if args.quick and args.seeds is not None:
        ap.error("--quick runs one seed on a smaller strip; it cannot be combined with --seeds")
    results = out_dir(args.out)  # (checked before the run, not after it)
    machine = record_machine()
    seeds = 1 if args.quick else (args.seeds or DEFAULT_SEEDS)
    t_start = time.perf_counter()
    rows, sets = run_experiment(seeds, QUICK_ROWS if args.quick else FULL_ROWS)
    methods = [f"rigorous order {o}" for o in ORDERS] + [f"RPC {b.value}" for b in RPC_BIASES]
    table: dict[str, dict[str, dict]] = {}
    texts: dict[str, dict[str, str]] = {}
    for m in methods:
        table[m], texts[m] = {}, {}
        for s in sets:
            rs = [r for r in rows if r["method"] == m and r["gcps"] == s]
            table[m][s], texts[m][s] = refusal_cell(rs)
    suffix = "_quick" if args.quick else ("" if seeds == DEFAULT_SEEDS else f"_seeds{seeds}")
    meta = {"seeds": seeds,
            "strip_px": [5000, QUICK_ROWS if args.quick else FULL_ROWS], "rpc_fit_max_px": None,
            "drift_urad_tau_coeffs": DRIFT_URAD.tolist(), "jitter_urad": 1.0, "image_sigma_px": 0.3,
            "total_s": time.perf_counter() - t_start}  # fmt: skip
    (results / f"pushbroom_attitude_order{suffix}.json").write_text(
        json.dumps({"machine": machine, "meta": meta, "table": table, "runs": rows}, indent=1)
    )
    lines = ["| method | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    for m in methods:
        lines.append(f"| {m} | " + " | ".join(texts[m][s] for s in sets) + " |")
    md = (
        f"check RMSE px (truth error px), mean of {seeds} seed(s); {CAUSE_LEGEND}; [k/n ...]: "
        f"mean over the other seeds\n\n{machine_line(machine)}\n\n"
        + "\n".join(lines)
        + "\n"
        + refused_notes(rows)
    )
    (results / f"pushbroom_attitude_order{suffix}.md").write_text(md)
    print(md)
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
    x = np.arange(len(sets))
    clip = 4.0  # px: a diverged cell (e.g. 256 px) is drawn at the top edge with its value
    styles = {"rigorous order 0": ("o", "-"), "rigorous order 1": ("s", "-"),
              "rigorous order 2": ("^", "-"), "rigorous order 3": ("D", "-"),
              "RPC shift": ("x", ":"), "RPC affine": ("+", "--"), "RPC poly2": ("v", "-.")}  # fmt: skip
    for i, m in enumerate(methods):
        dx = (i - (len(methods) - 1) / 2) * 0.05  # separate coinciding lines (order 0 ≈ RPC shift)
        y = np.array(
            [
                np.nan if table[m][s]["truth_error_px"] is None else table[m][s]["truth_error_px"]
                for s in sets
            ]
        )
        marker, ls = styles[m]
        ax.plot(x + dx, np.minimum(y, clip), marker=marker, linestyle=ls, label=m, ms=7)
        for xi, yi in zip(x + dx, y, strict=True):
            if np.isfinite(yi) and yi > clip:
                ax.annotate(f"{yi:.0f} px", (xi, clip), xytext=(4, -12),
                            textcoords="offset points", fontsize=8)  # fmt: skip
    ax.set_xticks(x, sets)
    ax.set_ylim(0, clip * 1.04)
    ax.set_ylabel(f"truth error at check points (px; clipped at {clip:g})")
    ax.set_title("attitude order vs GCPs: rigorous pushbroom vs RPC bias compensation\n"
                 "(missing point = under-constrained or refused)", fontsize=10)  # fmt: skip
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(results / f"pushbroom_attitude_order{suffix}.png")


if __name__ == "__main__":
    main()

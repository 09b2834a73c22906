"""RPC throughput: blockgraph vs rpcm in the same run.

Projection of 1e6 points with and without the analytic Jacobian, and localisation of 1e5
points, on the same model, with the best of ``--repeat`` runs. Targets (issue 2):
projection + Jacobian >= rpcm's projection-only throughput; localisation >= 1.5x rpcm.

    python benchmarks/rpc_throughput.py [--rpc FILE] [--n-project 1000000] [--n-localise 100000]

Prints a table and writes benchmarks/results/rpc_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RPC_IN_SHARED = Path("rpc_samples_rpcm") / "rpc_IKONOS.txt"
sys.path.insert(0, str(HERE.parent))

from benchmarks._util import record_machine, shared_data_path  # noqa: E402


def default_rpc() -> Path:
    """The IKONOS sample in the shared data (:func:`benchmarks._util.shared_data_path`)."""
    return shared_data_path() / RPC_IN_SHARED


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--rpc",
        type=Path,
        default=None,
        help=f"an RPC file both libraries read (default: $BLOCKGRAPH_SHARED_DATA/{RPC_IN_SHARED}, "
        f"else {default_rpc()})",
    )
    ap.add_argument("--n-project", type=int, default=1_000_000)
    ap.add_argument("--n-localise", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "rpc_throughput.json")
    args = ap.parse_args()
    if args.rpc is None:
        args.rpc = default_rpc()
    if not args.rpc.is_file():
        how = "" if os.environ.get("BLOCKGRAPH_SHARED_DATA") else "; set BLOCKGRAPH_SHARED_DATA"
        ap.exit(2, f"error: RPC file not found: {args.rpc} (give --rpc FILE{how})\n")
    for name in ("n_project", "n_localise", "repeat"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")

    import rpcm

    from blockgraph.io import read_rpc

    machine = record_machine("rpcm")

    model = read_rpc(args.rpc)
    ref = rpcm.rpc_from_rpc_file(str(args.rpc))
    rng = np.random.default_rng(0)
    n = args.n_project
    lon = model.lon_off + model.lon_scale * rng.uniform(-1, 1, n)
    lat = model.lat_off + model.lat_scale * rng.uniform(-1, 1, n)
    h = model.h_off + model.h_scale * rng.uniform(-1, 1, n)

    t_bg = best_of(lambda: model.project(lon, lat, h), args.repeat)
    t_bg_jac = best_of(lambda: model.project(lon, lat, h, jacobian=True), args.repeat)
    t_rpcm = best_of(lambda: ref.projection(lon, lat, h), args.repeat)
    col, row = model.image_from_ground(lon, lat, h)
    col_r, row_r = ref.projection(lon, lat, h)
    proj_diff = float(np.max(np.hypot(col - col_r, row - row_r)))

    m = args.n_localise
    cl, rl, hl = col[:m], row[:m], h[:m]
    t_loc = best_of(lambda: model.localise(cl, rl, hl), args.repeat)
    t_loc_rpcm = best_of(lambda: ref.localization(cl, rl, hl), args.repeat)
    lon2, lat2, ok = model.localise(cl, rl, hl)
    c2, r2 = model.image_from_ground(lon2, lat2, hl)
    loc_err = float(np.nanmax(np.hypot(c2 - cl, r2 - rl)))

    results = {
        "machine": machine,
        "rpc": str(args.rpc.name),
        "n_project": n,
        "n_localise": m,
        "project_s": {"blockgraph": t_bg, "blockgraph_with_jacobian": t_bg_jac, "rpcm": t_rpcm},
        "localise_s": {"blockgraph": t_loc, "rpcm": t_loc_rpcm},
        "throughput_points_per_s": {
            "project_blockgraph": n / t_bg,
            "project_jacobian_blockgraph": n / t_bg_jac,
            "project_rpcm": n / t_rpcm,
            "localise_blockgraph": m / t_loc,
            "localise_rpcm": m / t_loc_rpcm,
        },
        "ratios": {
            "project_jacobian_vs_rpcm_project": t_rpcm / t_bg_jac,
            "project_vs_rpcm_project": t_rpcm / t_bg,
            "localise_vs_rpcm": t_loc_rpcm / t_loc,
        },
        "targets_met": {
            "project_jacobian_at_least_rpcm_project": t_bg_jac <= t_rpcm,
            "localise_at_least_1.5x_rpcm": t_loc_rpcm / t_loc >= 1.5,
        },
        "accuracy": {
            "max_projection_difference_vs_rpcm_px": proj_diff,
            "localisation_round_trip_max_px": loc_err,
            "localisation_converged_fraction": float(ok.mean()),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")

    print(f"RPC throughput on {results['rpc']} ({machine['processor']}, {machine['cores']} cores)")
    print(f"{'operation':38s} {'blockgraph':>12s} {'rpcm':>12s} {'speed-up':>9s}")
    print(
        f"{'project ' + format(n, ',') + ' points':38s} {t_bg:11.3f}s {t_rpcm:11.3f}s {t_rpcm / t_bg:8.2f}x"
    )
    print(
        f"{'project + Jacobian (vs rpcm project)':38s} {t_bg_jac:11.3f}s {t_rpcm:11.3f}s {t_rpcm / t_bg_jac:8.2f}x"
    )
    print(
        f"{'localise ' + format(m, ',') + ' points':38s} {t_loc:11.3f}s {t_loc_rpcm:11.3f}s {t_loc_rpcm / t_loc:8.2f}x"
    )
    print(
        f"max |blockgraph - rpcm| projection: {proj_diff:.2e} px; localisation round trip: {loc_err:.2e} px"
    )
    print(f"targets met: {results['targets_met']}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

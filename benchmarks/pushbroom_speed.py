"""Speed: rigorous pushbroom adjustment of a triplet with 5k tie points next to the RPC adjustment.

A ZiYuan-3-like triplet (forward / nadir / backward, 8192 x 12000 nadir px, 505 km) whose true
attitude differs from the nominal by ~20 µrad offsets and drifts per image; 9 GCPs (3x3 in the
nadir image), 100 check points, 5000 tie points (each seen by 2-3 images), image noise 0.3 px.
Both adjustments get the same observations and the same L2 → Huber → Tukey schedule:

* **rigorous**: attitude order 1 per image (6 parameters per image), the rigorous models;
* **RPC**: RPC00B fitted to the nominal rigorous models, affine bias per image (the satellite
  pipeline, ``adjust_satellite``).

Reported per method: build time (problem incl. the forward intersection of the tie points),
solve time, iterations, time per iteration, check RMSE; and the ratios rigorous / RPC in the same
run. Run: ``python benchmarks/pushbroom_speed.py [--ties N] [--out DIR]``; the default run (5000
ties) writes ``benchmarks/results/pushbroom_speed.json``, other sizes ``pushbroom_speed_tiesN.json``
(the committed results are only replaced by a default run).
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

from benchmarks._util import THREAD_NOTE, add_out_arg, out_dir, positive_int, record_machine  # noqa: E402
from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom  # noqa: E402
from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite  # noqa: E402
from blockgraph.graphs.satellite_block import SatelliteBlock  # noqa: E402
from blockgraph.sensors.pushbroom.synthetic import zy3_like_triplet  # noqa: E402
from blockgraph.sensors.rpc.fit import fit_rpc  # noqa: E402
from tests.pushbroom.simblock import grid_uv, simulate  # noqa: E402

DEFAULT_TIES = 5000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=THREAD_NOTE)
    ap.add_argument("--ties", type=positive_int, default=DEFAULT_TIES, help="tie points (>= 1)")
    add_out_arg(ap)
    args = ap.parse_args()
    results = out_dir(args.out)
    machine = record_machine()
    rng = np.random.default_rng(42)
    tri = zy3_like_triplet(110.0, 35.0, n_rows=12000, n_cols=8192)
    nominal = [tri[k] for k in ("fwd", "nad", "bwd")]
    truth = []
    for m in nominal:
        base = m.identity_correction(1, 0)
        v = base.to_vector()
        v[:6] = rng.normal(0.0, 20e-6, 6)
        truth.append(m.with_correction(base.with_vector(v)))
    sim = simulate(nominal, truth, rng, gcp_uv=grid_uv(nominal[1], 3, 3, 0.1),
                   check_uv=grid_uv(nominal[1], 10, 10, 0.15), n_ties=args.ties, reference=1)  # fmt: skip
    o = sim.block.observations
    n_obs = len(o)
    out: dict = {"machine": machine, "meta": {"ties": args.ties, "observations": n_obs}}
    # Rigorous
    t0 = time.perf_counter()
    adj = adjust_pushbroom(sim.block, PushbroomOptions(attitude_order=1, gcp_sigma_xy_m=0.2,
                                                       gcp_sigma_h_m=0.3, rpc_fit=False))  # fmt: skip
    total = time.perf_counter() - t0
    s = adj.solution
    out["rigorous"] = {"build_s": adj.timing["build_s"], "solve_s": adj.timing["solve_s"], "total_s": total,
                       "iterations": s.iterations, "stages": [(st.loss.value, st.iterations) for st in s.stages],
                       "linearize_s": s.timing.linearize_s, "reduced_solve_s": s.timing.solve_s,
                       "s_per_iteration": adj.timing["solve_s"] / max(s.iterations, 1),
                       "n_solve_observations": int(adj.info.obs_index.size),
                       "check_rmse_px": adj.checkpoints.rmse_px, "termination": s.termination.value}  # fmt: skip
    d = out["rigorous"]
    print(f"rigorous (order 1): build {d['build_s']:.2f} s, solve {d['solve_s']:.2f} s, "
          f"{d['iterations']} iterations, check RMSE {d['check_rmse_px']:.3f} px ({d['termination']})",
          file=sys.stderr, flush=True)  # fmt: skip
    # RPC
    t0 = time.perf_counter()
    rpcs = tuple(fit_rpc(m, n_xy=15, n_h=7).rpc for m in nominal)
    t_fit = time.perf_counter() - t0
    sat = SatelliteBlock(rpcs, sim.block.points, o)
    t0 = time.perf_counter()
    adj_s = adjust_satellite(sat, SatelliteOptions(gcp_sigma_xy_m=0.2, gcp_sigma_h_m=0.3),
                             write_back_rpcs=False)  # fmt: skip
    total_s = time.perf_counter() - t0
    r = adj_s.result
    out["rpc"] = {"rpc_fit_s": t_fit, "build_s": adj_s.timing["build_s"], "solve_s": adj_s.timing["solve_s"],
                  "total_s": total_s, "iterations": r.iterations,
                  "stages": [(st.loss.value, st.iterations) for st in r.stages],
                  "s_per_iteration": adj_s.timing["solve_s"] / max(r.iterations, 1),
                  "check_rmse_px": adj_s.checkpoints.rmse_px, "termination": r.termination.value}  # fmt: skip
    d = out["rpc"]
    print(f"RPC affine: fit {d['rpc_fit_s']:.2f} s, build {d['build_s']:.2f} s, solve {d['solve_s']:.2f} s, "
          f"{d['iterations']} iterations, check RMSE {d['check_rmse_px']:.3f} px ({d['termination']})",
          file=sys.stderr, flush=True)  # fmt: skip
    a, b = out["rigorous"], out["rpc"]
    out["ratios_rigorous_over_rpc"] = {k: a[k] / b[k] for k in ("build_s", "solve_s", "total_s", "iterations", "s_per_iteration")}  # fmt: skip
    name = "pushbroom_speed" + ("" if args.ties == DEFAULT_TIES else f"_ties{args.ties}")
    (results / f"{name}.json").write_text(json.dumps(out, indent=1))
    print(
        "| method | build s | solve s | total s | iterations | s/iteration | check RMSE px |\n|---|---|---|---|---|---|---|"
    )
    for name, d in (("rigorous (order 1)", a), ("RPC affine", b)):
        print(
            f"| {name} | {d['build_s']:.2f} | {d['solve_s']:.2f} | {d['total_s']:.2f} | {d['iterations']} | {d['s_per_iteration']:.3f} | {d['check_rmse_px']:.3f} |"
        )
    print(
        "ratios rigorous/RPC:", {k: round(v, 2) for k, v in out["ratios_rigorous_over_rpc"].items()}
    )


if __name__ == "__main__":
    main()

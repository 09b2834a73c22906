"""``blockgraph demo``: simulate a satellite and a UAV block with known truth, adjust and update them.

The text of ``blockgraph demo --help`` is :data:`DESCRIPTION`.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

DESCRIPTION = """\
Run blockgraph end to end on simulated blocks with known truth, from files as a user has them:

1. satellite: a ZiYuan-3-like strip (3 views x --scenes scenes, 12 GCPs, 40 check points, --ties
   tie points). The truth is a rigorous pushbroom model; the delivered RPCs are fitted to a
   perturbed one, so they carry a bias (with the defaults 1.1 to 21.7 px at the observations).
   The block is written as *_RPC.TXT, points.csv, obs.csv and strips.csv (truth.json beside
   them), read back and adjusted (affine bias per virtual strip, Tukey-robust); the check-point
   accuracy before and after and the recovered bias against the truth are printed, and the
   output folder is written (a session). Then `blockgraph update` turns 5 check points into GCPs
   (iSAM2, no re-solve).
2. UAV (skipped with --no-uav): a block of 208 frames with GPS (1 m / 2 m, 10 % jumps of 10 m) and
   tie-point blunders (20 %), written as COLMAP text, a GPS CSV and ODM gcp_list.txt /
   check_list.txt, adjusted with `blockgraph adjust frame` (robust schedule); then
   `blockgraph update` turns 3 check points into GCPs.

--out DIR keeps inputs/, results/, uav_inputs/, uav_results/ and uav_new_gcps.csv there (by
default everything is in a temporary folder, removed at the end).
"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate a satellite and a UAV block with known truth, adjust each and update it with new GCPs",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out",
        type=Path,
        help="keep the simulated inputs and the results here (default: a temporary folder)",
    )
    p.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    p.add_argument("--scenes", type=int, default=3, help="scenes per strip (default 3)")
    p.add_argument("--ties", type=int, default=1500, help="tie points (default 1500)")
    p.add_argument("--no-uav", action="store_true", help="skip the UAV frame-camera part")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from blockgraph.analysis.satellite import (
        SatelliteOptions,
        adjust_satellite,
        write_satellite_outputs,
    )
    from blockgraph.factors.bias import BiasModel
    from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock
    from blockgraph.io import read_rpc
    from blockgraph.io.tables import read_observations_csv, read_points_csv, read_strips_csv
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
    from blockgraph.simulation.writers import write_satellite_block

    t0 = time.perf_counter()
    if args.scenes < 1 or args.ties < 0:
        print("demo: --scenes must be >= 1 and --ties >= 0", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="blockgraph-demo-") as tmp:
        root = args.out if args.out is not None else Path(tmp)
        inputs, outputs = root / "inputs", root / "results"
        spec = Zy3BlockSpec(
            scenes_per_pass=(args.scenes,),
            observations=ObservationSpec(n_gcp=12, n_check=40, n_tie=args.ties),
        )
        print(
            f"simulating a ZiYuan-3-like strip: 3 views x {args.scenes} scenes, 12 GCPs, 40 check points, {args.ties} tie points ..."
        )
        sim = simulate_zy3_block(spec, seed=args.seed)
        write_satellite_block(sim, inputs)
        print(f"  wrote the block to {inputs} ({time.perf_counter() - t0:.1f} s)")

        models = tuple(read_rpc(p) for p in sorted(inputs.glob("*_RPC.TXT")))
        block = SatelliteBlock(
            models, read_points_csv(inputs / "points.csv"), read_observations_csv(inputs / "obs.csv"),
            read_strips_csv(inputs / "strips.csv"),
        )  # fmt: skip
        adj = adjust_satellite(
            block, SatelliteOptions(bias=BiasModel.AFFINE, scope=BiasScope.VIRTUAL_STRIP)
        )
        # (the image sigma of rows without one, 1 px as read: `blockgraph update`'s default)
        write_satellite_outputs(adj, outputs, session=True, input_options={"image_sigma_px": 1.0})

        c0, c = adj.initial_checkpoints, adj.checkpoints
        r = adj.result
        print(
            f"adjusted {len(models)} scenes in {adj.timing['solve_s']:.2f} s: {r.termination.phrase} after {r.iterations} iterations"
        )
        print(f"{'check points':24s} {'before':>10s} {'after':>10s}")
        print(f"{'  image RMSE (px)':24s} {c0.rmse_px:10.3f} {c.rmse_px:10.3f}")
        print(f"{'  plane RMSE (m)':24s} {c0.rmse_plane_m:10.3f} {c.rmse_plane_m:10.3f}")
        print(f"{'  height RMSE (m)':24s} {c0.rmse_h_m:10.3f} {c.rmse_h_m:10.3f}")
        # Truth: the RPC bias field at every observation (true - RPC projection) vs the recovered correction.
        errs = []
        for s in sim.scenes:
            sel = sim.observations.image_index == sim.image_names.index(s.name)
            k = np.flatnonzero(sel)
            if k.size == 0:
                continue
            col = sim.observations.col_true_px[k] - sim.rpc_bias_col_px[k]
            row = sim.observations.row_true_px[k] - sim.rpc_bias_row_px[k]
            dc, dr = adj.models[s.name].bias(col, row)
            errs.append(np.hypot(dc - sim.rpc_bias_col_px[k], dr - sim.rpc_bias_row_px[k]))
        e = np.concatenate(errs) if errs else np.zeros(0)
        if e.size:
            print(
                f"recovered bias vs truth at {e.size} observations: RMS {np.sqrt(np.mean(e**2)):.3f} px, max {e.max():.3f} px"
            )
        where = (
            ""
            if args.out is not None
            else " (a temporary folder, removed when the demo ends: --out DIR keeps it)"
        )
        print(
            f"results in {outputs}{where} (report.json, residuals.csv, points.csv, rpc/, residuals.png)"
        )
        _update_part(outputs, block, float(adj.timing.get("solve_s") or float("nan")), frame=False)
        if not args.no_uav:
            _uav_part(root, args.seed)
        print(f"demo finished in {time.perf_counter() - t0:.1f} s")
    return 0


def _uav_part(root: Path, seed: int) -> None:
    """Simulate a UAV block with blunders and GPS jumps, write it, adjust it through the CLI."""
    import json

    from blockgraph.cli.main import main
    from blockgraph.simulation.uav import UavSpec, simulate_uav_block
    from blockgraph.simulation.writers import write_uav_block

    print(
        "simulating a UAV block: 208 frames, GPS (1 m / 2 m) with 10 % jumps of 10 m, 20 % of the tie points with a blunder ..."
    )
    sim = simulate_uav_block(
        UavSpec(n_tie=600, tie_blunder_fraction=0.2, gps_jump_fraction=0.1), seed=seed
    )
    d = write_uav_block(sim, root / "uav_inputs")
    out = root / "uav_results"
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"), "--gcps", str(d / "gcp_list.txt"),
            "--checks", str(d / "check_list.txt"), "--out", str(out)]  # fmt: skip
    rc = main(argv)
    if rc != 0:
        raise SystemExit(rc)
    rep = json.loads((out / "report.json").read_text())
    c = rep["checkpoints"]
    jumps = int(sim.gps_outlier.sum())
    print(f"UAV check points ({c['count']}): plane {c['rmse_plane_m']:.3f} m, height {c['rmse_h_m']:.3f} m; "
          f"{jumps} simulated GPS jumps; results in {out}")  # fmt: skip
    from blockgraph.io.tables import read_points_csv

    pts = sim.points
    chk = [q for q, r in enumerate(pts.roles) if str(r) == "check"][:3]
    lines = ["id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m"] + [
        f"{pts.ids[q]},gcp,{float(pts.surveyed_lon_deg[q])!r},{float(pts.surveyed_lat_deg[q])!r},"
        f"{float(pts.surveyed_h_m[q])!r},{float(pts.sigma_xy_m[q])!r},{float(pts.sigma_h_m[q])!r}"
        for q in chk
    ]
    (root / "uav_new_gcps.csv").write_text("\n".join(lines) + "\n")
    _update_part(out, read_points_csv(root / "uav_new_gcps.csv"), float(rep["timing"].get("solve_s") or float("nan")), frame=True)  # fmt: skip


def _update_part(out: Path, source: Any, batch_solve_s: float, *, frame: bool) -> None:
    """Three (UAV) or five (satellite) check points become GCPs: ``blockgraph update`` on the
    output folder (an iSAM2 update of the saved session instead of a re-solve)."""
    from blockgraph.cli.update import update_frame, update_satellite
    from blockgraph.graphs.observations import GroundPoints, PointRole

    if frame:
        new = source
    else:
        p = source.points
        q = [j for j, r in enumerate(p.roles) if r is PointRole.CHECK][:5]
        new = GroundPoints(tuple(p.ids[j] for j in q), tuple(PointRole.GCP for _ in q), p.lon_deg[q],
                           p.lat_deg[q], p.h_m[q], p.sigma_xy_m[q], p.sigma_h_m[q])  # fmt: skip
    rep = (update_frame if frame else update_satellite)(out, new, None)
    t = rep["timing"]
    what = "UAV" if frame else "satellite"
    print(f"blockgraph update {out.name}: {len(new.ids)} check points became GCPs in {t['update_s'] * 1e3:.0f} ms "
          f"(the batch solve took {batch_solve_s:.2f} s); previous report in {out.name}/history/ ({what} session)")  # fmt: skip

"""Incremental GCPs on a UAV block (issue 6): :class:`FrameSession` update vs batch re-solve.

Run: ``python benchmarks/incremental_uav.py [--quick]``; writes
``benchmarks/results/incremental_uav{,_quick}.{json,md}``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def run_uav(seed: int, quick: bool) -> dict[str, Any]:
    """UAV block (the shared simulator): check points turned into GCPs by :class:`FrameSession`
    (iSAM2 on the GTSAM built-ins) vs a batch re-solve (:func:`adjust_frame_block`, L2 → Huber →
    Tukey) of the block with the same roles."""
    import importlib.util

    from blockgraph.graphs.observations import PointRole as Role
    from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from blockgraph.solvers.incremental import FrameSession

    spec_ = importlib.util.spec_from_file_location(
        "_sim_adapter", Path(__file__).resolve().parents[1] / "tests" / "uav" / "sim_adapter.py"
    )
    assert spec_ is not None and spec_.loader is not None
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    plan = FlightPlan(width_m=150.0, length_m=200.0) if quick else FlightPlan()
    sim = simulate_uav_block(
        UavSpec(plan=plan, n_gcp=6, n_check=24, n_tie=1500 if quick else 8000), seed=seed
    )
    block, _truth = mod.frame_block_from_simulation(sim, seed=seed)
    checks = [j for j, r in enumerate(block.point_roles) if r is Role.CHECK]
    out: dict[str, Any] = {"images": block.n_images, "points": block.n_points,
                           "observations": int(block.obs_image.size), "runs": []}  # fmt: skip
    for n in (1, 5, 20):
        ses = FrameSession(block)
        pj = checks[:n]
        rep = ses.add_gcps(pj, block.control_enu[pj], 0.02, 0.05)
        rot, cen, pts = ses.poses_points()
        t1 = time.perf_counter()
        ref = adjust_frame_block(ses.block)
        t_batch = time.perf_counter() - t1
        used = np.isfinite(ref.points_enu).all(axis=1) & np.isfinite(pts).all(axis=1)
        dp = np.linalg.norm(pts[used] - ref.points_enu[used], axis=1)
        dc = np.linalg.norm(cen - ref.centre_enu, axis=1)
        # image-space difference: project the used points through both solutions
        from blockgraph.factors.frame import intrinsics_vector, project_points

        k = np.flatnonzero(used[block.obs_point])
        q = np.repeat(intrinsics_vector(block.cameras[0])[None], k.size, 0)
        ui, _ = project_points(
            rot[block.obs_image[k]], cen[block.obs_image[k]], pts[block.obs_point[k]], q
        )
        ub, _ = project_points(ref.world_from_cam_rotation[block.obs_image[k]], ref.centre_enu[block.obs_image[k]],
                               ref.points_enu[block.obs_point[k]], q)  # fmt: skip
        dpx = np.nanmax(np.abs(ui - ub))
        row = {"added_gcps": n, "update_s": rep.update_s, "batch_s": t_batch, "ratio": t_batch / rep.update_s,
               "max_point_m": float(dp.max()), "max_centre_m": float(dc.max()), "max_proj_px": float(dpx),
               "session_batch_s": ses.batch_s}  # fmt: skip
        out["runs"].append(row)
        print(f"uav +{n:2d} GCPs: update {rep.update_s:.3f} s, batch {t_batch:.2f} s -> ratio {row['ratio']:.1f}x; "
              f"max dproj {dpx:.4f} px, max dpoint {row['max_point_m'] * 1e3:.2f} mm, max dcentre {row['max_centre_m'] * 1e3:.2f} mm", flush=True)  # fmt: skip
    return out


def markdown(res: dict[str, Any]) -> str:
    lines: list[str] = []
    u = res["uav"]
    lines += [f"UAV block: {u['images']} images, {u['points']} points, {u['observations']} observations (FrameSession: iSAM2 on GTSAM built-ins)",
              "", "| added | update (s) | batch (s) | ratio | max Δproj (px) | max Δpoint (mm) | max Δcentre (mm) |",
              "|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in u["runs"]:
        lines.append(f"| {r['added_gcps']} | {r['update_s']:.3f} | {r['batch_s']:.2f} | {r['ratio']:.1f}x | "
                     f"{r['max_proj_px']:.4f} | {r['max_point_m'] * 1e3:.2f} | {r['max_centre_m'] * 1e3:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="small UAV block")
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args(argv)
    res = {"uav": run_uav(a.seed, a.quick)}
    RESULTS.mkdir(exist_ok=True)
    stem = "incremental_uav_quick" if a.quick else "incremental_uav"
    (RESULTS / f"{stem}.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    md = markdown(res)
    (RESULTS / f"{stem}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

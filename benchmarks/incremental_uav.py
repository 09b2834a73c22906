"""Incremental GCPs on a UAV block (issue 6): :class:`FrameSession` update vs batch re-solve.

Run: ``python benchmarks/incremental_uav.py [--quick] [--seed N] [--repeats N] [--out DIR]``; the
default run writes ``benchmarks/results/incremental_uav.{json,md}``, ``--quick``
``incremental_uav_quick.*``, other ``--seed`` / ``--repeats`` values add ``_seedN`` / ``_repeatsN``
(the committed results are only replaced by a default run).

For +1, +5 and +20 check points turned into GCPs (and +1 blundered by 30 m east): the update
(the wall time of :meth:`FrameSession.add_gcps`, best of ``--repeats`` fresh sessions) against
the batch re-solve a user would run instead (:func:`adjust_frame_block` with default options on
the block with the new roles, best of ``--repeats``, in the same process), like for like:
``ratio`` = (batch − its result assembly) / the call, ``ratio_with_result`` = batch / (call +
``FrameSession.result()``); ``ratio_update_s`` = batch / the session's own ``update_s`` (the
figure earlier versions called ``ratio``); the differences in every
projection (px), point and camera centre (mm) against that batch re-solve and against a tightly
converged reference (the batch answer polished by LM on the final loss to a relative cost change
of 1e-14: the batch stops at 1e-7, so this measures the update's own error). Then the first
RTK GCPs on GPS-only blocks (1 / 2, 2 / 4, 3 / 5 m GPS), which move the block by metres.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

from benchmarks._util import (  # noqa: E402
    THREAD_NOTE_OPENBLAS,
    add_out_arg,
    out_dir,
    positive_int,
    record_machine,
)

DEFAULT_SEED, DEFAULT_REPEATS = 5, 3


def _tight(block: Any, res: Any) -> tuple[Any, Any, Any]:
    """The final loss of ``block`` minimised from the batch answer ``res`` to tight convergence."""
    import gtsam

    from blockgraph.graphs.frame_block import (
        build_frame_graph,
        initial_values,
        points_first_ordering,
    )
    from blockgraph.solvers.frame_adjust import FrameAdjustOptions, _unpack, stage_losses

    fg = build_frame_graph(block, stage_losses(FrameAdjustOptions())[-1])
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(200)
    p.setRelativeErrorTol(1e-14)
    p.setAbsoluteErrorTol(0.0)
    p.setOrdering(points_first_ordering(block, fg))
    v = gtsam.LevenbergMarquardtOptimizer(
        fg.graph, initial_values(res.adjusted_block(), fg), p
    ).optimize()
    rot, cen, pts, _ = _unpack(block, fg, v)
    return rot, cen, pts


def _diff(
    block: Any, a: tuple[Any, Any, Any], b: tuple[Any, Any, Any]
) -> tuple[float, float, float]:
    """Max |Δ| over every observation's projection (px), every point and centre (m)."""
    from blockgraph.factors.frame import project_with_intrinsics

    used = np.isfinite(a[2]).all(axis=1) & np.isfinite(b[2]).all(axis=1)
    k = np.flatnonzero(used[block.obs_point])
    dpx = 0.0
    for c, cam in enumerate(block.cameras):
        s = k[block.camera_index[block.obs_image[k]] == c]
        i, j = block.obs_image[s], block.obs_point[s]
        ua, _ = project_with_intrinsics(a[0][i], a[1][i], a[2][j], cam)
        ub, _ = project_with_intrinsics(b[0][i], b[1][i], b[2][j], cam)
        dpx = max(dpx, float(np.nanmax(np.abs(ua - ub))))
    dp = float(np.max(np.linalg.norm(a[2][used] - b[2][used], axis=1)))
    dc = float(np.max(np.linalg.norm(a[1] - b[1], axis=1)))
    return dpx, dp, dc


def _adapter() -> Any:
    """The tests' UAV simulation adapter (simulated block -> FrameBlock and true points)."""
    import importlib.util

    spec_ = importlib.util.spec_from_file_location(
        "_sim_adapter", Path(__file__).resolve().parents[1] / "tests" / "uav" / "sim_adapter.py"
    )
    assert spec_ is not None and spec_.loader is not None
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    return mod


def run_uav(seed: int, quick: bool, repeats: int) -> dict[str, Any]:
    """UAV block (the shared simulator): check points turned into GCPs by :class:`FrameSession`
    vs a batch re-solve (:func:`adjust_frame_block`, L2 → Huber → Tukey) with the same roles."""
    import blockgraph.solvers.frame_adjust as frame_adjust
    from benchmarks.incremental import timed_calls
    from blockgraph.graphs.observations import PointRole as Role
    from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from blockgraph.solvers.incremental import FrameSession

    mod = _adapter()
    plan = FlightPlan(width_m=150.0, length_m=200.0) if quick else FlightPlan()
    sim = simulate_uav_block(
        UavSpec(plan=plan, n_gcp=6, n_check=24, n_tie=1500 if quick else 8000), seed=seed
    )
    block, _truth = mod.frame_block_from_simulation(sim, seed=seed)
    checks = [j for j, r in enumerate(block.point_roles) if r is Role.CHECK]
    out: dict[str, Any] = {"images": block.n_images, "points": block.n_points,
                           "observations": int(block.obs_image.size), "cores": os.cpu_count(),
                           "repeats": repeats, "runs": []}  # fmt: skip
    for n, blunder in ((1, 0.0), (5, 0.0), (20, 0.0), (1, 30.0)):
        pj = checks[:n]
        xyz = block.control_enu[pj].copy()
        xyz[:, 0] += blunder
        reps, calls, results = [], [], []
        for _ in range(repeats):
            ses = FrameSession(block)
            t1 = time.perf_counter()
            reps.append(ses.add_gcps(pj, xyz, 0.02, 0.05))
            calls.append(time.perf_counter() - t1)
            t1 = time.perf_counter()
            ses.result()
            results.append(time.perf_counter() - t1)
        rep = min(reps, key=lambda r: r.update_s)
        t_call, t_res = min(calls), min(results)
        sol = ses.poses_points()
        flagged_inc = bool(ses.gcp_outliers()[pj].any())
        t_batch, t_batch_res = [], []
        for _ in range(repeats):
            with timed_calls(frame_adjust, "assemble_frame_result") as assembled:
                t1 = time.perf_counter()
                res = adjust_frame_block(ses.block)
                t_batch.append(time.perf_counter() - t1)
            t_batch_res.append(sum(assembled))
        batch = (res.world_from_cam_rotation, res.centre_enu, res.points_enu)
        ref = _tight(ses.block, res)
        db, dt, dbt = _diff(block, sol, batch), _diff(block, sol, ref), _diff(block, batch, ref)
        moved = float(np.max(np.linalg.norm(ref[1] - ses.batch.centre_enu, axis=1)))
        q_best = int(np.argmin(t_batch))
        tb, tb_res = t_batch[q_best], t_batch_res[q_best]
        # like for like (see benchmarks/incremental.py): solve vs solve, each with its checks
        row = {"added_gcps": n, "blunder_m": blunder, "update_s": rep.update_s, "batch_s": tb,
               "update_call_s": t_call, "update_result_s": t_res, "batch_result_s": tb_res,
               "ratio": (tb - tb_res) / t_call, "ratio_with_result": tb / (t_call + t_res),
               "ratio_update_s": tb / rep.update_s, "updates": rep.iterations, "converged": rep.converged,
               "max_proj_px": db[0], "max_point_m": db[1], "max_centre_m": db[2],
               "tight_proj_px": dt[0], "tight_point_m": dt[1], "tight_centre_m": dt[2],
               "batch_vs_tight_point_m": dbt[1], "max_centre_move_m": moved,
               "flagged_incremental": flagged_inc, "flagged_batch": bool(res.gcp_outlier[pj].any()),
               "session_batch_s": ses.batch_s}  # fmt: skip
        out["runs"].append(row)
        tag = f"+{n:2d} GCPs" + (f" (blunder {blunder:.0f} m)" if blunder else "")
        print(f"uav {tag}: update call {t_call:.3f} s (result {t_res:.3f} s), batch {tb:.2f} s -> {row['ratio']:.1f}x "
              f"solve vs solve, {row['ratio_with_result']:.1f}x each with its result; vs batch "
              f"{db[0]:.4f} px {db[1] * 1e3:.3f} mm {db[2] * 1e3:.3f} mm; vs tight {dt[0]:.4f} px "
              f"{dt[1] * 1e3:.3f} mm {dt[2] * 1e3:.3f} mm; flagged {flagged_inc}/{row['flagged_batch']}", flush=True)  # fmt: skip
    return out


def run_first_rtk(seed: int, quick: bool) -> list[dict[str, Any]]:
    """The first RTK GCPs (3 check points at 2 cm / 5 cm) on GPS-only blocks of growing GPS
    sigma: they move the block by metres. The session follows a move it can (re-expanding its
    models past ``max_move_m``) and replaces one it cannot by the batch re-solve
    (``add_gcps(on_failure="batch")``); one run each (the moves are not a timing contest)."""
    from blockgraph.graphs.observations import PointRole as Role
    from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from blockgraph.solvers.incremental import FrameSession

    mod = _adapter()
    plan = FlightPlan(width_m=150.0, length_m=200.0) if quick else FlightPlan()
    rows = []
    for gps_h, gps_v in ((1.0, 2.0), (2.0, 4.0), (3.0, 5.0)):
        sim = simulate_uav_block(
            UavSpec(plan=plan, n_gcp=0, n_check=6, n_tie=1500 if quick else 8000, gps_sigma_h_m=gps_h,
                    gps_sigma_v_m=gps_v, gcp_sigma_xy_m=0.02, gcp_sigma_h_m=0.05), seed=seed,
        )  # fmt: skip
        block, _truth = mod.frame_block_from_simulation(sim, seed=seed)
        pj = [j for j, r in enumerate(block.point_roles) if r is Role.CHECK][:3]
        ses = FrameSession(block)
        t1 = time.perf_counter()
        rep = ses.add_gcps(pj, block.control_enu[pj], 0.02, 0.05)
        t_call = time.perf_counter() - t1
        cen = ses.poses_points()[1]
        t1 = time.perf_counter()
        res = adjust_frame_block(ses.block)
        tb = time.perf_counter() - t1
        row = {"gps_sigma_h_m": gps_h, "gps_sigma_v_m": gps_v, "update_s": rep.update_s, "batch_s": tb,
               "update_call_s": t_call, "ratio": tb / t_call, "converged": rep.converged, "fallback": rep.fallback,
               "fallback_batch_s": ses.fallback_batch_s,
               "max_centre_vs_batch_m": float(np.max(np.linalg.norm(cen - res.centre_enu, axis=1))),
               "block_moved_m": float(np.max(np.linalg.norm(res.centre_enu - ses.batch.centre_enu, axis=1))),
               "flagged": int(ses.gcp_outliers()[pj].sum())}  # fmt: skip
        rows.append(row)
        print(f"first RTK GCPs, GPS {gps_h:g} / {gps_v:g} m: moved {row['block_moved_m']:.2f} m; update "
              f"call {t_call:.3f} s vs batch {tb:.3f} s ({row['ratio']:.2f}x), "
              f"{row['max_centre_vs_batch_m'] * 1e3:.2f} mm from it; fallback: {rep.fallback}", flush=True)  # fmt: skip
    return rows


def markdown(res: dict[str, Any]) -> str:
    u = res["uav"]
    lines = [
        f"UAV block: {u['images']} images, {u['points']} points, {u['observations']} observations; "
        f"{u['cores']} cores (shared), best of {u['repeats']} (FrameSession: iSAM2 on GTSAM built-ins, "
        "frozen second-order robust models, tie points eliminated once)",
        "",
        "Δ vs batch: against the batch re-solve (`adjust_frame_block`, default options); Δ vs tight: "
        "against the final loss minimised from there to a relative cost change of 1e-14.",
        "",
        "Ratio: (batch − its result assembly) / the add_gcps call (solve vs solve, each with its input "
        "checks); with result: batch / (add_gcps call + session.result()).",
        "",
        "| added | update call (s) | batch (s) | ratio | ratio with result | max Δproj (px) | max Δpoint (mm) | max Δcentre (mm) "
        "| vs tight: Δproj (px) / Δpoint (mm) / Δcentre (mm) | batch vs tight Δpoint (mm) "
        "| block moved (mm) | blunder flagged (inc / batch) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|",
    ]
    for r in u["runs"]:
        name = f"{r['added_gcps']}" + (" (30 m blunder)" if r["blunder_m"] else "")
        flag = f"{r['flagged_incremental']} / {r['flagged_batch']}"
        lines.append(
            f"| {name} | {r['update_call_s']:.3f} | {r['batch_s']:.2f} | {r['ratio']:.1f}x | {r['ratio_with_result']:.1f}x | "
            f"{r['max_proj_px']:.4f} | {r['max_point_m'] * 1e3:.2f} | {r['max_centre_m'] * 1e3:.2f} | "
            f"{r['tight_proj_px']:.4f} / {r['tight_point_m'] * 1e3:.3f} / {r['tight_centre_m'] * 1e3:.3f} | "
            f"{r['batch_vs_tight_point_m'] * 1e3:.2f} | {r['max_centre_move_m'] * 1e3:.1f} | {flag} |"
        )
    if res.get("first_rtk"):
        lines += [
            "",
            "First RTK GCPs (3 at 2 cm / 5 cm) on GPS-only blocks: the session follows a metres-wide "
            "move by re-expanding its models, or replaces an update it cannot follow by the batch "
            "re-solve (one run each).",
            "",
            "| GPS sigma h / v (m) | block moved (m) | update call (s) | batch (s) | ratio | Δcentre vs batch (mm) "
            "| GCPs flagged | replaced by the batch |",
            "|---|---:|---:|---:|---:|---:|---:|---|",
        ]
        for r in res["first_rtk"]:
            fb = "no" if r["fallback"] is None else f"yes ({r['fallback'].split(':')[0]})"
            lines.append(
                f"| {r['gps_sigma_h_m']:g} / {r['gps_sigma_v_m']:g} | {r['block_moved_m']:.2f} | "
                f"{r['update_call_s']:.3f} | {r['batch_s']:.3f} | {r['ratio']:.2f}x | "
                f"{r['max_centre_vs_batch_m'] * 1e3:.2f} | {r['flagged']} | {fb} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=THREAD_NOTE_OPENBLAS)  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="small UAV block")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--repeats", type=positive_int, default=DEFAULT_REPEATS, help="best of N (update and batch)")  # fmt: skip
    add_out_arg(ap)
    a = ap.parse_args(argv)
    results = out_dir(a.out)
    machine = record_machine()
    res = {"uav": run_uav(a.seed, a.quick, a.repeats), "first_rtk": run_first_rtk(a.seed, a.quick),
           "machine": machine}  # fmt: skip
    stem = "incremental_uav" + ("_quick" if a.quick else "")
    stem += (f"_seed{a.seed}" if a.seed != DEFAULT_SEED else "") + (f"_repeats{a.repeats}" if a.repeats != DEFAULT_REPEATS else "")  # fmt: skip
    (results / f"{stem}.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    md = markdown(res)
    (results / f"{stem}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

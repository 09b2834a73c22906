"""UAV bundle-adjustment speed: blockgraph (GTSAM built-in factors) vs pycolmap (Ceres), one run.

Problem (issue 5): a simulated block of ~100 images, 20k tie points, ~117k observations, GPS
priors on the camera centres (sigma 1 m / 2 m), OPENCV/Cal3DS2 camera fixed, perturbed start
(poses 0.5 m / 0.3 deg, points 0.5 m). Both solvers start from the same COLMAP text model
(written by blockgraph.io.colmap and read by pycolmap, which doubles as an export check) and
are compared on time and on the final reprojection RMSE.

Runs: GTSAM LM with the default elimination (points first, sequential Cholesky) and with METIS /
COLAMD orderings (multifrontal Cholesky, the earlier default), the blockgraph robust schedule
(L2 -> Huber -> Tukey), and pycolmap with the trivial and the Cauchy loss (pose priors via
COLMAP's pose-prior bundle adjuster when available). pycolmap is optional
(``pip install pycolmap``); without it only the GTSAM rows are printed.

Timing: each library gets one untimed warm-up run (GTSAM L2, pycolmap trivial loss); then the
L2 runs of both libraries are interleaved, ``--repeats`` times, and each row keeps
its best wall time and best process CPU time (both single-threaded: GTSAM's CPU time equals its
wall time, pycolmap runs Ceres with ``--threads 1``); on a shared machine the CPU-time ratio is the
steadier one. Both times include problem construction (GTSAM graph and values; pycolmap's
bundle-adjuster set-up) and exclude reading the model.

Usage: ``python benchmarks/uav_speed.py [--out FILE] [--threads 1] [--repeats 3]``; the JSON goes to
``benchmarks/results/uav_speed.json`` by default.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

from benchmarks._util import record_machine  # noqa: E402
from blockgraph.factors.frame import RobustLoss
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.graphs.frame_block import FrameBlock, PointRole
from blockgraph.io.colmap import colmap_from_parts, write_colmap_text
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, adjust_frame_block

RESULTS = Path(__file__).resolve().parent / "results"


def make_problem(
    seed: int = 0, n_tie: int = 20000, plan: FlightPlan | None = None
) -> tuple[FrameBlock, np.ndarray, np.ndarray]:
    """The benchmark's block (``n_tie`` tie points over ``plan``, default the issue's 96 images)
    from a perturbed start, the true camera centres and the true points (ENU)."""
    if plan is None:
        plan = FlightPlan(width_m=280.0, length_m=320.0, forward_overlap=0.72, side_overlap=0.5)
    sim = simulate_uav_block(
        UavSpec(plan=plan, n_tie=n_tie, n_gcp=0, n_check=0, min_tie_views=2), seed=seed
    )
    rng = np.random.default_rng(seed)
    import gtsam

    f = sim.frame
    p = sim.points
    truth = f.enu_from_geodetic(p.lon_deg, p.lat_deg, p.h_m)
    rot = np.array([c.world_from_cam_rotation for c in sim.cameras])
    cen = np.array([c.centre_enu for c in sim.cameras])
    rot0 = np.array(
        [gtsam.Rot3.Expmap(np.deg2rad(rng.normal(0, 0.3, 3))).matrix() @ r for r in rot]
    )
    n, j = len(rot), len(truth)
    o = sim.observations
    block = FrameBlock(
        frame=f, image_names=sim.image_names, cameras=(sim.intrinsics,), camera_index=np.zeros(n, np.int64),
        world_from_cam_rotation=rot0, centre_enu=cen + rng.normal(0, 0.5, cen.shape),
        point_names=tuple(p.ids.tolist()), point_roles=(PointRole.TIE,) * j,
        points_enu=truth + rng.normal(0, 0.5, truth.shape), control_enu=np.full((j, 3), np.nan),
        control_sigma_h_m=np.full(j, np.nan), control_sigma_v_m=np.full(j, np.nan),
        obs_image=o.image_index, obs_point=o.point_index, obs_uv_px=np.column_stack([o.col_px, o.row_px]),
        obs_sigma_px=np.ones(o.image_index.size), gps_enu=sim.gps_enu,
        gps_sigma_h_m=np.full(n, sim.spec.gps_sigma_h_m), gps_sigma_v_m=np.full(n, sim.spec.gps_sigma_v_m),
    )  # fmt: skip
    return block, cen, truth


def rms_px(res: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.sum(res**2, axis=1))))


def run_gtsam(block: FrameBlock, opts: FrameAdjustOptions) -> dict:
    """One run; time includes graph building, the solve and the residuals."""
    t0, c0 = time.perf_counter(), time.process_time()
    r = adjust_frame_block(block, opts)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    return {"time_s": dt, "cpu_s": dc, "solve_s": r.solve_s, "rmse_px": rms_px(r.obs_residual_px[r.obs_used]),
            "final_cost": r.final_cost, "iterations": r.iterations, "stages": [s.loss for s in r.stages],
            "ordering": opts.ordering, "linear_solver": opts.linear_solver, "centres": r.centre_enu}  # fmt: skip


def best_of(runs: list[dict]) -> dict:
    """The run with the best wall time, with the best CPU time of all runs beside it."""
    out = dict(min(runs, key=lambda r: r["time_s"]))
    out["cpu_s"] = min(r["cpu_s"] for r in runs)
    out["repeats"] = len(runs)
    return out


def write_model(block: FrameBlock, folder: Path) -> None:
    parts = FrameModelParts(
        block.image_names, block.cameras, block.camera_index, block.world_from_cam_rotation, block.centre_enu,
        block.point_names, block.points_enu, block.obs_image, block.obs_point, block.obs_uv_px,
    )  # fmt: skip
    write_colmap_text(colmap_from_parts(parts), folder)


def run_pycolmap(block: FrameBlock, folder: Path, loss: str, threads: int, priors: bool) -> dict:
    import pycolmap

    rec = pycolmap.Reconstruction(str(folder))
    opts = pycolmap.BundleAdjustmentOptions()
    opts.refine_focal_length = False
    opts.refine_principal_point = False
    opts.refine_extra_params = False
    opts.ceres.loss_function_type = getattr(pycolmap.LossFunctionType, loss)
    opts.ceres.solver_options.num_threads = threads
    opts.print_summary = False
    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids():
        config.add_image(image_id)
    used_priors = False
    t0, c0 = time.perf_counter(), time.process_time()
    summary = None
    if priors:
        try:
            pps = []
            for i in range(block.n_images):
                im = rec.find_image_with_name(block.image_names[i])
                cov = np.diag(
                    [
                        block.gps_sigma_h_m[i] ** 2,
                        block.gps_sigma_h_m[i] ** 2,
                        block.gps_sigma_v_m[i] ** 2,
                    ]
                )
                pps.append(pycolmap.PosePrior(
                    corr_data_id=im.data_id, position=block.gps_enu[i], position_covariance=cov,
                    coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN,
                ))  # fmt: skip
            prior_opts = pycolmap.PosePriorBundleAdjustmentOptions()
            prior_opts.alignment_ransac = (
                False
                if hasattr(prior_opts, "alignment_ransac")
                and isinstance(prior_opts.alignment_ransac, bool)
                else prior_opts.alignment_ransac
            )
            # problem construction counts, as GTSAM's graph building does
            t0, c0 = time.perf_counter(), time.process_time()
            ba = pycolmap.create_pose_prior_bundle_adjuster(opts, prior_opts, config, pps, rec)
            summary = ba.solve()
            used_priors = True
        except (AttributeError, TypeError, RuntimeError, ValueError) as exc:
            print(f"pycolmap pose priors unavailable ({exc}); plain BA with a fixed gauge")
            rec = pycolmap.Reconstruction(str(folder))
            config = pycolmap.BundleAdjustmentConfig()
            for image_id in rec.reg_image_ids():
                config.add_image(image_id)
    if not used_priors:
        config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
        t0, c0 = time.perf_counter(), time.process_time()
        ba = pycolmap.create_default_bundle_adjuster(opts, config, rec)
        summary = ba.solve()
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    cs = getattr(summary, "ceres_summary", None)
    err = []
    for im in rec.images.values():
        cam = rec.cameras[im.camera_id]
        for p2 in im.points2D:
            if p2.has_point3D():
                uv = cam.img_from_cam(im.cam_from_world() * rec.points3D[p2.point3D_id].xyz)
                err.append(np.asarray(uv) - np.asarray(p2.xy))
    cen = np.array([rec.find_image_with_name(n).projection_center() for n in block.image_names])
    return {
        "time_s": dt,
        "cpu_s": dc,
        "rmse_px": rms_px(np.array(err)),
        "final_cost": None if cs is None else cs.final_cost,  # ½‖r‖², as GTSAM's error
        "iterations": None if cs is None else cs.num_successful_steps + cs.num_unsuccessful_steps,
        "pose_priors": used_priors,
        "centres": cen,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=RESULTS / "uav_speed.json",
        metavar="FILE",
        help=f"JSON output (default: {RESULTS / 'uav_speed.json'})",
    )
    ap.add_argument("--threads", type=int, default=1, help="Ceres threads for pycolmap (default 1)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved L2 repeats (best kept)")
    args = ap.parse_args()
    machine = record_machine("pycolmap")
    block, true_centres, _ = make_problem()
    info = {"images": block.n_images, "points": block.n_points, "observations": int(block.obs_image.size)}  # fmt: skip
    print(
        f"problem: {info['images']} images, {info['points']} points, {info['observations']} observations, GPS priors"
    )
    rows: dict[str, dict] = {}
    l2 = FrameAdjustOptions(robust=RobustLoss.NONE)
    l2_runs = {
        "gtsam_l2": l2,  # defaults: POINTS_FIRST ordering, SEQUENTIAL_CHOLESKY
        "gtsam_l2_metis": replace(l2, ordering="METIS", linear_solver="MULTIFRONTAL_CHOLESKY"),
        "gtsam_l2_colamd": replace(l2, ordering="COLAMD", linear_solver="MULTIFRONTAL_CHOLESKY"),
    }
    try:
        import pycolmap  # noqa: F401
    except ImportError:
        pycolmap = None
        print("pycolmap not installed: GTSAM rows only")
    runs: dict[str, list[dict]] = {}

    def record(name: str, run: dict) -> None:
        runs.setdefault(name, []).append(run)
        print(f"  {name} run {len(runs[name])}: {run['time_s']:.3f} s wall, {run['cpu_s']:.3f} s CPU, "
              f"{run['iterations'] or 0} it, rmse {run['rmse_px']:.6f} px", flush=True)  # fmt: skip

    with tempfile.TemporaryDirectory() as tmp:
        # one untimed warm-up run per library (allocator, imports, first-call set-up)
        adjust_frame_block(block, l2)
        if pycolmap is not None:
            write_model(block, Path(tmp))
            run_pycolmap(block, Path(tmp), "TRIVIAL", args.threads, priors=True)
        for _ in range(args.repeats):  # interleaved: machine load hits both libraries alike
            if pycolmap is not None:
                record(
                    "pycolmap_trivial",
                    run_pycolmap(block, Path(tmp), "TRIVIAL", args.threads, priors=True),
                )
            for name, opts in l2_runs.items():
                record(name, run_gtsam(block, opts))
        for _ in range(2):
            for name, opts in (
                ("gtsam_huber_schedule", FrameAdjustOptions(robust=RobustLoss.HUBER)),
                ("gtsam_tukey_schedule", FrameAdjustOptions(robust=RobustLoss.TUKEY)),
            ):
                record(name, run_gtsam(block, opts))
            if pycolmap is not None:
                record(
                    "pycolmap_cauchy",
                    run_pycolmap(block, Path(tmp), "CAUCHY", args.threads, priors=True),
                )
    rows = {name: best_of(r) for name, r in runs.items()}
    for r in rows.values():
        c = r.pop("centres")
        r["centre_rmse_m"] = float(np.sqrt(np.mean(np.sum((c - true_centres) ** 2, axis=1))))
    print(
        f"{'run':24s} {'wall [s]':>9s} {'cpu [s]':>8s} {'iter':>5s} {'rmse [px]':>13s} {'centre rmse [m]':>16s}"
    )
    for k, r in rows.items():
        print(f"{k:24s} {r['time_s']:9.3f} {r['cpu_s']:8.3f} {r['iterations'] or 0:5d} {r['rmse_px']:13.10f} {r['centre_rmse_m']:16.4f}")  # fmt: skip
    ratios = {}
    if "pycolmap_trivial" in rows:
        py, pyc = rows["pycolmap_trivial"], rows["pycolmap_cauchy"]
        ratios["l2_vs_pycolmap"] = rows["gtsam_l2"]["time_s"] / py["time_s"]
        ratios["l2_vs_pycolmap_cpu"] = rows["gtsam_l2"]["cpu_s"] / py["cpu_s"]
        ratios["l2_metis_vs_pycolmap"] = rows["gtsam_l2_metis"]["time_s"] / py["time_s"]
        ratios["l2_metis_vs_pycolmap_cpu"] = rows["gtsam_l2_metis"]["cpu_s"] / py["cpu_s"]
        ratios["huber_schedule_vs_pycolmap_cauchy"] = (
            rows["gtsam_huber_schedule"]["time_s"] / pyc["time_s"]
        )
        for k, v in ratios.items():
            print(f"ratio {k}: {v:.2f}x")
    if not args.out.parent.is_dir():
        args.out.parent.mkdir(parents=True)
        print(f"created output folder {args.out.parent}")
    args.out.write_text(
        json.dumps({"machine": machine, "problem": info, "runs": rows, "ratios": ratios}, indent=2)
        + "\n"
    )


if __name__ == "__main__":
    main()

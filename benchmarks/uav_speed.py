"""UAV bundle-adjustment speed: blockgraph (GTSAM built-in factors) vs pycolmap (Ceres), one run.

Problem (issue 5): a simulated block of ~100 images, 20k tie points, ~117k observations, GPS
priors on the camera centres (sigma 1 m / 2 m), OPENCV/Cal3DS2 camera fixed, perturbed start
(poses 0.5 m / 0.3 deg, points 0.5 m). Both solvers start from the same COLMAP text model
(written by blockgraph.io.colmap and read by pycolmap, which doubles as an export check) and
are compared on time and on the final reprojection RMSE.

Runs: GTSAM LM with METIS and COLAMD orderings (L2), the blockgraph robust schedule
(L2 -> Huber -> Tukey), and pycolmap with the trivial and the Cauchy loss (pose priors via
COLMAP's pose-prior bundle adjuster when available). pycolmap is optional
(``pip install pycolmap``); without it only the GTSAM rows are printed.

Usage: ``python benchmarks/uav_speed.py [--out results.json] [--threads 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from blockgraph.factors.frame import RobustLoss
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.graphs.frame_block import FrameBlock, PointRole
from blockgraph.io.colmap import colmap_from_parts, write_colmap_text
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, adjust_frame_block


def make_problem(seed: int = 0) -> tuple[FrameBlock, np.ndarray, np.ndarray]:
    plan = FlightPlan(width_m=280.0, length_m=320.0, forward_overlap=0.72, side_overlap=0.5)
    sim = simulate_uav_block(
        UavSpec(plan=plan, n_tie=20000, n_gcp=0, n_check=0, min_tie_views=2), seed=seed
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


def run_gtsam(block: FrameBlock, opts: FrameAdjustOptions, repeats: int = 2) -> dict:
    """Best of ``repeats`` (the machine is shared); time includes graph building and residuals."""
    dt = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = adjust_frame_block(block, opts)
        dt = min(dt, time.perf_counter() - t0)
    return {"time_s": dt, "solve_s": r.solve_s, "rmse_px": rms_px(r.obs_residual_px[r.obs_used]), "iterations": r.iterations,
            "stages": [s.loss for s in r.stages], "centres": r.centre_enu}  # fmt: skip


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
    t0 = time.perf_counter()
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
            t0 = time.perf_counter()  # problem construction counts, as GTSAM's graph building does
            ba = pycolmap.create_pose_prior_bundle_adjuster(opts, prior_opts, config, pps, rec)
            ba.solve()
            used_priors = True
        except (AttributeError, TypeError, RuntimeError, ValueError) as exc:
            print(f"pycolmap pose priors unavailable ({exc}); plain BA with a fixed gauge")
            rec = pycolmap.Reconstruction(str(folder))
            config = pycolmap.BundleAdjustmentConfig()
            for image_id in rec.reg_image_ids():
                config.add_image(image_id)
    if not used_priors:
        config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
        t0 = time.perf_counter()
        ba = pycolmap.create_default_bundle_adjuster(opts, config, rec)
        ba.solve()
    dt = time.perf_counter() - t0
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
        "rmse_px": rms_px(np.array(err)),
        "pose_priors": used_priors,
        "centres": cen,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=Path("benchmarks/uav_speed.json"))
    ap.add_argument("--threads", type=int, default=1, help="Ceres threads for pycolmap (default 1)")
    args = ap.parse_args()
    block, true_centres, _ = make_problem()
    info = {"images": block.n_images, "points": block.n_points, "observations": int(block.obs_image.size),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "python": platform.python_version()}  # fmt: skip
    print(
        f"problem: {info['images']} images, {info['points']} points, {info['observations']} observations, GPS priors"
    )
    rows = {}
    l2 = FrameAdjustOptions(robust=RobustLoss.NONE)
    adjust_frame_block(block, l2)  # warm-up (TBB pools, allocator)
    rows["gtsam_l2_metis"] = run_gtsam(block, replace(l2, ordering="METIS"))
    rows["gtsam_l2_colamd"] = run_gtsam(block, replace(l2, ordering="COLAMD"))
    rows["gtsam_huber_schedule"] = run_gtsam(block, FrameAdjustOptions(robust=RobustLoss.HUBER))
    rows["gtsam_tukey_schedule"] = run_gtsam(block, FrameAdjustOptions(robust=RobustLoss.TUKEY))
    try:
        import pycolmap  # noqa: F401
    except ImportError:
        print("pycolmap not installed: GTSAM rows only")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            write_model(block, Path(tmp))
            for name, loss in (("pycolmap_trivial", "TRIVIAL"), ("pycolmap_cauchy", "CAUCHY")):
                runs = [
                    run_pycolmap(block, Path(tmp), loss, args.threads, priors=True)
                    for _ in range(2)
                ]
                rows[name] = min(runs, key=lambda r: r["time_s"])
    for r in rows.values():
        c = r.pop("centres")
        r["centre_rmse_m"] = float(np.sqrt(np.mean(np.sum((c - true_centres) ** 2, axis=1))))
    print(f"{'run':24s} {'time [s]':>9s} {'rmse [px]':>10s} {'centre rmse [m]':>16s}")
    for k, r in rows.items():
        print(f"{k:24s} {r['time_s']:9.3f} {r['rmse_px']:10.4f} {r['centre_rmse_m']:16.4f}")
    ratios = {}
    if "pycolmap_trivial" in rows:
        ratios["l2_metis_vs_pycolmap"] = (
            rows["gtsam_l2_metis"]["time_s"] / rows["pycolmap_trivial"]["time_s"]
        )
        ratios["huber_schedule_vs_pycolmap_cauchy"] = (
            rows["gtsam_huber_schedule"]["time_s"] / rows["pycolmap_cauchy"]["time_s"]
        )
        for k, v in ratios.items():
            print(f"ratio {k}: {v:.2f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps({"problem": info, "runs": rows, "ratios": ratios}, indent=2) + "\n"
    )


if __name__ == "__main__":
    main()

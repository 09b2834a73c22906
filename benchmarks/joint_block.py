"""Joint satellite + UAV graph (issue 6): UAV-derived control for the satellite bias.

Scenario (simulated, known truth): a ZY-3-like block (2 triplet scenes per pass: 6 RPC images,
affine bias, a few GCPs far apart: ``--sat-gcps``) and a UAV survey over a 1 km patch of it: a
grid of nadir frame cameras at 300 m (4000 × 3000 px, f = 3000 px, ~10 cm GSD) with RTK-grade
GPS (5 cm / 10 cm) and three UAV GCPs (2 cm / 5 cm), observing ``--patch-points`` ground points
that the satellite images see too (true projections through the TRUE sensor models + 0.3 px
noise, like the simulator's other observations). Satellite check points: the simulator's.

Cases, satellite check RMSE (px, measured − projection of the surveyed check point through the
adjusted model) and the mean sigma of the shift parameters (px):

* no UAV: the satellite block with its own GCPs only;
* UAV points exported as fixed GCPs: UAV-only solve, its points as satellite priors of 1 mm;
* marginal priors: the same with the UAV's marginal sigmas (the two-step shortcut);
* joint: ONE linear system per Gauss–Newton iteration (:func:`blockgraph.graphs.joint_block.solve_joint`),
  L2 (as the other cases) and robust (its default: L2 → Huber → Tukey on both parts).

All satellite solves of that table are L2 with a weak 5 px prior on every bias parameter (the
block without the UAV is otherwise not determined for an affine bias with few GCPs).

Blunders (second table per grade, ``--blunder-sat-gcps`` satellite GCPs, default 4: with 2 a bad
satellite GCP is not identifiable, the affine bias absorbs it): :func:`inject_blunders` puts
20–50 px (random direction) on 3 % of the satellite observations of points without a satellite
GCP prior, a 10 m GPS jump (6 m east, 8 m up) on one UAV image, 1 m (horizontal) on one UAV GCP
(RTK grade; the consumer grade has none) and 30 m (horizontal) on the best-observed satellite
GCP. Joint L2 vs robust (and the satellite engine alone, robust), clean vs blundered: satellite
check RMSE and outlier flags (found / injected, and other flags). L2 flags use the same rule as
Tukey's (whitened norm > 4.685).

Seeds (third table per grade, ``--seeds``, default 1,2,3,4,5,7): the first table's cases over
other simulated blocks (other terrain, RPC errors, noise, GCP choice), and how often each
ordering holds; the first two tables are one seed (``--seed``, default 7).

Every joint solve runs its pre-solve consistency check (the UAV vs the satellite-alone positions
of the shared points, :func:`~blockgraph.graphs.joint_block.frame_consistency`); the joint times
include it.

Run: ``python benchmarks/joint_block.py [--out DIR]``; writes ``DIR/joint_block.{json,md}``
(default ``benchmarks/results``, the committed results: pass another ``--out`` for trial runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

from benchmarks._util import machine, record_machine  # noqa: E402
from blockgraph.factors.bias_prior import BiasPrior
from blockgraph.factors.frame import intrinsics_vector, project_points
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.robust import TUKEY_C, RobustLoss, RobustSchedule, RobustStage
from blockgraph.factors.rpc_reprojection import RpcReprojection
from blockgraph.graphs.frame_block import FrameBlock
from blockgraph.graphs.joint_block import (
    JointBlock,
    JointResult,
    marginal_point_priors,
    solve_joint,
)
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.sensors.frame import FrameIntrinsics
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.solvers.adjust import SolverOptions, adjust

RESULTS = Path(__file__).resolve().parent / "results"
BIAS_PRIOR_PX = 5.0
#: UAV grades: GPS sigma (horizontal, vertical) and whether the UAV has its own 3 GCPs
GRADES = {"rtk": ((0.05, 0.1), True), "consumer": ((3.0, 5.0), False)}


def build(seed: int, n_patch: int, n_sat_gcps: int, gps_sigma_m: tuple[float, float] = (0.05, 0.1), with_gcps: bool = True) -> dict[str, Any]:  # fmt: skip
    rng = np.random.default_rng(seed)
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=40, n_check=60, n_tie=500)
    )
    sim = simulate_zy3_block(spec, seed=seed)
    pts0 = sim.points.delivered()
    obs0 = sim.observations.delivered(sim.image_names, list(sim.points.ids))
    frame = SatelliteBlock(sim.rpcs, pts0, obs0).frame
    # the patch: n_patch true ground points in 1 km around a point seen by all six images
    counts = np.bincount(sim.observations.point_index, minlength=sim.points.size)
    j0 = int(np.flatnonzero(counts == counts.max())[0])
    c0 = frame.enu_from_geodetic(sim.points.lon_deg[j0], sim.points.lat_deg[j0], sim.points.h_m[j0])
    en = c0[:2] + rng.uniform(-500, 500, size=(n_patch, 2))
    lon, lat, _ = frame.geodetic_from_enu(np.column_stack([en, np.zeros(n_patch)]))
    for _ in range(3):  # put the points on the terrain (ENU up differs from h slightly)
        h = sim.terrain.height_at(lon, lat)
        xyz = frame.enu_from_geodetic(lon, lat, h)
        xyz[:, :2] = en
        lon, lat, _ = frame.geodetic_from_enu(xyz)
    h = sim.terrain.height_at(lon, lat)
    true_enu = frame.enu_from_geodetic(lon, lat, h)
    names = [f"uav_{q:03d}" for q in range(n_patch)]
    # satellite observations of the patch points: true sensor model + 0.3 px
    img, pid, col, row = [], [], [], []
    for s in sim.scenes:
        c, r = s.true_model.image_from_ground(lon, lat, h)
        e = s.rpc.extent()
        ok = (
            np.isfinite(c)
            & (c > e.col_min + 5)
            & (c < e.col_max - 5)
            & (r > e.row_min + 5)
            & (r < e.row_max - 5)
        )
        for q in np.flatnonzero(ok):
            img.append(s.name)
            pid.append(names[q])
            col.append(c[q] + rng.normal(0, 0.3))
            row.append(r[q] + rng.normal(0, 0.3))
    obs = ImageObservations.concatenate([obs0, ImageObservations(tuple(img), tuple(pid), np.array(col), np.array(row), np.ones(len(img)))])  # fmt: skip
    # keep n_sat_gcps satellite GCPs (spread: farthest-point order), the others are dropped
    gj = np.flatnonzero(pts0.role_mask(PointRole.GCP))
    gxyz = frame.enu_from_geodetic(pts0.lon_deg[gj], pts0.lat_deg[gj], pts0.h_m[gj])
    pick = [int(np.argmax(np.linalg.norm(gxyz[:, :2] - c0[:2], axis=1)))]
    while len(pick) < n_sat_gcps:
        d = np.min(np.linalg.norm(gxyz[:, None, :2] - gxyz[None, pick, :2], axis=2), axis=1)
        pick.append(int(np.argmax(d)))
    keep_gcp = {pts0.ids[gj[q]] for q in pick}
    nan = np.full(n_patch, np.nan)
    pts = GroundPoints(pts0.ids + tuple(names), pts0.roles + (PointRole.TIE,) * n_patch,
                       np.concatenate([pts0.lon_deg, nan]), np.concatenate([pts0.lat_deg, nan]),
                       np.concatenate([pts0.h_m, nan]), np.concatenate([pts0.sigma_xy_m, nan]),
                       np.concatenate([pts0.sigma_h_m, nan]))  # fmt: skip
    block = SatelliteBlock(sim.rpcs, pts, obs)
    prob, info = block.problem(gcp_ids=sorted(keep_gcp))
    prob = prob.replace(bias_prior=BiasPrior.weak(prob.block_dims, BIAS_PRIOR_PX))
    # the UAV block over the patch, in the satellite frame; its points = the problem's points
    cam = FrameIntrinsics(4000, 3000, 3000.0, 3000.0, 1999.5, 1499.5)
    gx, gy = np.meshgrid(np.arange(-375, 376, 150.0), np.arange(-375, 376, 150.0))
    centres = np.column_stack(
        [
            c0[0] + gx.ravel(),
            c0[1] + gy.ravel(),
            np.full(gx.size, np.median(true_enu[:, 2]) + 300.0),
        ]
    )
    n_i = centres.shape[0]
    rot = np.repeat(np.diag([1.0, -1.0, -1.0])[None], n_i, axis=0)
    jmap = {n: j for j, n in enumerate(prob.point_names)}
    jp = np.array([jmap[n] for n in names])
    k_img, k_pt, k_uv = [], [], []
    qv = intrinsics_vector(cam)
    for i in range(n_i):
        uv, z = project_points(np.repeat(rot[i][None], n_patch, 0), np.repeat(centres[i][None], n_patch, 0),
                               true_enu, np.repeat(qv[None], n_patch, 0))  # fmt: skip
        ok = (z > 0) & (uv[:, 0] > 0) & (uv[:, 0] < 3999) & (uv[:, 1] > 0) & (uv[:, 1] < 2999)
        for q in np.flatnonzero(ok):
            k_img.append(i)
            k_pt.append(jp[q])
            k_uv.append(uv[q] + rng.normal(0, 0.5, 2))
    n_j = prob.n_points
    roles = [PointRole.TIE] * n_j
    control = np.full((n_j, 3), np.nan)
    uav_gcps = jp[np.argsort(np.linalg.norm(true_enu[:, :2] - c0[:2] - [300, 300], axis=1))[:1].tolist()
                  + np.argsort(np.linalg.norm(true_enu[:, :2] - c0[:2] - [-300, 200], axis=1))[:1].tolist()
                  + np.argsort(np.linalg.norm(true_enu[:, :2] - c0[:2] - [100, -350], axis=1))[:1].tolist()]  # fmt: skip
    for j in uav_gcps if with_gcps else []:
        roles[j] = PointRole.GCP
        control[j] = true_enu[list(jp).index(j)] + rng.normal(0, [0.02, 0.02, 0.05])
    p_init = prob.points_enu0.copy()
    p_init[jp] = true_enu + rng.normal(0, 0.5, true_enu.shape)
    uav = FrameBlock(
        frame=prob.frame, image_names=tuple(f"uav_img_{i:02d}" for i in range(n_i)), cameras=(cam,),
        camera_index=np.zeros(n_i, np.int64), world_from_cam_rotation=rot,
        centre_enu=centres + rng.normal(0, 0.5, centres.shape), point_names=prob.point_names,
        point_roles=tuple(roles), points_enu=p_init, control_enu=control,
        control_sigma_h_m=np.full(n_j, 0.02), control_sigma_v_m=np.full(n_j, 0.05),
        obs_image=np.array(k_img), obs_point=np.array(k_pt), obs_uv_px=np.array(k_uv),
        obs_sigma_px=np.full(len(k_img), 0.5), gps_enu=centres + rng.normal(0, [gps_sigma_m[0], gps_sigma_m[0], gps_sigma_m[1]], centres.shape),
        gps_sigma_h_m=np.full(n_i, gps_sigma_m[0]), gps_sigma_v_m=np.full(n_i, gps_sigma_m[1]),
    )  # fmt: skip
    return {"sim": sim, "block": block, "info": info, "problem": prob, "uav": uav, "patch": jp,
            "true_patch_enu": true_enu, "n_uav_obs": len(k_img)}  # fmt: skip


def check_rmse(d: dict[str, Any], theta: np.ndarray) -> float:
    """Radial RMSE (px) of the check observations: measured − (RPC(surveyed) + bias(theta))."""
    block, prob = d["block"], d["problem"]
    o, pts = block.observations, block.points
    chk = np.array([pts.roles[int(pts.index_of([p])[0])] is PointRole.CHECK for p in o.point])
    ks = np.flatnonzero(chk)
    names = sorted({o.point[k] for k in ks})
    loc = {n: q for q, n in enumerate(names)}
    j = pts.index_of(names)
    xyz = block.frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
    ro = prob.observations
    img = {im.name: q for q, im in enumerate(ro.images)}
    chk_obs = RpcReprojection(ro.frame, ro.images, ro.groups, np.array([img[o.image[k]] for k in ks]),
                              np.array([loc[o.point[k]] for k in ks]), np.column_stack([o.col[ks], o.row[ks]]),
                              o.sigma_px[ks])  # fmt: skip
    off = np.concatenate([[0], np.cumsum(prob.block_dims)]).astype(int)
    r = chk_obs.residual_px(xyz, [theta[off[g] : off[g + 1]] for g in range(len(prob.block_dims))])
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def inject_blunders(d: dict[str, Any], seed: int = 11, tie_fraction: float = 0.03, tie_px: tuple[float, float] = (20.0, 50.0),
                    gps_jump_m: tuple[float, float, float] = (6.0, 0.0, 8.0), uav_gcp_m: float = 1.0,
                    sat_gcp_m: float = 30.0) -> tuple[dict[str, Any], dict[str, np.ndarray]]:  # fmt: skip
    """A copy of scenario ``d`` with blunders, and where they are (see the module docstring).

    Returns ``(d', truth)``; ``truth``: ``rpc_rows`` (satellite observation rows), ``gps`` (UAV
    image), ``uav_gcp`` (UAV point; empty without UAV GCPs), ``sat_gcp`` (satellite GCP prior
    row: the one whose point has the most satellite rays).
    """
    rng = np.random.default_rng(seed)
    prob, uav = d["problem"], d["uav"]
    o = prob.observations
    ctrl = np.zeros(prob.n_points, dtype=bool)
    if prob.gcp is not None:
        ctrl[prob.gcp.point_index] = True
    cand = np.flatnonzero(~ctrl[o.point_index])
    rows = np.sort(rng.choice(cand, size=max(1, round(tie_fraction * o.size)), replace=False))
    ang = rng.uniform(0.0, 2.0 * np.pi, rows.size)
    uv = o.uv_px.copy()
    uv[rows] += rng.uniform(*tie_px, rows.size)[:, None] * np.column_stack(
        [np.cos(ang), np.sin(ang)]
    )
    prob = prob.replace(observations=dataclasses.replace(o, uv_px=uv))
    truth: dict[str, np.ndarray] = {"rpc_rows": rows, "sat_gcp": np.zeros(0, np.int64)}
    g = prob.gcp
    if sat_gcp_m and g is not None and g.size:
        rays = np.bincount(o.point_index, minlength=prob.n_points)[g.point_index]
        q = int(np.argmax(rays))
        xyz = g.points_enu.copy()
        xyz[q, :2] += sat_gcp_m / np.sqrt(2.0)
        prob = prob.replace(gcp=GroundPrior(g.point_index, xyz, g.sigma_xy_m, g.sigma_h_m))
        truth["sat_gcp"] = np.array([q])
    i = uav.n_images // 2
    gps = uav.gps_enu.copy()
    gps[i] += np.asarray(gps_jump_m, dtype=float)
    truth["gps"] = np.array([i])
    control = uav.control_enu.copy()
    truth["uav_gcp"] = np.zeros(0, np.int64)
    if uav_gcp_m and uav.gcp_mask.any():
        j = int(np.flatnonzero(uav.gcp_mask)[0])
        control[j, :2] += uav_gcp_m / np.sqrt(2.0)
        truth["uav_gcp"] = np.array([j])
    uav = dataclasses.replace(uav, gps_enu=gps, control_enu=control)
    return dict(d, problem=prob, uav=uav), truth


def flag_summary(jr: JointResult, truth: dict[str, np.ndarray], point_index: np.ndarray | None = None) -> dict[str, Any]:  # fmt: skip
    """Per family: injected blunders found, injected, and other (false) flags; with the satellite
    observations' ``point_index``, also how many of the other RPC flags are on a point that has
    a blundered observation (its other rays: with 2–3 rays the blunder is not attributable)."""
    out: dict[str, Any] = {}
    for name, flags, key in (("rpc", jr.rpc_outliers, "rpc_rows"), ("gps", jr.gps_outliers, "gps"),
                             ("uav_gcp", jr.uav_gcp_outliers, "uav_gcp"), ("sat_gcp", jr.sat_gcp_outliers, "sat_gcp"),
                             ("uav_obs", jr.uav_obs_outliers, None)):  # fmt: skip
        bad = truth.get(key, np.zeros(0, np.int64)) if key else np.zeros(0, np.int64)
        hit = int(np.count_nonzero(flags[bad])) if bad.size else 0
        out[name] = {
            "found": hit,
            "injected": int(bad.size),
            "other": int(np.count_nonzero(flags)) - hit,
        }
    if point_index is not None:
        bad = truth.get("rpc_rows", np.zeros(0, np.int64))
        other = np.flatnonzero(jr.rpc_outliers)
        other = other[~np.isin(other, bad)]
        out["rpc"]["other_on_blundered_points"] = int(
            np.count_nonzero(np.isin(point_index[other], point_index[bad]))
        )
    return out


def run_blunders(seed: int, n_patch: int, n_sat_gcps: int, grade: str) -> dict[str, Any]:
    """Joint L2 vs robust on the clean and the blundered scenario (see the module docstring)."""
    d = build(seed, n_patch, n_sat_gcps, *GRADES[grade])
    db, truth = inject_blunders(d)
    l2 = RobustSchedule((RobustStage(RobustLoss.L2),), outlier_threshold=TUKEY_C)
    rows = []
    for data, label in ((d, "clean"), (db, "blundered")):
        for rob, rname in ((l2, "L2"), (None, "robust")):
            t = time.perf_counter()
            jr = solve_joint(JointBlock(data["problem"], data["uav"]), robust=rob)
            t = time.perf_counter() - t
            fl = flag_summary(
                jr, truth if label == "blundered" else {}, data["problem"].observations.point_index
            )
            rows.append({"data": label, "solve": rname, "check_rmse_px": check_rmse(data, jr.theta), "flags": fl,
                         "iterations": jr.iterations, "converged": jr.converged, "time_s": t,
                         "mean_shift_sigma_px": float(np.mean(np.sqrt(np.diag(jr.bias_covariance))))})  # fmt: skip
            print(f"{grade:8s} {label:9s} {rname:6s} check RMSE {rows[-1]['check_rmse_px']:.3f} px, {jr.iterations} it, {t:.2f} s, flags {fl}", flush=True)  # fmt: skip
            if label == "blundered" and rob is None:
                gps_norm = float(jr.gps_norms[truth["gps"][0]])
        # the satellite engine alone on the same satellite problem (its default robust schedule)
        t = time.perf_counter()
        a = adjust(data["problem"], SolverOptions(scale_covariance=False))
        t = time.perf_counter() - t
        bad, g = truth.get("rpc_rows") if label == "blundered" else None, a.gcp_outliers
        sg = truth["sat_gcp"] if label == "blundered" else np.zeros(0, np.int64)
        pi = data["problem"].observations.point_index
        other = np.flatnonzero(a.outliers)
        other = other[~np.isin(other, bad)] if bad is not None else other
        fl = {"rpc": {"found": int(a.outliers[bad].sum()) if bad is not None else 0, "injected": 0 if bad is None else int(bad.size),
                      "other": int(other.size),
                      "other_on_blundered_points": int(np.isin(pi[other], pi[bad]).sum()) if bad is not None else 0},
              "sat_gcp": {"found": int(g[sg].sum()), "injected": int(sg.size), "other": int(g.sum() - g[sg].sum())}}  # fmt: skip
        rows.append({"data": label, "solve": "satellite engine alone (adjust, robust)", "check_rmse_px": check_rmse(data, np.concatenate(a.thetas)),
                     "flags": fl, "iterations": a.iterations, "converged": a.termination.converged, "time_s": t})  # fmt: skip
        print(f"{grade:8s} {label:9s} sat-only check RMSE {rows[-1]['check_rmse_px']:.3f} px, flags {fl}", flush=True)  # fmt: skip
    return {
        "satellite_gcps": n_sat_gcps,
        "injected": {k: int(v.size) for k, v in truth.items()},
        "gps_jump_whitened_norm": gps_norm,
        "gps_sigma_m": GRADES[grade][0],
        "rows": rows,
    }


def _with_priors(prob: Any, extra: GroundPrior) -> Any:
    g = prob.gcp
    if g is None or not g.size:
        return prob.replace(gcp=extra)
    return prob.replace(gcp=GroundPrior(np.concatenate([g.point_index, extra.point_index]),
                                        np.concatenate([g.points_enu, extra.points_enu]),
                                        np.concatenate([g.sigma_xy_m, extra.sigma_xy_m]),
                                        np.concatenate([g.sigma_h_m, extra.sigma_h_m])))  # fmt: skip


def run(seed: int, n_patch: int, n_sat_gcps: int, grade: str = "rtk", blunder_sat_gcps: int | None = 4,
        seeds: tuple[int, ...] = ()) -> dict[str, Any]:  # fmt: skip
    t0 = time.perf_counter()
    m0 = machine()
    d = build(seed, n_patch, n_sat_gcps, *GRADES[grade])
    rows, jb, jr, jrr = run_cases(d)
    uav = d["uav"]
    seen = jb.shared_points
    true = {int(j): d["true_patch_enu"][q] for q, j in enumerate(d["patch"])}
    err = np.linalg.norm(jr.points_enu[seen] - np.array([true[int(j)] for j in seen]), axis=1)
    return {
        "benchmark": "joint_block",
        "machine": m0,
        "scenario": {
            "satellite_images": len(d["sim"].scenes),
            "satellite_gcps": n_sat_gcps,
            "patch_points": n_patch,
            "uav_images": uav.n_images,
            "uav_observations": d["n_uav_obs"],
            "bias_prior_px": BIAS_PRIOR_PX,
            "uav_grade": grade,
            "uav_gps_sigma_m": GRADES[grade][0],
            "uav_gcps": GRADES[grade][1],
            "seed": seed,
        },  # fmt: skip
        "cases": rows,
        "joint": {
            "iterations": jr.iterations,
            "converged": jr.converged,
            "shared_points": int(seen.size),
            "patch_point_rmse_vs_truth_m": float(np.sqrt(np.mean(err**2))),
            "robust_iterations": jrr.iterations,
            "robust_flags": jrr.n_outliers,
            "consistency": _consistency_dict(jr),
        },  # fmt: skip
        "blunders": None
        if blunder_sat_gcps is None
        else run_blunders(seed, n_patch, blunder_sat_gcps, grade),
        "seeds": run_seeds(seeds, n_patch, n_sat_gcps, grade) if seeds else None,
        "total_s": time.perf_counter() - t0,
    }


def _consistency_dict(jr: JointResult) -> dict[str, Any] | None:
    c = jr.consistency
    if c is None:
        return None
    return {"level": c.level, "reference": c.reference, "n_points": c.n_points,
            "median_offset_enu_m": c.median_offset_enu.tolist(), "z_enu": c.z_enu.tolist()}  # fmt: skip


#: the case labels of :func:`run_cases`, in order, and their short names in the seed table
CASES = (
    ("no UAV (satellite GCPs only)", "no UAV"),
    ("UAV points exported as fixed GCPs (1 mm)", "fixed GCPs"),
    ("UAV marginal priors (two-step)", "marginal"),
    ("joint graph (one linear system)", "joint"),
    ("joint graph, robust (L2 → Huber → Tukey)", "joint robust"),
)


#: check RMSEs closer than this (px) count as equal in the seed table's orderings (with RTK
#: control the fixed, marginal and joint cases agree to < 0.01 px)
SAME_PX = 0.01


def run_seeds(seeds: tuple[int, ...], n_patch: int, n_sat_gcps: int, grade: str) -> dict[str, Any]:
    """The cases of :func:`run_cases` per seed, and in how many seeds each ordering holds."""
    per: list[dict[str, Any]] = []
    for seed in seeds:
        rows, _, jr, _ = run_cases(build(seed, n_patch, n_sat_gcps, *GRADES[grade]), verbose=False)
        rm = {short: r["check_rmse_px"] for (_, short), r in zip(CASES, rows, strict=True)}
        per.append({"seed": seed, "check_rmse_px": rm, "consistency": _consistency_dict(jr)})
        print(f"{grade:8s} seed {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in rm.items()), flush=True)  # fmt: skip
    n = len(per)

    def held(a: str, b: str) -> int:  # a's check RMSE above b's by more than SAME_PX
        return sum(p["check_rmse_px"][a] > p["check_rmse_px"][b] + SAME_PX for p in per)

    count = {
        "fixed GCPs worse than no UAV": held("fixed GCPs", "no UAV"),
        "joint (L2) better than no UAV": held("no UAV", "joint"),
        "joint (L2) better than fixed GCPs": held("fixed GCPs", "joint"),
        "joint (L2) better than marginal priors": held("marginal", "joint"),
    }
    return {"seeds": list(seeds), "per_seed": per, "orderings_held": count, "n": n}


def run_cases(d: dict[str, Any], verbose: bool = True) -> tuple[list[dict[str, Any]], JointBlock, JointResult, JointResult]:  # fmt: skip
    """The first table's cases on scenario ``d``; rows, the joint block, its L2 and robust results."""
    prob, uav, jp = d["problem"], d["uav"], d["patch"]
    # a-priori covariances (sigma0 = 1) everywhere, as the joint graph's marginals
    opts = SolverOptions(robust=RobustSchedule.none(), scale_covariance=False)
    shift = [q for q, n in enumerate(prob.param_names) if n.endswith(("a0", "b0"))]
    rows: list[dict[str, Any]] = []

    def add(case: str, theta: np.ndarray, cov: np.ndarray, t: float) -> None:
        sig = np.sqrt(np.diag(cov))[shift] if cov.size else np.full(len(shift), np.nan)
        rows.append({"case": case, "check_rmse_px": check_rmse(d, theta), "mean_shift_sigma_px": float(np.mean(sig)), "time_s": t})  # fmt: skip
        if verbose:
            print(f"{case:40s} check RMSE {rows[-1]['check_rmse_px']:.3f} px, shift sigma {rows[-1]['mean_shift_sigma_px']:.3f} px", flush=True)  # fmt: skip

    t = time.perf_counter()
    r = adjust(prob, opts)
    add(
        "no UAV (satellite GCPs only)",
        np.concatenate(r.thetas),
        r.bias_covariance,
        time.perf_counter() - t,
    )
    for case, fixed in (
        ("UAV points exported as fixed GCPs (1 mm)", 1e-3),
        ("UAV marginal priors (two-step)", None),
    ):
        t = time.perf_counter()
        pri = marginal_point_priors(uav, jp, fixed_sigma_m=fixed)
        r = adjust(_with_priors(prob, pri), opts)
        add(case, np.concatenate(r.thetas), r.bias_covariance, time.perf_counter() - t)
    t = time.perf_counter()
    jb = JointBlock(prob, uav)
    jr = solve_joint(jb, robust=RobustSchedule.none())
    add("joint graph (one linear system)", jr.theta, jr.bias_covariance, time.perf_counter() - t)
    t = time.perf_counter()
    jrr = solve_joint(jb)
    add("joint graph, robust (L2 → Huber → Tukey)", jrr.theta, jrr.bias_covariance, time.perf_counter() - t)  # fmt: skip
    assert [r["case"] for r in rows] == [c for c, _ in CASES]
    return rows, jb, jr, jrr


def markdown(res: dict[str, Any]) -> str:
    s = res["scenario"]
    lines = [f"Joint satellite + UAV ({s['uav_grade']} UAV: GPS {s['uav_gps_sigma_m'][0]} / {s['uav_gps_sigma_m'][1]} m, UAV GCPs {s['uav_gcps']}): {s['satellite_images']} RPC images ({s['satellite_gcps']} satellite GCPs, "
             f"weak {s['bias_prior_px']:.0f} px bias prior), UAV {s['uav_images']} images over {s['patch_points']} patch points; one simulated block (seed {s['seed']}; other seeds below)",
             "", "| case | satellite check RMSE (px) | mean shift sigma (px) |", "|---|---:|---:|"]  # fmt: skip
    for r in res["cases"]:
        lines.append(f"| {r['case']} | {r['check_rmse_px']:.3f} | {r['mean_shift_sigma_px']:.3f} |")
    j = res["joint"]
    lines.append("")
    lines.append(f"joint: {j['iterations']} Gauss-Newton iterations, converged {j['converged']}; "
                 f"{j['shared_points']} UAV-observed shared points vs truth {j['patch_point_rmse_vs_truth_m']:.3f} m RMS; "
                 f"robust: {j['robust_iterations']} iterations over 3 stages, flags {j['robust_flags']}")  # fmt: skip
    b = res.get("blunders")
    if b:
        inj = b["injected"]
        lines += ["", f"Blunders ({b['satellite_gcps']} satellite GCPs; injected: {inj['rpc_rows']} satellite observations at 20–50 px, "
                  f"{inj['gps']} GPS jump of 10 m, {inj['uav_gcp']} UAV GCP off by 1 m, {inj['sat_gcp']} satellite GCP off by 30 m). "
                  "Flags: found / injected (+ other flags); L2 flagged by the same norm rule (> 4.685)",
                  "", "| data | solve | satellite check RMSE (px) | satellite obs | GPS | UAV GCP | satellite GCP | UAV obs flagged | iterations | time (s) |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
        for r in b["rows"]:
            f = r["flags"]

            def c(name: str, f: dict[str, Any] = f) -> str:
                extra = (
                    f"; {f[name]['other_on_blundered_points']} on blundered points"
                    if f[name].get("other_on_blundered_points")
                    else ""
                )
                return f"{f[name]['found']} / {f[name]['injected']} (+{f[name]['other']}{extra})"

            def u(name: str, f: dict[str, Any] = f) -> str:
                return c(name) if name in f else "—"

            lines.append(f"| {r['data']} | {r['solve']} | {r['check_rmse_px']:.3f} | {c('rpc')} | {u('gps')} | {u('uav_gcp')} | {c('sat_gcp')} | "
                         f"{f['uav_obs']['other'] if 'uav_obs' in f else '—'} | {r['iterations']} | {r['time_s']:.2f} |")  # fmt: skip
        lines.append("")
        lines.append(f"The GPS jump's whitened norm after the robust joint solve: {b['gps_jump_whitened_norm']:.1f} "
                     f"(GPS sigma {b['gps_sigma_m'][0]} / {b['gps_sigma_m'][1]} m; an outlier above 4.685). "
                     "Other satellite flags on a clean block: rays of 3-ray tie points that Tukey prefers to reject "
                     "(the satellite engine alone flags them too); 'on blundered points': the other rays of a point "
                     "with a blunder (with 2–3 rays not attributable).")  # fmt: skip
    sd = res.get("seeds")
    if sd:
        lines += ["", f"Seeds ({s['uav_grade']} UAV, the first table's cases): satellite check RMSE (px)", "",
                  "| seed | " + " | ".join(short for _, short in CASES) + " | consistency check |",
                  "|---:|" + "---:|" * len(CASES) + "---|"]  # fmt: skip
        for p in sd["per_seed"]:
            k = p["consistency"]
            if k is None:
                cons = "—"
            elif k["reference"] == "satellite alone":
                cons = f"{k['level']} (max {max(k['z_enu']):.1f} sigma)"
            else:
                cons = f"{k['level']} ({k['reference']})"
            lines.append(f"| {p['seed']} | " + " | ".join(f"{p['check_rmse_px'][short]:.3f}" for _, short in CASES) + f" | {cons} |")  # fmt: skip
        lines += ["", f"Orderings (check RMSE differing by more than {SAME_PX} px) held in: "
                  + "; ".join(f"{k}: {v} of {sd['n']} seeds" for k, v in sd["orderings_held"].items()) + "."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--patch-points", type=int, default=120)
    ap.add_argument("--sat-gcps", type=int, default=2)
    ap.add_argument("--blunder-sat-gcps", type=int, default=4, help="satellite GCPs of the blunder table (0: skip it)")  # fmt: skip
    ap.add_argument("--seeds", default="1,2,3,4,5,7", help="seeds of the seed table, comma-separated ('': skip it)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=RESULTS, help=f"output directory (default {RESULTS}: the committed results)")  # fmt: skip
    a = ap.parse_args(argv)
    try:
        seeds = tuple(int(x) for x in a.seeds.split(",") if x.strip())
    except ValueError:
        ap.error(f"--seeds: comma-separated integers, got {a.seeds!r}")
    record_machine()  # (printed; each grade's result records the block at its own start)
    res = {grade: run(a.seed, a.patch_points, a.sat_gcps, grade, a.blunder_sat_gcps or None, seeds) for grade in GRADES}  # fmt: skip
    out: Path = a.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "joint_block.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    md = "\n".join(markdown(r) for r in res.values())
    (out / "joint_block.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

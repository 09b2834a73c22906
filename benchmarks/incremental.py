"""Incremental GCPs (issue 6): iSAM2 session update vs batch re-solve on a 20-scene ZY-3-like block.

Block: ``Zy3BlockSpec(scenes_per_pass=(7, 13))`` — 20 scenes × 3 views = 60 RPC images, 10k tie
points, ~32k observations, affine bias per image. The session starts from the batch solution with
``--base`` GCPs; then 1, 5 and 20 further GCPs (with their image observations) are added by
:meth:`AdjustmentSession.add_gcps` and compared with a batch re-solve of the grown problem:

* ``update_s``: the session's own timing of the update (iSAM2 + numpy, as ``blockgraph update``'s
  ``timing.update_s``); ``update_call_s``: the wall time of the ``add_gcps`` call (its input
  checks too); ``update_result_s``: the ``result(covariance=False)`` after it (residuals,
  weights, flags: what a user reads after the update);
* ``batch_s``: :func:`blockgraph.solvers.adjust.adjust` with the default options (the run the
  update replaces, timed in the same process), of which ``batch_result_s`` assembles its result;
* like for like: ``ratio = (batch_s - batch_result_s) / update_call_s`` (input checks and solve,
  no result on either side); ``ratio_with_result = batch_s / (update_call_s + update_result_s)``
  (each to its result); ``ratio_with_assembly`` adds the batch's problem assembly (selection and
  forward intersection of the grown block) to the latter; ``ratio_update_s = batch_s /
  update_s`` is the figure earlier versions called ``ratio`` (it set the update's solve against
  the batch's solve and result: found in review). All the best of ``REPEATS`` runs (the
  machine's load varies by 1.5x between minutes);
* accuracy against one well-defined reference (:func:`reference`): the grown block's final robust
  loss minimised by the batch engine (Schur LM) warm-started from the previous optimum (the
  session's start), to ``stage_ftol=1e-12`` — the local minimum the update is meant to reach.
  The batch re-solve from scratch (L2 → Huber → Tukey from the delivered coordinates; it stops
  at a relative cost change of 1e-5) is compared with it too (``batch_vs_reference``): with a
  redescending loss it can end in another local minimum.
  Reported: max |Δ| of every bias-corrected projection (residual) and of every point, over the
  *determined, unambiguous* points and over all; max |Δθ|; whether the outlier flags agree. A
  point is *undetermined* when fewer than two of its rays keep a robust weight > 1e-3 in either
  solution and it has no prior, *ambiguous* when one of its rays' weights differs by > 0.1
  between the two solutions (another local minimum of that point); both counts are reported;
* ``long_*``: the same update with a 100-iteration budget and ``tol_px=1e-5`` (convergence);
* blunder: one added GCP surveyed 30 m off: is its prior flagged after the update, and in batch?

Run: ``python benchmarks/incremental.py [--quick] [--base N] [--seed N] [--out DIR]``; the default
run writes ``benchmarks/results/incremental.{json,md}``, ``--quick`` ``incremental_quick.*``, other
``--base`` / ``--seed`` values add ``_baseN`` / ``_seedN`` to the name (the committed results are
only replaced by a default run).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

import blockgraph.solvers.adjust as adjust_mod  # noqa: E402
from benchmarks._util import (  # noqa: E402
    THREAD_NOTE_OPENBLAS,
    add_out_arg,
    machine_line,
    out_dir,
    positive_int,
    record_machine,
)
from blockgraph.factors.robust import RobustSchedule  # noqa: E402
from blockgraph.graphs.observations import PointRole  # noqa: E402
from blockgraph.graphs.satellite_block import SatelliteBlock  # noqa: E402
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block  # noqa: E402
from blockgraph.solvers.adjust import SolverOptions, adjust  # noqa: E402
from blockgraph.solvers.incremental import AdjustmentSession  # noqa: E402
from blockgraph.solvers.lm import LMOptions  # noqa: E402

DEFAULT_BASE, DEFAULT_SEED = 30, 5
LONG_ITERATIONS = 100  # budget of the second, long update (tol 1e-5 px)
REPEATS = 3  # update and batch each timed this many times (fresh session / same problem): the best


@contextlib.contextmanager
def timed_calls(module: Any, name: str) -> Any:
    """While it runs, the duration of each call of ``module.name`` (looked up at call time, e.g.
    :func:`blockgraph.solvers.adjust.assemble_result`, the batch's result assembly) is appended
    to the yielded list."""
    real, times = getattr(module, name), []

    def timed(*a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        try:
            return real(*a, **k)
        finally:
            times.append(time.perf_counter() - t)

    setattr(module, name, timed)
    try:
        yield times
    finally:
        setattr(module, name, real)


def new_gcp_args(block: SatelliteBlock, names: list[str], blunder_m: float = 0.0) -> dict[str, Any]:
    o, pts = block.observations, block.points
    want = set(names)
    sel = np.array([p in want for p in o.point])
    j = pts.index_of(names)
    xyz = block.frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
    xyz[:, 0] += blunder_m
    return dict(
        names=names, points_enu=xyz, sigma_xy_m=0.5, sigma_h_m=1.0,
        image_index=[block.image_names.index(i) for i in np.array(o.image)[sel]],
        obs_point_names=list(np.array(o.point)[sel]),
        uv_px=np.column_stack([o.col[sel], o.row[sel]]), sigma_px=o.sigma_px[sel],
    )  # fmt: skip


def compare(points_a: Any, names_a: Any, res_a: Any, prob_a: Any, ref: Any, prob_ref: Any) -> dict[str, Any]:  # fmt: skip
    """Differences of solution A (session arrays or a batch result) to the reference batch result."""
    idx = {n: j for j, n in enumerate(names_a)}
    so, ro = prob_a.observations, prob_ref.observations
    pos = {
        (int(i), int(j)): k
        for k, (i, j) in enumerate(zip(so.image_index, so.point_index, strict=True))
    }
    ks = np.array([pos[(int(i), idx[prob_ref.point_names[int(j)]])]
                   for i, j in zip(ro.image_index, ro.point_index, strict=True)])  # fmt: skip
    order = np.array([idx[n] for n in ref.point_names])
    inl = (ref.weights > 1e-3) & (res_a.weights[ks] > 1e-3)
    det = np.bincount(ro.point_index, inl, prob_ref.n_points) >= 2
    if prob_ref.gcp is not None:
        det[prob_ref.gcp.point_index] = True
    # ambiguous: a ray whose robust weight differs by > 0.1 between the two solutions (another
    # local minimum of that point, or one still creeping towards rejecting a ray)
    amb_k = np.abs(ref.weights - res_a.weights[ks]) > 0.1
    amb = np.bincount(ro.point_index, amb_k, prob_ref.n_points) > 0
    undet = ~det
    det = det & ~amb
    dpx = np.abs(res_a.residuals_px[ks] - ref.residuals_px)
    dm = np.linalg.norm(points_a[order] - ref.points_enu, axis=1)
    okk = det[ro.point_index]
    return {
        "max_proj_px": float(np.nanmax(dpx[okk])),
        "max_point_m": float(np.max(dm[det])),
        "max_theta_px": float(
            np.max(np.abs(np.concatenate(res_a.thetas) - np.concatenate(ref.thetas)))
        ),
        "points_over_1mm": int(np.sum(dm[det] > 1e-3)),
        "obs_over_001px": int(np.sum(np.nanmax(dpx[okk], axis=1) > 0.01)),
        "undetermined_points": int(undet.sum()),
        "ambiguous_points": int((amb & ~undet).sum()),
        "max_proj_px_all": float(np.nanmax(dpx)),
        "max_point_m_all": float(np.max(dm)),
        "outlier_flags_equal": bool(np.array_equal(res_a.outliers[ks], ref.outliers)),
        "outlier_flags_differ": int(np.sum(res_a.outliers[ks] != ref.outliers)),
        "gcp_outliers": int(res_a.gcp_outliers.sum()),
        "ref_gcp_outliers": int(ref.gcp_outliers.sum()),
    }


def reference(prob2: Any, opts: SolverOptions, prev_theta: Any, prev_points: dict[str, Any], batch: Any) -> Any:  # fmt: skip
    """The well-defined problem both must solve: the grown block's final robust loss minimised by
    the batch engine (:func:`adjust`, Schur LM) from the previous optimum (the session's start;
    a new point from the batch re-solve's value), to tight convergence (``stage_ftol=1e-12``,
    up to 200 LM iterations). The batch re-solve from scratch runs the whole L2 → Huber → Tukey
    schedule from the delivered coordinates and may end in another local minimum for points
    whose robust weights are ambiguous (a ray near the Tukey threshold); it is compared with
    this reference too (``batch_vs_reference``)."""
    bidx = {n: j for j, n in enumerate(prob2.point_names)}
    p0 = np.array([prev_points.get(n, batch.points_enu[bidx[n]]) for n in prob2.point_names])
    th0 = np.split(np.asarray(prev_theta), np.cumsum(prob2.block_dims)[:-1])
    tight = SolverOptions(robust=RobustSchedule((opts.robust.final,)), compute_covariance=False,
                          stage_ftol=1e-12, lm=LMOptions(max_iterations=200, ftol=1e-12, xtol=1e-12))  # fmt: skip
    return adjust(prob2.replace(points_enu0=p0, thetas0=th0), tight)


def run(quick: bool, base: int, seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,) if quick else (7, 13),
        observations=ObservationSpec(n_gcp=60, n_check=50, n_tie=600 if quick else 10000),
    )
    sim = simulate_zy3_block(spec, seed=seed)
    block = SatelliteBlock(sim.rpcs, sim.points.delivered(),
                           sim.observations.delivered(sim.image_names, list(sim.points.ids)))  # fmt: skip
    t_sim = time.perf_counter() - t0
    gcps = [
        p for p, r in zip(block.points.ids, block.points.roles, strict=True) if r is PointRole.GCP
    ]
    out: dict[str, Any] = {
        "benchmark": "incremental",
        "quick": quick,
        "machine": record_machine(),
        "block": {
            "images": len(sim.scenes),
            "observations": int(sim.observations.size),
            "base_gcps": base,
            "simulate_s": t_sim,
        },  # fmt: skip
        "runs": [],
    }
    losses = (("l2", RobustSchedule.none()), ("huber", RobustSchedule.huber()), ("tukey", RobustSchedule.tukey()))  # fmt: skip
    for label, schedule in losses:
        opts = SolverOptions(robust=schedule, compute_covariance=False)
        prob, _ = block.problem(gcp_ids=gcps[:base])
        t1 = time.perf_counter()
        base_res = adjust(prob, opts)
        t_base = time.perf_counter() - t1
        cases: list[tuple[int, float]] = [(1, 0.0), (5, 0.0), (20, 0.0), (1, 30.0)]
        for n, blunder in cases:
            names = gcps[base : base + n]
            update_times, call_times, result_times = [], [], []
            for _ in range(REPEATS):  # the same update on fresh sessions: the best time
                t1 = time.perf_counter()
                ses = AdjustmentSession.from_result(prob, opts, base_res)
                t_session = time.perf_counter() - t1
                prev_theta, prev_points = (
                    ses.theta.copy(),
                    dict(zip(ses.problem.point_names, ses.points, strict=True)),
                )
                args = new_gcp_args(block, names, blunder)
                t1 = time.perf_counter()
                rep = ses.add_gcps(**args)
                call_times.append(time.perf_counter() - t1)
                t1 = time.perf_counter()
                ses.result(covariance=False)
                result_times.append(time.perf_counter() - t1)
                update_times.append(rep.update_s)
            rep = dataclasses.replace(rep, update_s=min(update_times))
            t_call, t_res = min(call_times), min(result_times)
            t1 = time.perf_counter()
            r_inc = ses.result(covariance=True)
            t_result = time.perf_counter() - t1
            # the exactness of the session's cached (second-order) RPC prediction, outside the
            # timing: predicted vs exactly evaluated residual of every row at the update's end
            fams_pred, _ = ses._cached_families(np.inf)
            exact = ses.problem.observations.linearize(ses.points, ses._thetas(ses.theta))[0]
            sig = ses.problem.observations.sigma_px[:, None]
            pred_err_px = float(np.nanmax(np.abs(fams_pred[0].residual - exact.residual) * sig))
            t1 = time.perf_counter()
            prob2, info2 = block.problem(gcp_ids=gcps[: base + n])
            t_assembly = time.perf_counter() - t1
            if blunder:
                g = prob2.gcp
                q = [info2.gcp_ids.index(nm) for nm in names]
                moved = g.points_enu.copy()
                moved[q, 0] += blunder
                p0 = prob2.points_enu0.copy()
                p0[g.point_index[q], 0] += blunder
                prob2 = prob2.replace(
                    gcp=type(g)(g.point_index, moved, g.sigma_xy_m, g.sigma_h_m), points_enu0=p0
                )
            # the batch re-solve the update replaces: default schedule and options, same block,
            # timed here in the same process
            batch_times, batch_result_times = [], []
            for _ in range(REPEATS):
                with timed_calls(adjust_mod, "assemble_result") as assembled:
                    t1 = time.perf_counter()
                    batch = adjust(prob2, opts)
                    batch_times.append(time.perf_counter() - t1)
                batch_result_times.append(sum(assembled))
            q_best = int(np.argmin(batch_times))
            t_batch, t_batch_res = batch_times[q_best], batch_result_times[q_best]
            ref = reference(prob2, opts, prev_theta, prev_points, batch)
            # the same update with a long budget: how far the default one is from convergence
            long = AdjustmentSession.from_result(prob, opts, base_res)
            long.max_iterations, long.tol_px = LONG_ITERATIONS, 1e-5
            args = new_gcp_args(block, names, blunder)
            t1 = time.perf_counter()
            rep_long = long.add_gcps(**args)
            t_long = time.perf_counter() - t1
            r_long = long.result(covariance=False)
            row = {
                "robust": label, "added_gcps": n, "blunder_m": blunder,
                "update_s": rep.update_s, "isam2_s": rep.isam2_s, "iterations": rep.iterations,
                "converged": rep.converged, "touched_points": rep.touched_points,
                "touched_bias_blocks": rep.touched_blocks,
                "session_build_s": t_session, "result_with_covariance_s": t_result,
                "update_call_s": t_call, "update_result_s": t_res,
                "batch_s": t_batch, "batch_result_s": t_batch_res, "batch_iterations": batch.iterations,
                "assembly_s": t_assembly, "ratio_with_assembly": (t_assembly + t_batch) / (t_call + t_res),
                "ratio_with_result": t_batch / (t_call + t_res), "ratio_update_s": t_batch / rep.update_s,
                "prediction_error_px": pred_err_px,
                "reference_iterations": ref.iterations, "reference_termination": ref.termination.value,
                "base_batch_s": t_base,
                "ratio": (t_batch - t_batch_res) / t_call,
                "incremental_vs_reference": compare(ses.points, ses.problem.point_names, r_inc, ses.problem, ref, prob2),
                "batch_vs_reference": compare(batch.points_enu, prob2.point_names, batch, prob2, ref, prob2),
                "long_update_s": rep_long.update_s, "long_iterations": rep_long.iterations,
                "long_converged": rep_long.converged, "long_ratio": (t_batch - t_batch_res) / t_long,
                "incremental_long_vs_reference": compare(long.points, long.problem.point_names, r_long, long.problem, ref, prob2),
            }  # fmt: skip
            if blunder:
                j = ses.problem.point_names.index(names[0])
                q_inc = list(ses.problem.gcp.point_index).index(j)
                q_ref = list(info2.gcp_ids).index(names[0])
                row["blunder_flagged_incremental"] = bool(r_inc.gcp_outliers[q_inc])
                row["blunder_flagged_batch"] = bool(batch.gcp_outliers[q_ref])
            out["runs"].append(row)
            c = row["incremental_vs_reference"]
            print(f"{label:5s} +{n:2d} GCPs{' (30 m blunder)' if blunder else '':15s} update {rep.update_s:.3f} s "
                  f"({rep.iterations} it; call {t_call:.3f} s, result {t_res:.3f} s), batch {t_batch:.2f} s -> ratio "
                  f"{row['ratio']:.1f}x solve vs solve, {row['ratio_with_result']:.1f}x each with its result "
                  f"({row['ratio_with_assembly']:.1f}x with the batch's problem assembly {t_assembly:.2f} s); "
                  f"max dproj {c['max_proj_px']:.4f} px, max dpoint {c['max_point_m'] * 1e3:.2f} mm "
                  f"({c['points_over_1mm']} pts > 1 mm, {c['ambiguous_points']} ambiguous, {c['undetermined_points']} undetermined; all points {c['max_proj_px_all']:.4f} px / {c['max_point_m_all'] * 1e3:.2f} mm), "
                  f"dtheta {c['max_theta_px']:.2e} px, flags equal {c['outlier_flags_equal']}", flush=True)  # fmt: skip
    return out


def markdown(res: dict[str, Any]) -> str:
    b = res["block"]
    lines = [
        f"Incremental GCPs: {b['images']} images, {b['observations']} observations, "
        f"{b['base_gcps']} GCPs in the base solve; {machine_line(res['machine'])}",
        "",
        "Reference: the grown block's final robust loss minimised by the batch engine from the previous",
        "optimum to tight convergence (see `reference()`); Δ over determined, unambiguous points",
        "(ambiguous: a ray whose weight differs by > 0.1; undetermined: < 2 weighted rays), then over all.",
        "Ratio (solve vs solve) = (batch − its result assembly) / the add_gcps call, both with their input",
        "checks; with result = batch / (add_gcps call + session.result()); incl. assembly adds the batch's",
        "problem assembly (selection and forward intersection of the grown block), which a re-solve also needs.",
        "",
        "| loss | added | update call (s) | it | batch (s) | ratio | ratio with result | ratio incl. assembly | max Δproj (px) | max Δpoint (mm) | pts > 1 mm | ambiguous | undetermined | all points: Δproj (px) / Δpoint (mm) | max Δθ (px) | flags equal | batch from scratch vs reference: Δproj (px) / Δpoint (mm) / ambiguous | long update: s / it / ratio / Δproj (px) / Δpoint (mm), all points |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for r in res["runs"]:
        c, d = r["incremental_vs_reference"], r["batch_vs_reference"]
        added = f"{r['added_gcps']}" + (f" (blunder {r['blunder_m']:.0f} m: flagged inc {r['blunder_flagged_incremental']}, batch {r['blunder_flagged_batch']})" if r["blunder_m"] else "")  # fmt: skip
        lines.append(
            f"| {r['robust']} | {added} | {r['update_call_s']:.3f} | {r['iterations']} | {r['batch_s']:.2f} | "
            f"{r['ratio']:.1f}x | {r['ratio_with_result']:.1f}x | {r['ratio_with_assembly']:.1f}x | {c['max_proj_px']:.4f} | {c['max_point_m'] * 1e3:.2f} | "
            f"{c['points_over_1mm']} | {c['ambiguous_points']} | {c['undetermined_points']} | "
            f"{c['max_proj_px_all']:.4f} / {c['max_point_m_all'] * 1e3:.1f} | {c['max_theta_px']:.1e} | {c['outlier_flags_equal']} | "
            f"{d['max_proj_px']:.4f} / {d['max_point_m'] * 1e3:.1f} / {d['ambiguous_points']} | "
            f"{r['long_update_s']:.2f} / {r['long_iterations']} / {r['long_ratio']:.1f}x / "
            f"{r['incremental_long_vs_reference']['max_proj_px_all']:.4f} / {r['incremental_long_vs_reference']['max_point_m_all'] * 1e3:.1f} |"
        )  # fmt: skip
    pe = max((r["prediction_error_px"] for r in res["runs"]), default=float("nan"))
    lines += [
        "",
        f"Session's cached RPC prediction vs exact evaluation at the end of every update: max {pe:.1e} px.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=THREAD_NOTE_OPENBLAS)  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="6-image block with 600 tie points")
    ap.add_argument("--base", type=positive_int, default=DEFAULT_BASE, help=f"GCPs in the base solve (default {DEFAULT_BASE})")  # fmt: skip
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    add_out_arg(ap)
    a = ap.parse_args(argv)
    results = out_dir(a.out)
    res = run(a.quick, a.base, a.seed)
    stem = "incremental" + ("_quick" if a.quick else "")
    stem += (f"_base{a.base}" if a.base != DEFAULT_BASE else "") + (f"_seed{a.seed}" if a.seed != DEFAULT_SEED else "")  # fmt: skip
    (results / f"{stem}.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    md = markdown(res)
    (results / f"{stem}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

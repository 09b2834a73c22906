"""Real bundle-adjustment problems with GTSAM built-in factors: BAL ladybug and libmv Tears of Steel.

* BAL ``problem-49-7776-pre`` (49 cameras, 7776 points, 31843 observations): loaded with
  ``gtsam.SfmData.FromBalFile`` (which converts BAL's −z camera to GTSAM's), one
  ``GeneralSFMFactorCal3Bundler`` per observation (camera f, k1, k2 estimated, as in BAL), gauge
  fixed by priors on the first camera and one point; L2 and Huber (k = 1.345 px).
* libmv ``problem_01`` (333 frames of a real camera track, Brown intrinsics given, here without
  distortion): ``GenericProjectionFactorCal3DS2`` with the published intrinsics fixed, gauge by a
  prior on the first pose and the first point; L2.

Reported: initial (where LM starts: the file's values, or for "huber (from L2)" the L2 result it
continues from) and final reprojection RMS / median (px), iterations, time, and a note when a
run did not optimise: "no progress" (final RMS within 0.1 % of the start), "worse than start"
(final RMS above the start: a robust loss keeps down-weighted residuals large), "iteration cap"
(LM stopped at its 100-iteration limit, not converged). The solver is GTSAM's LM as configured
here; the notes only describe its outcome. Usage:
``python benchmarks/uav_bal.py [--data DIR] [--out FILE]``: ``--data`` defaults to
``$BLOCKGRAPH_SHARED_DATA`` or ``../shared/data`` next to the repository; the JSON goes to
``benchmarks/results/uav_bal.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._util import add_data_arg, record_machine, shared_data_path  # noqa: E402
from blockgraph.factors.frame import RobustLoss, robust_noise  # noqa: E402

MAX_ITERATIONS = 100


def note(row: dict) -> str:
    """What a run's outcome says beyond its numbers (empty when it optimised normally)."""
    r0, r1 = row["initial"]["rms_px"], row["final"]["rms_px"]
    notes = []
    if abs(r1 - r0) <= 1e-3 * r0:
        notes.append("no progress")
    elif r1 > r0:
        notes.append("worse than start")
    if row["iterations"] >= MAX_ITERATIONS:
        notes.append("iteration cap")
    return ", ".join(notes)


RESULTS = Path(__file__).resolve().parent / "results"


def _stats(err: np.ndarray) -> dict:
    return {"rms_px": float(np.sqrt(np.mean(err**2))), "median_px": float(np.median(err))}


def bal(
    path: Path, loss: RobustLoss, start: gtsam.Values | None = None
) -> tuple[dict, gtsam.Values]:
    sfm = gtsam.SfmData.FromBalFile(str(path))
    graph = gtsam.NonlinearFactorGraph()
    base = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    noise = robust_noise(base, loss, 1.345)
    c, p = gtsam.symbol_shorthand.C, gtsam.symbol_shorthand.P
    for j in range(sfm.numberTracks()):
        track = sfm.track(j)
        for k in range(track.numberMeasurements()):
            i, uv = track.measurement(k)
            graph.add(gtsam.GeneralSFMFactorCal3Bundler(uv, noise, c(i), p(j)))
    values = gtsam.Values()
    for i in range(sfm.numberCameras()):
        values.insert(c(i), sfm.camera(i))
    for j in range(sfm.numberTracks()):
        values.insert(p(j), sfm.track(j).point3())
    if start is not None:  # schedule: continue from an earlier stage's optimum (its start)
        values = start
    graph.push_back(
        gtsam.PriorFactorPinholeCameraCal3Bundler(
            c(0), sfm.camera(0), gtsam.noiseModel.Isotropic.Sigma(9, 0.1)
        )
    )
    graph.push_back(
        gtsam.PriorFactorPoint3(
            p(0), sfm.track(0).point3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
        )
    )

    def errors(v: gtsam.Values) -> np.ndarray:
        out = []
        for j in range(sfm.numberTracks()):
            track = sfm.track(j)
            pt = v.atPoint3(p(j))
            for k in range(track.numberMeasurements()):
                i, uv = track.measurement(k)
                try:
                    out.append(np.linalg.norm(v.atPinholeCameraCal3Bundler(c(i)).project(pt) - uv))
                except RuntimeError:  # point behind the camera (cheirality)
                    out.append(np.inf)
        return np.array(out)

    e0 = errors(values)  # where LM starts: the file's values, or the earlier stage's optimum
    n_behind0 = int((~np.isfinite(e0)).sum())
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(MAX_ITERATIONS)
    params.setOrderingType("METIS")
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    dt = time.perf_counter() - t0
    e1 = errors(result)
    return {"problem": path.name, "loss": loss.value + ("" if start is None else " (from L2)"), "cameras": sfm.numberCameras(), "points": sfm.numberTracks(),
            "observations": int(e0.size), "behind_camera_initial": n_behind0, "behind_camera_final": int((~np.isfinite(e1)).sum()),
            "initial": _stats(e0[np.isfinite(e0)]), "final": _stats(e1[np.isfinite(e1)]), "iterations": opt.iterations(),
            "time_s": dt}, result  # fmt: skip


def read_libmv(path: Path) -> dict:
    tok = path.read_text().split()
    pos = 0

    def take(n: int) -> list[float]:
        nonlocal pos
        out = [float(t) for t in tok[pos : pos + n]]
        pos += n
        return out

    f, cx, cy, k1, k2, k3, p1, p2 = take(8)
    cams = {}
    for _ in range(int(take(1)[0])):
        v = take(13)
        cams[int(v[0])] = (np.array(v[1:10]).reshape(3, 3), np.array(v[10:13]))
    pts = {}
    for _ in range(int(take(1)[0])):
        v = take(4)
        pts[int(v[0])] = np.array(v[1:4])
    n_markers = int(take(1)[0])
    # The text dumps carry one extra single-value line before the markers (a flag; it is 1 here):
    # 1 + 1 + cameras + 1 + points + 1 + 1 + markers = the file's line count.
    if len(tok) - pos == 4 * n_markers + 1:
        take(1)
    markers = [take(4) for _ in range(n_markers)]
    return {
        "intrinsics": (f, cx, cy, k1, k2, k3, p1, p2),
        "cameras": cams,
        "points": pts,
        "markers": markers,
    }


def libmv(path: Path) -> dict:
    data = read_libmv(path)
    f, cx, cy, k1, k2, k3, p1, p2 = data["intrinsics"]
    if k3 != 0.0:
        raise SystemExit("libmv problem with k3 != 0: GTSAM Cal3DS2 has no k3")
    cal = gtsam.Cal3DS2(f, f, 0.0, cx, cy, k1, k2, p1, p2)
    x, p = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.P
    markers = [
        (int(m[0]), int(m[1]), np.array(m[2:4]))
        for m in data["markers"]
        if int(m[0]) in data["cameras"] and int(m[1]) in data["points"]
    ]

    def poses(transpose: bool) -> dict[int, gtsam.Pose3]:
        # libmv stores cam_from_world (x_cam = R X + t); the row/column-major order of R is checked
        # on the data: the reading with the smaller initial error is used.
        out = {}
        for i, (r, t) in data["cameras"].items():
            r_cw = r.T if transpose else r
            out[i] = gtsam.Pose3(gtsam.Rot3(r_cw.T), -r_cw.T @ t)
        return out

    def errors(pose_of, pt_of) -> np.ndarray:
        e = []
        for i, j, uv in markers:
            cam = gtsam.PinholeCameraCal3DS2(pose_of(i), cal)
            try:
                e.append(np.linalg.norm(cam.project(pt_of(j)) - uv))
            except RuntimeError:  # cheirality
                e.append(np.inf)
        return np.array(e)

    best = None
    for transpose in (False, True):
        ps = poses(transpose)
        err = errors(lambda i, ps=ps: ps[i], lambda j: data["points"][j])
        med = float(np.median(err))
        if best is None or med < best[0]:
            best = (med, transpose, ps, err)
    _, transpose, ps, e0 = best
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    graph = gtsam.NonlinearFactorGraph()
    for i, j, uv in markers:
        graph.add(gtsam.GenericProjectionFactorCal3DS2(uv, noise, x(i), p(j), cal))
    values = gtsam.Values()
    for i, pose in ps.items():
        values.insert(x(i), pose)
    used = sorted({j for _, j, _ in markers})
    for j in used:
        values.insert(p(j), data["points"][j])
    i0 = min(ps)
    graph.push_back(
        gtsam.PriorFactorPose3(x(i0), ps[i0], gtsam.noiseModel.Isotropic.Sigma(6, 1e-4))
    )
    graph.push_back(
        gtsam.PriorFactorPoint3(
            p(used[0]), data["points"][used[0]], gtsam.noiseModel.Isotropic.Sigma(3, 1e-2)
        )
    )
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(MAX_ITERATIONS)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    dt = time.perf_counter() - t0
    e1 = errors(lambda i: result.atPose3(x(i)), lambda j: result.atPoint3(p(j)))
    fin = np.isfinite(e0)
    return {"problem": path.name, "rotation_read_transposed": transpose, "cameras": len(ps), "points": len(used),
            "observations": len(markers), "initial": _stats(e0[fin]), "final": _stats(e1[np.isfinite(e1)]),
            "iterations": opt.iterations(), "time_s": dt}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_data_arg(ap)
    ap.add_argument(
        "--out",
        type=Path,
        default=RESULTS / "uav_bal.json",
        metavar="FILE",
        help=f"JSON output (default: {RESULTS / 'uav_bal.json'})",
    )
    args = ap.parse_args()
    env = os.environ.get("BLOCKGRAPH_SHARED_DATA")
    data = args.data or shared_data_path()
    path = data / "bal_ladybug" / "problem-49-7776-pre.txt"
    libmv_path = data / "libmv_ba_tears_of_steel" / "problem_01.txt"
    for f in (path, libmv_path):
        if not f.is_file():
            how = "--data" if args.data else ("BLOCKGRAPH_SHARED_DATA" if env else "the default")
            ap.exit(2, f"error: data file not found: {f} (data folder from {how}: {data})\n")

    machine = record_machine()

    def done(row: dict) -> dict:
        row["note"] = note(row)
        print(f"{row['problem']} {row.get('loss', 'none')}: rms {row['initial']['rms_px']:.3f} -> "
              f"{row['final']['rms_px']:.3f} px, {row['iterations']} it, {row['time_s']:.1f} s"
              + (f" ({row['note']})" if row["note"] else ""), flush=True)  # fmt: skip
        return row

    l2, l2_values = bal(path, RobustLoss.NONE)
    done(l2)
    huber, _ = bal(path, RobustLoss.HUBER)
    done(huber)
    sched, _ = bal(path, RobustLoss.HUBER, start=l2_values)
    done(sched)
    rows = [l2, huber, sched, done(libmv(libmv_path))]
    print()
    print(
        f"{'problem':28s} {'loss':16s} {'obs':>7s} {'rms0':>8s} {'med0':>7s} {'rms':>8s} {'med':>7s} {'it':>4s} {'time':>7s}  note"
    )
    for r in rows:
        print(f"{r['problem']:28s} {r.get('loss', 'none'):16s} {r['observations']:7d} {r['initial']['rms_px']:8.3f} {r['initial']['median_px']:7.3f} "
              f"{r['final']['rms_px']:8.3f} {r['final']['median_px']:7.3f} {r['iterations']:4d} {r['time_s']:7.2f}  {r['note']}")  # fmt: skip
    if not args.out.parent.is_dir():
        args.out.parent.mkdir(parents=True)
        print(f"created output folder {args.out.parent}")
    args.out.write_text(json.dumps({"machine": machine, "runs": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()

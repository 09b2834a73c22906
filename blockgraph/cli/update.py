"""``blockgraph update DIR --points new_points.csv --observations new_obs.csv``: continue an adjustment.

``DIR`` is the output folder of ``blockgraph adjust satellite ... --out DIR`` (or of
``blockgraph adjust frame ... --out DIR``: :func:`update_frame`, below); its ``session.pkl``
(written by :func:`blockgraph.solvers.incremental.save_session`) holds the block, the options and
the solution. New GCPs (rows with role ``gcp``: new ids, or existing tie/check ids that become
control), new tie points and new observations update the solution with iSAM2
(:class:`~blockgraph.solvers.incremental.AdjustmentSession`) instead of re-solving. The previous
``report.json`` moves to ``DIR/history/report_NNN.json``; the new one carries
``timing.update_s`` (the update itself) beside the batch run's ``timing.solve_s``; residuals.csv,
points.csv, rpc/ and the plots are rewritten; ``session.pkl`` is saved again (update again later).

:func:`update_satellite` is the library entry point (the CLI only parses arguments).

A UAV frame block's folder holds ``frame_session.pkl`` (:func:`blockgraph.solvers.frame_session.save_frame_session`);
:func:`update_frame` turns existing check (or tie) points into GCPs with surveyed coordinates from
``--points`` (WGS84, ellipsoidal heights) through a :class:`~blockgraph.solvers.frame_session.FrameSession`
and rewrites that folder's outputs the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["register", "update_satellite", "update_frame"]

DESCRIPTION = """\
Update a satellite adjustment with new GCPs, tie points and observations, or a UAV frame
adjustment with new GCPs (incremental iSAM2 update of the saved session; no re-solve).

  DIR                  output folder of `blockgraph adjust satellite --out DIR` (holds session.pkl)
                       or of `blockgraph adjust frame --out DIR` (holds frame_session.pkl; there
                       --points rows with role gcp (WGS84, ellipsoidal heights) make existing
                       check/tie points GCPs, or add new GCPs whose image observations (2+ images)
                       come in --observations)
  --points FILE        points.csv rows to add: id,role,lon_deg,lat_deg,h_m[,sigma_xy_m,sigma_h_m];
                       role gcp on an existing tie/check id turns it into control
  --observations FILE  obs.csv rows to add: image,point,col,row[,sigma_px]
  --gcps FILE          UAV sessions only: the new GCPs as an ODM gcp_list.txt (map CRS header,
                       one line per image mark), e.g. the file ODM users edit; replaces
                       --points/--observations
  --max-iterations N   satellite sessions: this update's iterations in its final robust stage
                       (default: the session's, 10; new factors' intermediate stages add at most
                       4 each). An update that ends at its budget says so (report.json
                       update.steps[].converged, and a warning); its estimate is still saved

Examples:
  blockgraph update sat_out --points new_gcps.csv --observations new_obs.csv
  blockgraph update uav_out --gcps gcp_list_v2.txt

The previous report.json moves to DIR/history/; the new report.json has timing.update_s (the
update) beside timing.solve_s (the batch solve it continues). An update the session cannot
follow is replaced by a batch re-solve of the grown block, with a warning and the reason in
report.json update.fallback: a UAV block the new GCPs move by metres (the first RTK GCPs on a
GPS-only block: the update diverges) or whose datum iSAM2 cannot factor, a satellite solution
that is no longer practically determined. The folder stays a session either way.
"""


def register(subparsers: Any) -> None:
    """Add ``blockgraph update`` to the top-level sub-parsers."""
    p = subparsers.add_parser(
        "update",
        help="add GCPs/observations to a saved satellite or UAV adjustment (iSAM2, no re-solve)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "dir",
        type=Path,
        metavar="DIR",
        help="output folder of `adjust satellite` or `adjust frame`",
    )
    p.add_argument("--points", type=Path, metavar="FILE", help="points.csv with the new points")
    p.add_argument("--observations", type=Path, metavar="FILE", help="obs.csv with the new observations")  # fmt: skip
    p.add_argument("--image-sigma", type=float, default=1.0, metavar="PX",
                   help="image sigma where obs.csv gives none (default 1)")  # fmt: skip
    p.add_argument("--gcps", type=Path, metavar="FILE",
                   help="UAV sessions: new GCPs as an ODM gcp_list.txt (any CRS, with their image marks), "
                        "instead of --points/--observations")  # fmt: skip
    p.add_argument("--max-iterations", type=int, metavar="N",
                   help="satellite sessions: this update's iterations in its final robust stage (default: the session's, 10)")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip residuals.png")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from blockgraph.errors import InvalidInputError
    from blockgraph.io.tables import read_observations_csv, read_points_csv
    from blockgraph.solvers.frame_session import FRAME_SESSION_FILE

    frame = (Path(args.dir) / FRAME_SESSION_FILE).is_file()
    max_it = getattr(args, "max_iterations", None)
    if max_it is not None:
        if frame:
            raise InvalidInputError("blockgraph update: --max-iterations is for satellite sessions (a UAV update re-expands only what it changes and has no iteration budget)")  # fmt: skip
        if max_it < 1:
            raise InvalidInputError(f"blockgraph update: --max-iterations must be at least 1, got {max_it}")  # fmt: skip
    if getattr(args, "gcps", None) is not None:
        if not frame:
            raise InvalidInputError("blockgraph update: --gcps (ODM gcp_list.txt) is for UAV sessions (`adjust frame --out DIR`); satellite blocks take --points/--observations")  # fmt: skip
        if args.points is not None or args.observations is not None:
            raise InvalidInputError(
                "blockgraph update: give either --gcps or --points/--observations"
            )
        from blockgraph.io.odm_gcp import read_odm_gcp_list

        report = update_frame(args.dir, None, None, gcp_list=read_odm_gcp_list(args.gcps),
                              image_sigma_px=args.image_sigma, plots=not args.no_plots)  # fmt: skip
        return _print_frame_report(report, args.dir)
    if args.points is None and args.observations is None:
        raise InvalidInputError("blockgraph update: give --points and/or --observations")
    pts = read_points_csv(args.points) if args.points else None
    obs = (
        read_observations_csv(args.observations, default_sigma_px=args.image_sigma)
        if args.observations
        else None
    )
    if frame:
        return _print_frame_report(
            update_frame(args.dir, pts, obs, plots=not args.no_plots), args.dir
        )
    report = update_satellite(args.dir, pts, obs, plots=not args.no_plots, max_iterations=max_it)
    t = report["timing"]
    c = report["checkpoints"]
    print(f"update: {report['update']['summary']}")
    _warn_unconverged(report, args.dir)
    if c.get("count"):
        print(f"check points ({c['count']}): {c['rmse_px']:.3f} px")
    print(f"update {t['update_s']:.3f} s (batch solve was {t['solve_s']:.3f} s); wrote {args.dir}")
    return 0


def _warn_unconverged(report: dict[str, Any], out_dir: Path) -> None:
    """A warning on stderr for every step of the update that ended at its budget."""
    for st in report["update"]["steps"]:
        if not st["converged"]:
            print(f"warning: {st['kind']} ended after {st['iterations']} iterations without converging "
                  f"(last step {st['max_step_px']:.2g} px, {st['max_step_m']:.2g} m); the saved estimate is "
                  f"that of its last iteration. A larger budget: `blockgraph update {out_dir} --max-iterations N "
                  "...` next time; the batch optimum: `blockgraph adjust` on the grown block", file=sys.stderr)  # fmt: skip


def _print_frame_report(report: dict[str, Any], out_dir: Path) -> int:
    t, c = report["timing"], report["checkpoints"]
    print(f"update: {report['update']['summary']}")
    _warn_unconverged(report, out_dir)
    if c.get("count"):
        print(f"check points ({c['count']}): plane {c['rmse_plane_m']:.3f} m, height {c['rmse_h_m']:.3f} m")  # fmt: skip
    print(f"update {t['update_s']:.3f} s (batch solve was {t['solve_s']:.3f} s); wrote {out_dir}")
    return 0


def _odm_update_tables(gcp_list: Any, geoid_undulation_m: float | None, image_sigma_px: float) -> tuple[Any, Any]:  # fmt: skip
    """The GCP rows of a read ODM gcp_list as points (WGS84, ellipsoidal: converted through the
    list's CRS and the session's geoid setting) and image observations tables."""
    from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole

    ctrl = gcp_list.to_control(geoid_undulation_m)
    keep = [q for q, r in enumerate(ctrl.roles) if r is PointRole.GCP]
    ll = ctrl.lonlath[keep] if keep else np.zeros((0, 3))
    pts = GroundPoints(tuple(ctrl.names[q] for q in keep), tuple(PointRole.GCP for _ in keep),
                       ll[:, 0], ll[:, 1], ll[:, 2], ctrl.sigma_h_m[keep], ctrl.sigma_v_m[keep])  # fmt: skip
    ks = [k for k, q in enumerate(ctrl.obs_point.tolist()) if q in set(keep)]
    obs = ImageObservations(tuple(ctrl.obs_image[k] for k in ks), tuple(ctrl.names[int(ctrl.obs_point[k])] for k in ks),
                            ctrl.obs_uv_px[ks, 0], ctrl.obs_uv_px[ks, 1], np.full(len(ks), float(image_sigma_px)))  # fmt: skip
    return pts, obs


def _steps_summary(reports: list[Any], *, bias_blocks: bool = False) -> str:
    """One line per update step for report.json's ``update.summary`` ("" for none)."""
    return "; ".join(
        f"{r.kind}: {r.touched_points} points, "
        + (f"{r.touched_blocks} bias blocks, " if bias_blocks else "")
        + f"{r.iterations} iterations, {'converged' if r.converged else 'NOT converged'}"
        for r in reports
    )


def _archive_report(out: Path) -> Path:
    """Move ``out/report.json`` to ``out/history/report_NNN.json`` (the next number); its path."""
    hist = out / "history"
    old_report = out / "report.json"
    if old_report.is_file():
        hist.mkdir(exist_ok=True)
        n = len(list(hist.glob("report_*.json"))) + 1
        os.replace(old_report, hist / f"report_{n:03d}.json")
    return old_report


def _merge_points(old: Any, new: Any) -> tuple[Any, list[str]]:
    """Points of ``old`` with ``new`` applied (new ids appended, role gcp rows overriding); new GCP ids."""
    from blockgraph.graphs.observations import GroundPoints, PointRole

    ids = list(old.ids)
    roles = list(old.roles)
    cols = {f: list(getattr(old, f)) for f in ("lon_deg", "lat_deg", "h_m", "sigma_xy_m", "sigma_h_m")}  # fmt: skip
    index = {p: j for j, p in enumerate(ids)}
    new_gcps = []
    for q, pid in enumerate(new.ids):
        role = new.roles[q]
        j = index.get(pid)
        was_gcp = j is not None and old.roles[j] is PointRole.GCP
        if j is None:
            index[pid] = j = len(ids)
            ids.append(pid)
            roles.append(role)
            for f in cols:
                cols[f].append(float(getattr(new, f)[q]))
        elif role is PointRole.GCP:
            roles[j] = role
            for f in cols:
                cols[f][j] = float(getattr(new, f)[q])
        if role is PointRole.GCP and not was_gcp:
            new_gcps.append(pid)
    return GroundPoints(tuple(ids), tuple(roles), *(np.array(cols[f]) for f in cols)), new_gcps


def update_satellite(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool = True,
                     max_iterations: int | None = None) -> dict[str, Any]:  # fmt: skip
    """Apply new points/observations to the session in ``out_dir``, rewrite its outputs; the new
    report. ``max_iterations``: this update's budget (the saved session keeps its own)."""
    from blockgraph.analysis.accuracy import point_errors, summarise
    from blockgraph.analysis.satellite import (
        SatelliteAdjustment,
        check_practically_determined,
        corrected_models,
        write_satellite_outputs,
    )
    from blockgraph.errors import InvalidInputError, UnderconstrainedError
    from blockgraph.graphs.observations import ImageObservations, PointRole
    from blockgraph.graphs.satellite_block import ProblemInfo, SatelliteBlock
    from blockgraph.io.outputs import to_jsonable
    from blockgraph.io.tables import atomic_write_text
    from blockgraph.sensors.intersection import intersect
    from blockgraph.sensors.rpc.correction import write_back
    from blockgraph.solvers.incremental import open_session, save_session

    out = Path(out_dir)
    t_start = time.perf_counter()
    session, ctx = open_session(out)
    block: SatelliteBlock = ctx["block"]
    sopts = ctx["satellite_options"]
    info0: ProblemInfo = ctx["info"]
    batch_timing = dict(ctx.get("batch_timing", {}))
    t_open = time.perf_counter() - t_start
    # ---------------------------------------------------------------- the updated block
    pts, new_gcps = (block.points, []) if new_points is None else _merge_points(block.points, new_points)  # fmt: skip
    obs = block.observations
    if new_obs is not None and len(new_obs):
        have = set(zip(obs.image, obs.point, strict=True))
        dup = [(i, p) for i, p in zip(new_obs.image, new_obs.point, strict=True) if (i, p) in have]
        if dup:
            raise InvalidInputError(f"observations already in the block: {dup[:5]}")
        obs = ImageObservations.concatenate([obs, new_obs])
    nb = SatelliteBlock(block.models, pts, obs, block.strips, block.surface, block.image_extents)
    if sopts.gcp_ids is not None and new_gcps:
        from dataclasses import replace

        sopts = replace(sopts, gcp_ids=tuple(sopts.gcp_ids) + tuple(new_gcps))
    # ---------------------------------------------------------------- the incremental update
    prob = session.problem
    in_solve = set(prob.point_names)
    pairs = {(prob.observations.images[i].name, prob.point_names[j])
             for i, j in zip(prob.observations.image_index, prob.observations.point_index, strict=True)}  # fmt: skip
    img_index = {m.name: i for i, m in enumerate(block.models)}
    frame = block.frame
    session_budget = session.max_iterations
    if max_iterations is not None:
        session.max_iterations = max_iterations
    t0 = time.perf_counter()
    reports = []
    if new_gcps:
        j = pts.index_of(new_gcps)
        xyz = frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        sxy = np.where(np.isfinite(pts.sigma_xy_m[j]), pts.sigma_xy_m[j], sopts.gcp_sigma_xy_m)
        sh = np.where(np.isfinite(pts.sigma_h_m[j]), pts.sigma_h_m[j], sopts.gcp_sigma_h_m)
        want = set(new_gcps)
        ks = [
            k
            for k in range(len(obs))
            if obs.point[k] in want and (obs.image[k], obs.point[k]) not in pairs
        ]
        reports.append(session.add_gcps(
            new_gcps, xyz, sxy, sh,
            image_index=[img_index[obs.image[k]] for k in ks], obs_point_names=[obs.point[k] for k in ks],
            uv_px=np.column_stack([obs.col[ks], obs.row[ks]]), sigma_px=obs.sigma_px[ks],
        ))  # fmt: skip
        in_solve |= want
        pairs |= {(obs.image[k], obs.point[k]) for k in ks}
    roles = dict(zip(pts.ids, pts.roles, strict=True))
    if new_obs is not None and len(new_obs):
        ks = [k for k in range(len(obs)) if (obs.image[k], obs.point[k]) not in pairs
              and roles[obs.point[k]] is not PointRole.CHECK]  # fmt: skip
        new_ties = sorted({obs.point[k] for k in ks if obs.point[k] not in in_solve})
        start: dict[str, Any] = {}
        if new_ties:
            res0 = session.result(covariance=False)
            models = corrected_models(block, info0, res0)
            kt = [k for k in ks if obs.point[k] in set(new_ties)]
            inter = intersect(models, [obs.image[k] for k in kt], [obs.point[k] for k in kt],
                              obs.col[kt], obs.row[kt], sigma_px=obs.sigma_px[kt], frame=frame)  # fmt: skip
            start = {p: inter.points_enu[q] for q, p in enumerate(inter.point_ids) if inter.ok[q]}
            ks = [k for k in ks if obs.point[k] in in_solve or obs.point[k] in start]
        if ks:
            reports.append(session.add_observations(
                [img_index[obs.image[k]] for k in ks], [obs.point[k] for k in ks],
                np.column_stack([obs.col[ks], obs.row[ks]]), obs.sigma_px[ks], new_points_enu0=start,
            ))  # fmt: skip
    update_s = time.perf_counter() - t0
    session.max_iterations = session_budget
    # ---------------------------------------------------------------- results and outputs
    t1 = time.perf_counter()
    result = session.result(covariance=True)
    try:
        check_practically_determined(result, sopts)
    except UnderconstrainedError as exc:
        # The update ended where the block is practically undetermined (measured: a Tukey
        # session on a table far noisier than its declared sigma slid to a lower minimum of the
        # redescending cost that rejects every ray of the image). The batch re-solve of the grown
        # block, as `blockgraph adjust` runs it, replaces it (and raises if it is undetermined too).
        return _satellite_fallback(out, nb, sopts, reports, new_gcps, update_s, t_open, t_start, str(exc), plots)  # fmt: skip
    prob = session.problem
    pos = {(i, p): k for k, (i, p) in enumerate(zip(obs.image, obs.point, strict=True))}
    obs_index = np.array([pos[(prob.observations.images[i].name, prob.point_names[j])]
                          for i, j in zip(prob.observations.image_index, prob.observations.point_index, strict=True)],
                         dtype=np.int64)  # fmt: skip
    gcp_ids = (
        tuple(prob.point_names[j] for j in prob.gcp.point_index) if prob.gcp is not None else ()
    )
    info = ProblemInfo(groups=prob.groups, image_group=tuple(im.group for im in prob.observations.images),
                       strip_shifts=info0.strip_shifts, dropped_points=info0.dropped_points,
                       gcp_ids=gcp_ids, obs_index=obs_index)  # fmt: skip
    models = corrected_models(nb, info, result)
    epts = pts.with_gcp_subset(sopts.gcp_ids)
    errors = point_errors(models, epts, obs, frame)
    raw = {m.name: m for m in nb.models}
    initial = summarise(
        point_errors(raw, epts, obs, frame, roles=(PointRole.CHECK,)), PointRole.CHECK
    )
    wb = {name: write_back(m, name=name) for name, m in models.items()}
    result_s = time.perf_counter() - t1
    timing = {"update_s": update_s, "solve_s": batch_timing.get("solve_s"), "build_s": batch_timing.get("build_s"),
              "total_s": time.perf_counter() - t_start}  # fmt: skip
    adj = SatelliteAdjustment(block=nb, options=sopts, info=info, result=result, models=models, errors=errors,
                              checkpoints=summarise(errors, PointRole.CHECK), gcps=summarise(errors, PointRole.GCP),
                              initial_checkpoints=initial, writeback=wb, timing=timing)  # fmt: skip
    old_report = _archive_report(out)
    write_satellite_outputs(adj, out, plots=plots)
    report = json.loads(old_report.read_text())
    summary = _steps_summary(reports, bias_blocks=True) or "nothing to update"
    report["timing"] = {**report.get("timing", {}), "update_s": update_s, "solve_s": batch_timing.get("solve_s"),
                        "open_s": t_open, "result_s": result_s, "total_s": time.perf_counter() - t_start}  # fmt: skip
    report["update"] = {"summary": summary, "new_gcps": new_gcps, "steps": [r.as_dict() for r in reports],
                        "n_updates": len(session.history)}  # fmt: skip
    atomic_write_text(old_report, json.dumps(to_jsonable(report), indent=2, allow_nan=False) + "\n")
    save_session(
        session, out, block=nb, satellite_options=sopts, info=info, batch_timing=batch_timing
    )
    return report


def _satellite_fallback(out: Path, nb: Any, sopts: Any, reports: list[Any], new_gcps: list[str], update_s: float,
                        t_open: float, t_start: float, reason: str, plots: bool) -> dict[str, Any]:  # fmt: skip
    """Re-solve the grown block in batch after an update that left it practically undetermined:
    its outputs, a fresh session from the batch solution, and the report saying why."""
    from blockgraph.analysis.satellite import adjust_satellite, write_satellite_outputs
    from blockgraph.io.outputs import to_jsonable
    from blockgraph.io.tables import atomic_write_text

    print(f"warning: the update left the block practically undetermined ({reason}); re-solving the "
          "grown block in batch", file=sys.stderr)  # fmt: skip
    t_b = time.perf_counter()
    adj = adjust_satellite(nb, sopts)
    batch_s = time.perf_counter() - t_b
    before = (
        json.loads((out / "report.json").read_text()) if (out / "report.json").is_file() else {}
    )
    old_report = _archive_report(out)
    write_satellite_outputs(adj, out, plots=plots, session=True)  # a fresh session.pkl with it
    report = json.loads(old_report.read_text())
    report["options"] = {**before.get("options", {}), **report.get("options", {})}
    summary = _steps_summary(reports)
    report["timing"] = {**report.get("timing", {}), "update_s": update_s, "open_s": t_open,
                        "fallback_batch_s": batch_s, "total_s": time.perf_counter() - t_start}  # fmt: skip
    report["update"] = {"summary": f"{summary}; replaced by a batch re-solve", "new_gcps": new_gcps,
                        "steps": [r.as_dict() for r in reports], "fallback": {"to": "batch", "reason": reason}}  # fmt: skip
    atomic_write_text(old_report, json.dumps(to_jsonable(report), indent=2, allow_nan=False) + "\n")
    return report


if __name__ == "__main__":  # pragma: no cover
    ap = argparse.ArgumentParser(prog="blockgraph")
    register(ap.add_subparsers())
    a = ap.parse_args()
    sys.exit(a.func(a))


def update_frame(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool = True,
                 gcp_list: Any = None, image_sigma_px: float = 1.0) -> dict[str, Any]:  # fmt: skip
    """Make points of the UAV session in ``out_dir`` GCPs (``new_points`` rows with role ``gcp``:
    surveyed WGS84 lon/lat/ellipsoidal h, optional sigmas): existing check or tie points, or new
    points whose image observations come in ``new_obs`` (two or more images each) — or all of it
    from ``gcp_list``, a read ODM GCP list (its GCP rows; image sigma ``image_sigma_px``); update the
    session with a :class:`~blockgraph.solvers.frame_session.FrameSession`, rewrite the folder's
    outputs (previous report.json to ``history/``) and save the session again; the new report.

    Not supported (a named error): new observations of points that are already in the block (they
    change its tie structure: re-run ``adjust frame``).
    """
    from blockgraph.analysis.frame_report import write_frame_outputs
    from blockgraph.errors import InvalidInputError, UnderconstrainedError
    from blockgraph.graphs.observations import PointRole
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from blockgraph.solvers.frame_session import (
        FrameSession,
        block_with_gcps,
        load_frame_session_state,
        save_frame_session,
        with_new_points,
    )

    out = Path(out_dir)
    t_start = time.perf_counter()
    saved, ctx = load_frame_session_state(out)
    if gcp_list is not None:  # a read ODM gcp_list: through its CRS and the session's geoid setting
        new_points, new_obs = _odm_update_tables(gcp_list, ctx.get("geoid_undulation_m"), image_sigma_px)  # fmt: skip
    if new_points is None or not len(new_points.ids):
        raise InvalidInputError(
            "blockgraph update (frame session): give --points with role gcp rows"
        )
    block = saved.block
    index = {n: j for j, n in enumerate(block.point_names)}
    rows = [q for q, r in enumerate(new_points.roles) if r is PointRole.GCP]
    already = [new_points.ids[q] for q in rows if new_points.ids[q] in index
               and block.point_roles[index[new_points.ids[q]]] is PointRole.GCP]  # fmt: skip
    rows = [q for q in rows if new_points.ids[q] not in set(already)]
    fresh = [q for q in rows if new_points.ids[q] not in index]
    ctx_opts = ctx.get("options", {})
    q_all = np.array(rows, dtype=np.int64)
    enu = block.frame.enu_from_geodetic(new_points.lon_deg[q_all], new_points.lat_deg[q_all], new_points.h_m[q_all])  # fmt: skip
    sh = np.where(np.isfinite(new_points.sigma_xy_m[q_all]), new_points.sigma_xy_m[q_all], float(ctx_opts.get("gcp_sigma_h_m", 0.02)))  # fmt: skip
    sv = np.where(np.isfinite(new_points.sigma_h_m[q_all]), new_points.sigma_h_m[q_all], float(ctx_opts.get("gcp_sigma_v_m", 0.05)))  # fmt: skip
    dropped: list[str] = []
    if new_obs is not None and len(new_obs):
        img = {n: i for i, n in enumerate(block.image_names)}
        # marks in images the block does not hold (an ODM gcp_list lists every photo of the
        # survey) are left out, as `adjust frame` leaves them out
        in_block = np.array([i in img for i in new_obs.image], dtype=bool)
        if not in_block.all():
            dropped = sorted({i for i, ok in zip(new_obs.image, in_block, strict=True) if not ok})
            new_obs = new_obs.select(in_block)
        have = {(block.image_names[i], block.point_names[j]) for i, j in zip(block.obs_image, block.obs_point, strict=True)}  # fmt: skip
        old = [(i, p) for i, p in zip(new_obs.image, new_obs.point, strict=True)
               if p in index and (i, p) not in have]  # fmt: skip
        if old:
            raise InvalidInputError(
                f"frame session: observations {old[:5]} are new observations of points already in the "
                "block; they change its tie structure (re-run `blockgraph adjust frame`)"
            )
        # (observations the block already holds, e.g. a check point's marks repeated in a
        # gcp_list, are known: nothing to add)
    if fresh:
        names = [new_points.ids[q] for q in fresh]
        pos = [rows.index(q) for q in fresh]
        if new_obs is None or not len(new_obs):
            raise InvalidInputError(f"frame session: new points {names[:5]} need their image observations (--observations)")  # fmt: skip
        wanted = set(names)
        ks = [k for k, p in enumerate(new_obs.point) if p in wanted]
        saved = with_new_points(
            saved, names, enu[pos], sh[pos], sv[pos], [img[new_obs.image[k]] for k in ks],
            [new_obs.point[k] for k in ks], np.column_stack([new_obs.col[ks], new_obs.row[ks]]),
            new_obs.sigma_px[ks],
        )  # fmt: skip
        block = saved.block
        index = {n: j for j, n in enumerate(block.point_names)}
    pj = [index[new_points.ids[q]] for q in rows]
    ties = [j for j in pj if block.point_roles[j] is PointRole.TIE]
    reports: list[Any] = []
    fallback: dict[str, Any] | None = None
    n_updates = 0
    t1 = t_open = time.perf_counter() - t_start
    reason: str | None = None
    solved: Any = None
    try:
        if not pj:  # nothing new (every listed GCP is one already): the saved solution stands
            result = saved
        else:
            session = FrameSession(block, saved.options, result=saved, marginalize_ties=not ties)
            t_open = time.perf_counter() - t_start
            # an update the session cannot follow (RTK GCPs arriving on a GPS-only block move it
            # by metres, beyond its once-expanded models) is replaced by the session's own
            # batch re-solve of the grown block (FrameSession.add_gcps, on_failure="batch")
            reports = [session.add_gcps(pj, enu, sh, sv)]
            if reports[-1].fallback is not None:
                print(f"warning: {reports[-1].fallback}", file=sys.stderr)
                fallback = {
                    "to": "batch",
                    "reason": reports[-1].fallback,
                    "batch_s": session.fallback_batch_s,
                }
            t1 = time.perf_counter()
            result = session.result()
            n_updates = len(session.history)
    except UnderconstrainedError as exc:
        # iSAM2 (no damping) cannot factor the block where the batch's LM can (measured: the
        # real ODM COPR kite block, GCP-only, nearly collinear GCPs at 3 m / 50 m)
        reason = str(exc)
        solved = getattr(exc, "batch_result", None)  # the session's fallback solved it already
        solved_s = float(getattr(exc, "batch_s", float("nan")))
    update_s = sum(r.update_s for r in reports)
    if reason is not None:
        # the batch re-solve of the grown block replaces the session
        t_b = time.perf_counter()
        if solved is None:
            print(f"warning: {reason}; re-solving the grown block in batch", file=sys.stderr)
            solved = adjust_frame_block(block_with_gcps(block, pj, enu, sh, sv), saved.options)
            batch_s = time.perf_counter() - t_b
        else:
            print(f"warning: {reason}", file=sys.stderr)
            batch_s = solved_s
        result = solved
        fallback = {"to": "batch", "reason": reason, "batch_s": batch_s}
        # the update's time is what replaced it (from the session's open)
        update_s = time.perf_counter() - t_start - t_open
        t1 = time.perf_counter()
    result_s = time.perf_counter() - t1
    batch_timing = dict(ctx.get("batch_timing", {}))
    _archive_report(out)
    summary = _steps_summary(reports) or "nothing to update"
    if fallback is not None:
        summary = "the incremental update could not run or follow; replaced by a batch re-solve"
    timing = {**batch_timing, "update_s": update_s, "solve_s": float(saved.solve_s), "open_s": t_open,
              "result_s": result_s, "total_s": time.perf_counter() - t_start}  # fmt: skip
    update_info: dict[str, Any] = {
        "summary": summary, "new_gcps": [new_points.ids[q] for q in rows], "already_gcps": already,
        "new_points": [new_points.ids[q] for q in fresh], "steps": [r.as_dict() for r in reports],
        "n_updates": n_updates,
    }  # fmt: skip
    if fallback is not None:
        update_info["fallback"] = fallback
    if dropped:
        update_info["marks_in_other_images"] = dropped  # not in the block: left out
    extra = {"georeferencing": ctx.get("georeferencing"), "session": "frame_session.pkl",
             "update": update_info}  # fmt: skip

    def keep_session(stage: Path) -> None:
        save_frame_session(stage, result, **ctx)

    return write_frame_outputs(
        result, out, ctx.get("crs", "EPSG:4979"), ctx.get("options", {}), timing, extra,
        ctx.get("geoid_undulation_m"), plots=plots, extra_files=keep_session,
    )  # fmt: skip

"""``blockgraph update DIR`` on a UAV frame session (the folder of ``blockgraph adjust frame --out
DIR``, holding ``frame_session.pkl``): :func:`update_frame` turns existing check (or tie) points into
GCPs with surveyed coordinates from ``--points`` (WGS84, ellipsoidal heights) or an ODM
``gcp_list.txt`` (``--gcps``), or adds new GCPs with their image observations, through a
:class:`~blockgraph.solvers.frame_session.FrameSession`, and rewrites the folder's outputs the way
:mod:`blockgraph.cli.update` does for satellite sessions."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.cli.update_common import (
    _archive_report,
    _m,
    _positive,
    _s,
    _steps_summary,
    _warn_unconverged,
)

__all__ = ["update_frame"]


def _print_frame_report(report: dict[str, Any], out_dir: Path) -> int:
    t, c = report["timing"], report["checkpoints"]
    print(f"update: {report['update']['summary']}")
    _warn_unconverged(report, out_dir)
    if c.get("count"):
        print(f"check points ({c['count']}): plane {_m(c.get('rmse_plane_m'))}, height {_m(c.get('rmse_h_m'))}")  # fmt: skip
    print(f"update {t['update_s']:.3f} s (batch solve was {_s(t.get('solve_s'))}); wrote {out_dir}")
    return 0


def _odm_update_tables(gcp_list: Any, geoid_undulation_m: float | None, image_sigma_px: float) -> tuple[Any, Any]:  # fmt: skip
    """The rows of a read ODM gcp_list (GCPs and ``role=check`` points) as points (WGS84,
    ellipsoidal: converted through the list's CRS and the session's geoid setting) and image
    observations tables."""
    from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole

    ctrl = gcp_list.to_control(geoid_undulation_m)
    keep = [q for q, r in enumerate(ctrl.roles) if r in (PointRole.GCP, PointRole.CHECK)]
    ll = ctrl.lonlath[keep] if keep else np.zeros((0, 3))
    pts = GroundPoints(tuple(ctrl.names[q] for q in keep), tuple(ctrl.roles[q] for q in keep),
                       ll[:, 0], ll[:, 1], ll[:, 2], ctrl.sigma_h_m[keep], ctrl.sigma_v_m[keep])  # fmt: skip
    ks = [k for k, q in enumerate(ctrl.obs_point.tolist()) if q in set(keep)]
    obs = ImageObservations(tuple(ctrl.obs_image[k] for k in ks), tuple(ctrl.names[int(ctrl.obs_point[k])] for k in ks),
                            ctrl.obs_uv_px[ks, 0], ctrl.obs_uv_px[ks, 1], np.full(len(ks), float(image_sigma_px)))  # fmt: skip
    return pts, obs


#: a surveyed coordinate equal to the session's within this (m, per ENU axis) is the same: the
#: round-off of the geodetic / map CRS conversions (0.01 mm)
SAME_COORDINATE_M = 1e-5
#: a prior sigma equal to the session's within this relative tolerance is the same
SAME_SIGMA_REL = 1e-9


def _classify_rows(block: Any, pts: Any, enu: Any, sh: Any, sv: Any, source: str) -> dict[str, list[int]]:  # fmt: skip
    """What the ``pts`` rows (ENU ``enu``, sigmas ``sh``/``sv`` with the defaults filled in) do to
    the UAV session's ``block``: row indices per kind — ``fresh`` (new ids with role gcp),
    ``promoted`` (check or tie points made GCPs), ``corrected`` (GCPs given other coordinates or
    sigmas: their prior is replaced), ``already`` (GCP rows equal to the session's). Check rows of
    check points and tie rows of tie points that equal the session's change nothing; every other
    row (a role change, a new check or tie point, a check point moved) is refused, naming it:
    the session cannot apply it."""
    from blockgraph.errors import InvalidInputError
    from blockgraph.graphs.observations import PointRole

    index = {n: j for j, n in enumerate(block.point_names)}
    kinds: dict[str, list[int]] = {"fresh": [], "promoted": [], "corrected": [], "already": []}
    refused: list[str] = []

    def same_xyz(q: int, j: int) -> bool:
        return bool(np.all(np.abs(enu[q] - block.control_enu[j]) <= SAME_COORDINATE_M))

    def same_sigmas(q: int, j: int) -> bool:
        return bool(np.allclose([sh[q], sv[q]], [block.control_sigma_h_m[j], block.control_sigma_v_m[j]],
                                rtol=SAME_SIGMA_REL, atol=0.0))  # fmt: skip

    for q, pid in enumerate(pts.ids):
        role, j = pts.roles[q], index.get(pid)
        old = None if j is None else block.point_roles[j]
        if role is PointRole.GCP:
            if j is None:
                kinds["fresh"].append(q)
            elif old is not PointRole.GCP:
                kinds["promoted"].append(q)
            elif same_xyz(q, j) and same_sigmas(q, j):
                kinds["already"].append(q)
            else:
                kinds["corrected"].append(q)
        elif j is None:
            refused.append(f"{pid!r} (a new {role.value} point)")
        elif old is not role:
            refused.append(f"{pid!r} ({old.value} -> {role.value})")  # type: ignore[union-attr]
        elif role is PointRole.CHECK and not same_xyz(q, j):
            d = float(np.max(np.abs(enu[q] - block.control_enu[j])))
            refused.append(f"{pid!r} (a check point {d:.3g} m from the session's coordinates)")
    if refused:
        raise InvalidInputError(
            f"frame session: {source} rows {', '.join(refused[:5])}"
            f"{' ...' if len(refused) > 5 else ''}: a UAV session's update makes points GCPs (rows with "
            "role gcp: new GCPs with their image marks, check or tie points made GCPs, GCPs with corrected "
            "coordinates or sigmas); it cannot take control away, add check or tie points or move a check "
            "point (run `blockgraph adjust frame` on the changed tables, or leave those rows out)"
        )  # fmt: skip
    return kinds


def update_frame(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool = True,
                 gcp_list: Any = None, image_sigma_px: float | None = None, gcp_sigma_xy_m: float | None = None,
                 gcp_sigma_h_m: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Make points of the UAV session in ``out_dir`` GCPs (``new_points`` rows with role ``gcp``:
    surveyed WGS84 lon/lat/ellipsoidal h, optional sigmas): existing check or tie points, or new
    points whose image observations come in ``new_obs`` (two or more images each) — or all of it
    from ``gcp_list``, a read ODM GCP list (image sigma ``image_sigma_px``, default the
    session's ``adjust frame --image-sigma``); update the
    session with a :class:`~blockgraph.solvers.frame_session.FrameSession`, rewrite the folder's
    outputs (previous report.json to ``history/``) and save the session again; the new report.
    ``gcp_sigma_xy_m``, ``gcp_sigma_h_m``: horizontal and vertical sigmas of the rows without one
    (default: the session's ``adjust frame --gcp-sigma-h/--gcp-sigma-v``).

    A gcp row of a GCP of the session with other coordinates or sigmas (beyond round-off:
    ``SAME_COORDINATE_M``, ``SAME_SIGMA_REL``) corrects it: its prior is replaced (report.json
    ``update.corrected_gcps``); rows equal to the session's change nothing
    (``update.already_gcps`` for GCPs; check rows of its check points and tie rows of its tie
    points are not reported).

    Not supported (a named :class:`~blockgraph.errors.InvalidInputError`, the folder unchanged):
    a GCP or check point made a check or tie point, new check or tie points, a check point's
    coordinates corrected; new observations of points that are already in the block (they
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
    ctx_opts = ctx.get("options", {})
    if gcp_list is not None:  # a read ODM gcp_list: through its CRS and the session's geoid setting
        if image_sigma_px is None:
            image_sigma_px = _positive(ctx_opts.get("image_sigma_px")) or 1.0
        new_points, new_obs = _odm_update_tables(gcp_list, ctx.get("geoid_undulation_m"), image_sigma_px)  # fmt: skip
    if new_points is None or not len(new_points.ids):
        raise InvalidInputError(
            "blockgraph update (frame session): give --points with role gcp rows"
        )
    block = saved.block
    index = {n: j for j, n in enumerate(block.point_names)}
    has = new_points.has_coordinates
    enu_all = np.full((len(new_points.ids), 3), np.nan)
    if has.any():
        enu_all[has] = np.reshape(block.frame.enu_from_geodetic(new_points.lon_deg[has], new_points.lat_deg[has], new_points.h_m[has]), (-1, 3))  # fmt: skip
    # rows without sigmas get the defaults (--gcp-sigma-xy/-h, else the session's): a GCP row
    # without sigmas equals the session's GCP when its sigmas are those defaults
    sh_all = np.where(np.isfinite(new_points.sigma_xy_m), new_points.sigma_xy_m, float(gcp_sigma_xy_m or ctx_opts.get("gcp_sigma_h_m", 0.02)))  # fmt: skip
    sv_all = np.where(np.isfinite(new_points.sigma_h_m), new_points.sigma_h_m, float(gcp_sigma_h_m or ctx_opts.get("gcp_sigma_v_m", 0.05)))  # fmt: skip
    source = str(gcp_list.path) if gcp_list is not None and getattr(gcp_list, "path", None) else "--points"  # fmt: skip
    kinds = _classify_rows(block, new_points, enu_all, sh_all, sv_all, source)
    # the rows the session applies, in the table's order: new GCPs, check / tie points made GCPs
    # and corrected GCPs (FrameSession.add_gcps replaces the prior of a point that is a GCP)
    applied = set(kinds["fresh"]) | set(kinds["promoted"]) | set(kinds["corrected"])
    rows = [q for q in range(len(new_points.ids)) if q in applied]
    fresh = kinds["fresh"]
    already = [new_points.ids[q] for q in kinds["already"]]
    corrected = [new_points.ids[q] for q in kinds["corrected"]]
    enu, sh, sv = enu_all[rows], sh_all[rows], sv_all[rows]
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
        "summary": summary, "new_gcps": [new_points.ids[q] for q in rows if new_points.ids[q] not in corrected],
        "corrected_gcps": corrected, "already_gcps": already,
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

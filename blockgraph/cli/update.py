"""``blockgraph update DIR --points new_points.csv --observations new_obs.csv``: continue an adjustment.

``DIR`` is the output folder of ``blockgraph adjust satellite ... --out DIR`` (or of
``blockgraph adjust frame ... --out DIR``: :func:`update_frame`, in :mod:`blockgraph.cli.update_frame`); its ``session.pkl``
(written by :func:`blockgraph.solvers.incremental.save_session`) holds the block, the options and
the solution. New GCPs (rows with role ``gcp``: new ids, or existing tie/check ids that become
control), new tie points and new observations update the solution with iSAM2
(:class:`~blockgraph.solvers.incremental.AdjustmentSession`) instead of re-solving. The previous
``report.json`` is copied to ``DIR/history/report_NNN.json``; the new one carries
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
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.cli.block_run import INPUT_OPTIONS
from blockgraph.cli.update_common import (
    SAME_MARK_PX,
    _archive_report,
    _image_sigma,
    _m,
    _next_update_count,
    _previous_report,
    _print_update,
    _steps_summary,
    _unchanged,
    cli_reports,
    session_options,
    unconverged_warnings,
)
from blockgraph.cli.update_frame import _print_frame_report, update_frame
from blockgraph.solvers.session_report import UNCONVERGED_NOTICE

__all__ = ["register", "update_satellite", "update_frame"]


DESCRIPTION = """\
Update a satellite adjustment with new GCPs, tie points and observations, or a UAV frame
adjustment with new GCPs (incremental iSAM2 update of the saved session; no re-solve).

  DIR                  output folder of `blockgraph adjust satellite --out DIR` (holds session.pkl)
                       or of `blockgraph adjust frame --out DIR` (holds frame_session.pkl; there
                       --points rows with role gcp (WGS84, ellipsoidal heights) make existing
                       check/tie points GCPs, or add new GCPs whose image observations (2+ images)
                       come in --observations)
  --points FILE        points.csv rows to add: id,role,lon_deg,lat_deg,h_m[,sigma_xy_m,sigma_h_m]
                       (sigma_xy_m horizontal, sigma_h_m HEIGHT, in satellite and UAV sessions
                       alike); role gcp on an existing tie/check id turns it into control; satellite
                       sessions: a gcp row of an existing GCP with other coordinates or sigmas
                       corrects it (its prior is removed and added again), a check row of an
                       existing check point corrects its coordinates, new check points (and new
                       observations of check points) are evaluated, not used in the solve; UAV
                       sessions: a gcp row of an existing GCP with other coordinates or sigmas
                       corrects it; new check/tie points, moved check points and role changes
                       are refused (the file and the point ids named), as are changed marks of
                       pairs the session holds (the --observations / --gcps file and line);
                       rows equal to the session's change nothing (DIR is left as it is)
  --observations FILE  obs.csv rows to add: image,point,col,row[,sigma_px]
  --gcps FILE          UAV sessions only: the new GCPs as an ODM gcp_list.txt (map CRS header,
                       one line per image mark), e.g. the file ODM users edit; replaces
                       --points/--observations. Its per-point sigmas are `sigma_h_m=` HORIZONTAL
                       and `sigma_v_m=` vertical (the gcp_list extension `adjust frame` reads):
                       the same name sigma_h_m is the height sigma in --points (points.csv)
  (satellite sessions adjusted with --geoid-undulation N take the new rows' heights as geoid
  heights too: h = H + N with the session's N)
  --image-sigma PX     image sigma of new observations without sigma_px (default: the session's,
                       the `adjust --image-sigma` recorded in report.json options.image_sigma_px)
  GCP sigmas of new GCPs without their own, with the flags of the command that made the session
  (default: the session's, those that command was run with):
  --gcp-sigma-xy M     satellite sessions (`adjust satellite`): horizontal sigma (sigma_xy_m)
  --gcp-sigma-h M      satellite sessions: height sigma (sigma_h_m); UAV sessions (`adjust
                       frame`): horizontal sigma (--gcp-sigma-xy is accepted for it too)
  --gcp-sigma-v M      UAV sessions: vertical sigma (as `adjust frame --gcp-sigma-v`)
  --max-iterations N   satellite sessions: this update's iterations in its final robust stage
                       (default: the session's, 10; new factors' intermediate stages add at most
                       4 each). An update that ends at its budget says so (report.json
                       update.steps[].converged, and a warning); its estimate is still saved

Examples:
  blockgraph update sat_out --points new_gcps.csv --observations new_obs.csv
  blockgraph update uav_out --gcps gcp_list_v2.txt

The previous report.json is copied to DIR/history/; the new report.json has timing.update_s (the
update) beside timing.solve_s (the batch solve it continues). An update the session cannot
follow is replaced by a batch re-solve of the grown block, with a warning and the reason in
report.json update.fallback (with the batch's iterations and termination; a batch that stopped
at its iteration limit is warned about too). That key exists only after a fallback: an update
that ran incrementally has none, and its update.steps[].fallback are null. Fallbacks: a UAV block the new GCPs move by metres (the first RTK GCPs on a
GPS-only block: the update diverges) or whose datum iSAM2 cannot factor, a satellite solution
that is no longer practically determined (if the batch is undetermined too: an error, DIR
unchanged). The folder stays a session either way.

Security: session.pkl and frame_session.pkl are Python pickles, loaded by this command; loading a
crafted pickle runs arbitrary code. Only update session folders you (or someone you trust) wrote.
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
    p.add_argument("--image-sigma", type=float, metavar="PX",
                   help="image sigma where obs.csv (or the gcp_list) gives none (default: the session's, "
                        "report.json options.image_sigma_px, i.e. the `adjust --image-sigma` it was run with)")  # fmt: skip
    p.add_argument("--gcp-sigma-xy", type=float, metavar="M",
                   help="horizontal sigma of the new GCPs where their rows give none (default: the session's)")  # fmt: skip
    p.add_argument("--gcp-sigma-h", type=float, metavar="M",
                   help="satellite sessions: height sigma, as `adjust satellite --gcp-sigma-h`; UAV sessions: "
                        "horizontal sigma, as `adjust frame --gcp-sigma-h` (default: the session's)")  # fmt: skip
    p.add_argument("--gcp-sigma-v", type=float, metavar="M",
                   help="UAV sessions: vertical sigma, as `adjust frame --gcp-sigma-v` (default: the session's)")  # fmt: skip
    p.add_argument("--gcps", type=Path, metavar="FILE",
                   help="UAV sessions: new GCPs as an ODM gcp_list.txt (any CRS, with their image marks; its "
                        "sigma_h_m= is the horizontal sigma, sigma_v_m= the vertical), instead of --points/--observations")  # fmt: skip
    p.add_argument("--max-iterations", type=int, metavar="N",
                   help="satellite sessions: this update's iterations in its final robust stage (default: the session's, 10)")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip residuals.png")
    p.set_defaults(func=run)


def _gcp_sigma_flags(given: dict[str, float | None], frame: bool) -> dict[str, float | None]:
    """The horizontal (``gcp_sigma_xy``) and height (``gcp_sigma_h``) sigmas of new GCPs from the
    flags, read as the command that made the session reads them: `adjust satellite` --gcp-sigma-xy
    (horizontal) / --gcp-sigma-h (height); `adjust frame` --gcp-sigma-h (horizontal) /
    --gcp-sigma-v (vertical). Before, a UAV session read --gcp-sigma-h as the height sigma: a UAV
    user passing `adjust frame`'s flags got the value on the other axis."""
    from blockgraph.errors import InvalidInputError

    xy, h, v = given["gcp_sigma_xy"], given["gcp_sigma_h"], given["gcp_sigma_v"]
    if not frame:
        if v is not None:
            raise InvalidInputError("blockgraph update: --gcp-sigma-v is for UAV sessions (as `adjust frame`); a satellite "
                                    "session's height sigma is --gcp-sigma-h (as `adjust satellite`)")  # fmt: skip
        return {"gcp_sigma_xy": xy, "gcp_sigma_h": h}
    if h is not None and v is None:
        # (until 2026-12-13 a UAV session read --gcp-sigma-h as the height sigma: say which it is)
        print("note: a UAV session reads --gcp-sigma-h as the horizontal GCP sigma, as `adjust frame` does; "
              "the vertical one is --gcp-sigma-v", file=sys.stderr)  # fmt: skip
    if xy is not None and h is not None:
        raise InvalidInputError("blockgraph update: a UAV session reads --gcp-sigma-h as the horizontal sigma (as "
                                "`adjust frame`), and --gcp-sigma-xy is the same: give one of them, and the vertical "
                                "sigma as --gcp-sigma-v")  # fmt: skip
    return {"gcp_sigma_xy": h if h is not None else xy, "gcp_sigma_h": v}


def run(args: argparse.Namespace) -> int:
    from blockgraph.errors import InvalidInputError
    from blockgraph.io.tables import (
        observations_without_sigma,
        read_observations_csv,
        read_points_csv,
    )
    from blockgraph.solvers.frame_session import FRAME_SESSION_FILE
    from blockgraph.solvers.incremental import SESSION_FILE

    d = Path(args.dir)
    if not d.exists():
        raise InvalidInputError(f"{d}: no such folder (give the output folder of `blockgraph adjust satellite|frame ... --out DIR`)")  # fmt: skip
    if not d.is_dir():
        raise InvalidInputError(f"{d}: a file, not an output folder (give the folder of `blockgraph adjust satellite|frame ... --out DIR`)")  # fmt: skip
    frame = (d / FRAME_SESSION_FILE).is_file()
    if not frame and not (d / SESSION_FILE).is_file():
        raise InvalidInputError(
            f"{d}: not a session folder (neither {SESSION_FILE} nor {FRAME_SESSION_FILE}): `blockgraph update` "
            "continues the output folder of `blockgraph adjust satellite ... --out DIR` or "
            "`blockgraph adjust frame ... --out DIR`"
        )  # fmt: skip
    rep = d / "report.json"
    if rep.exists():
        # the options the session was run with (image / GCP sigmas, geoid undulation) are read
        # from it; a damaged one would silently give the new rows other defaults (before: the
        # update ran, and archived the damaged report as the session's)
        try:
            json.loads(rep.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InvalidInputError(
                f"{rep}: cannot be read ({exc}): an update takes the options its session was run "
                f"with from it; restore it (e.g. the newest {d / 'history'}/report_NNN.json) or re-run "
                "`blockgraph adjust`"
            ) from None
    max_it = getattr(args, "max_iterations", None)
    if max_it is not None:
        if frame:
            raise InvalidInputError("blockgraph update: --max-iterations is for satellite sessions (a UAV update re-expands only what it changes and has no iteration budget)")  # fmt: skip
        if max_it < 1:
            raise InvalidInputError(f"blockgraph update: --max-iterations must be at least 1, got {max_it}")  # fmt: skip
    image_sigma = getattr(args, "image_sigma", None)
    given = {k: getattr(args, k, None) for k in ("gcp_sigma_xy", "gcp_sigma_h", "gcp_sigma_v")}
    from blockgraph.cli.block_run import check_positive

    check_positive(args, ("--image-sigma", "--gcp-sigma-xy", "--gcp-sigma-h", "--gcp-sigma-v"), "blockgraph update: ")  # fmt: skip
    gsig = _gcp_sigma_flags(given, frame)
    if getattr(args, "gcps", None) is not None:
        if not frame:
            raise InvalidInputError("blockgraph update: --gcps (ODM gcp_list.txt) is for UAV sessions (`adjust frame --out DIR`); satellite blocks take --points/--observations")  # fmt: skip
        if args.points is not None or args.observations is not None:
            raise InvalidInputError(
                "blockgraph update: give either --gcps or --points/--observations"
            )
        from blockgraph.io.odm_gcp import read_odm_gcp_list

        report = update_frame(args.dir, None, None, gcp_list=read_odm_gcp_list(args.gcps),
                              image_sigma_px=_image_sigma(args.dir, image_sigma), plots=not args.no_plots,
                              gcp_sigma_xy_m=gsig["gcp_sigma_xy"], gcp_sigma_h_m=gsig["gcp_sigma_h"])  # fmt: skip
        return _print_frame_report(report, args.dir)
    if args.points is None and args.observations is None:
        raise InvalidInputError("blockgraph update: give --points and/or --observations")
    pts = read_points_csv(args.points) if args.points else None
    n_geoid = session_options(args.dir).get("points_geoid_undulation_m")
    if pts is not None and not frame and isinstance(n_geoid, (int, float)):
        # the session's surveyed heights were geoid heights (`adjust --geoid-undulation`): so are
        # the new rows', made ellipsoidal with the same undulation
        from blockgraph.cli.block_run import ellipsoidal_heights

        pts = ellipsoidal_heights(pts, float(n_geoid))
    # the session's default sigma only where a row needs one (no warning about a missing default
    # when every row gives its sigma_px)
    obs_sigma = (
        _image_sigma(args.dir, image_sigma)
        if args.observations and observations_without_sigma(args.observations)
        else image_sigma
    )
    obs = (
        read_observations_csv(args.observations, default_sigma_px=obs_sigma or 1.0)
        if args.observations
        else None
    )
    if frame:
        return _print_frame_report(
            update_frame(args.dir, pts, obs, plots=not args.no_plots, gcp_sigma_xy_m=gsig["gcp_sigma_xy"],
                         gcp_sigma_h_m=gsig["gcp_sigma_h"], points_source=args.points),
            args.dir,
        )  # fmt: skip
    report = update_satellite(args.dir, pts, obs, plots=not args.no_plots, max_iterations=max_it,
                              image_sigma_px=obs_sigma, gcp_sigma_xy_m=gsig["gcp_sigma_xy"],
                              gcp_sigma_h_m=gsig["gcp_sigma_h"])  # fmt: skip
    c = report["checkpoints"]
    checks = (
        f"check points ({c['count']}): {c['rmse_px']:.3f} px; plane {_m(c.get('rmse_plane_m'))}, "
        f"height {_m(c.get('rmse_h_m'))}"
        if c.get("count")
        else None
    )
    # (a GCP prior's outlier has no image; the residuals against the survey are in residuals.csv)
    return _print_update(report, args.dir, checks=checks, prior_rejected=lambda o: o.get("image") is None,
                         hint="coordinates (residuals.csv dcol_surveyed_px, drow_surveyed_px)",
                         fallback_s=report.get("timing", {}).get("fallback_batch_s"))  # fmt: skip


@dataclass
class _PointChanges:
    """What the rows of an update's points.csv change in a satellite session's points."""

    new_gcps: list[str] = field(default_factory=list)
    """New ids with role gcp, and existing tie/check points that become GCPs."""
    corrected_gcps: list[str] = field(default_factory=list)
    """GCPs of the solve whose coordinates or sigmas the rows change."""
    new_checks: list[str] = field(default_factory=list)
    corrected_checks: list[str] = field(default_factory=list)
    new_ties: list[str] = field(default_factory=list)


def _fill_gcp_sigmas(pts: Any, sigma_xy_m: float | None, sigma_h_m: float | None) -> Any:
    """``pts`` with the missing sigmas of its GCP rows set to ``sigma_xy_m`` / ``sigma_h_m``
    (``None``: left missing, i.e. the session's defaults)."""
    from dataclasses import replace

    from blockgraph.graphs.observations import PointRole

    gcp = np.array([r is PointRole.GCP for r in pts.roles], dtype=bool)
    out = pts
    for f, v in (("sigma_xy_m", sigma_xy_m), ("sigma_h_m", sigma_h_m)):
        if v is not None:
            col = np.asarray(getattr(pts, f), dtype=float)
            out = replace(out, **{f: np.where(gcp & ~np.isfinite(col), float(v), col)})
    return out


def _merge_points(old: Any, new: Any, solve_gcps: set[str] | None = None,
                  default_sigmas: tuple[float, float] = (np.nan, np.nan)) -> tuple[Any, _PointChanges]:  # fmt: skip
    """Points of ``old`` with the rows of ``new`` applied, and what changed.

    New ids are appended (any role). Role gcp on an existing point outside ``solve_gcps`` (the
    GCPs of the solve; default: the points with role gcp) makes it a GCP; on a GCP of the solve
    it corrects its coordinates and sigmas where they differ (missing sigmas are
    ``default_sigmas``, the session's). Role check on a check point corrects its coordinates.
    Rows equal to ``old``'s change nothing; other role changes (a GCP or tie point made a check
    or tie point) are refused with a named error.
    """
    from blockgraph.errors import InvalidInputError
    from blockgraph.graphs.observations import GroundPoints, PointRole

    if solve_gcps is None:
        solve_gcps = {p for p, r in zip(old.ids, old.roles, strict=True) if r is PointRole.GCP}
    ids = list(old.ids)
    roles = list(old.roles)
    fields = ("lon_deg", "lat_deg", "h_m", "sigma_xy_m", "sigma_h_m")
    cols = {f: [float(v) for v in getattr(old, f)] for f in fields}
    index = {p: j for j, p in enumerate(ids)}
    ch = _PointChanges()
    refused: list[str] = []

    def differs(j: int, q: int, sigmas: bool) -> bool:
        a = np.array([cols[f][j] for f in fields[:3]])
        b = np.array([float(getattr(new, f)[q]) for f in fields[:3]])
        same = (np.abs(a - b) <= np.array([1e-10, 1e-10, 1e-6])) | (np.isnan(a) & np.isnan(b))
        if not same.all():  # 1e-10 deg: 0.01 mm
            return True
        if not sigmas:
            return False
        for f, d in zip(fields[3:], default_sigmas, strict=True):
            x, y = cols[f][j], float(getattr(new, f)[q])
            x, y = (x if np.isfinite(x) else d), (y if np.isfinite(y) else d)
            if not (
                x == y or (np.isnan(x) and np.isnan(y)) or abs(x - y) <= 1e-12 * max(abs(x), abs(y))
            ):
                return True
        return False

    def take(j: int, q: int) -> None:
        for f in fields:
            cols[f][j] = float(getattr(new, f)[q])

    for q, pid in enumerate(new.ids):
        role = new.roles[q]
        j = index.get(pid)
        if j is None:
            index[pid] = len(ids)
            ids.append(pid)
            roles.append(role)
            for f in fields:
                cols[f].append(float(getattr(new, f)[q]))
            {PointRole.GCP: ch.new_gcps, PointRole.CHECK: ch.new_checks, PointRole.TIE: ch.new_ties}[role].append(pid)  # fmt: skip
        elif role is PointRole.GCP:
            if pid not in solve_gcps:
                roles[j] = role
                take(j, q)
                ch.new_gcps.append(pid)
            elif differs(j, q, sigmas=True):
                take(j, q)
                ch.corrected_gcps.append(pid)
        elif role is PointRole.CHECK and old.roles[j] is PointRole.CHECK and pid not in solve_gcps:
            if differs(j, q, sigmas=False):
                take(j, q)
                ch.corrected_checks.append(pid)
        elif role is not old.roles[j] or (role is PointRole.CHECK and pid in solve_gcps):
            refused.append(f"{pid} ({old.roles[j].value} -> {role.value})")
    if refused:
        raise InvalidInputError(
            f"blockgraph update: refused: points {', '.join(refused[:5])}{' ...' if len(refused) > 5 else ''} change "
            "role in a way an update cannot apply. An update only adds to the adjustment: new points, existing tie "
            "or check points made GCPs (role gcp), corrected coordinates of GCPs and check points. It cannot take "
            "anything out of the solve (a GCP's control, a tie point's rays: check points are never in the solve) "
            "or bring a check point's rays in as a tie point. Run `blockgraph adjust` on the changed table, or "
            "leave those rows out"
        )  # fmt: skip
    return GroundPoints(tuple(ids), tuple(roles), *(np.array(cols[f]) for f in fields)), ch


def update_satellite(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool = True,
                     max_iterations: int | None = None, image_sigma_px: float | None = None,
                     gcp_sigma_xy_m: float | None = None, gcp_sigma_h_m: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Apply new points/observations to the session in ``out_dir``, rewrite its outputs; the new
    report. ``max_iterations``: this update's budget (the saved session keeps its own).

    ``new_points`` rows (see :func:`_merge_points`): new GCPs and tie/check points that become GCPs
    are added with their observations (``add_gcps``); GCPs of the solve given other coordinates
    or sigmas are corrected (``remove_gcps``, then ``add_gcps`` with the new values: what the
    batch run of the corrected table solves); new check points and new observations of check
    points are evaluated, not used in the solve. ``new_obs`` of tie points and GCPs are added
    (``add_observations``). ``image_sigma_px``: the image sigma ``new_obs`` rows without one were
    given (recorded in report.json ``update.image_sigma_px``; ``options.image_sigma_px`` stays the
    session's). ``gcp_sigma_xy_m``, ``gcp_sigma_h_m``: the sigmas of new GCP rows without one
    (default: the session's ``SatelliteOptions``). An update that fails or leaves the block
    practically undetermined is replaced by the batch re-solve of the grown block (report.json
    ``update.fallback``); if that is undetermined too, :class:`UnderconstrainedError` and the
    folder is left as it was.
    """
    from blockgraph.analysis.accuracy import point_errors, summarise
    from blockgraph.analysis.satellite import (
        SatelliteAdjustment,
        check_practically_determined,
        control_warnings,
        corrected_models,
        strip_shift_warnings,
        write_satellite_outputs,
    )
    from blockgraph.errors import InvalidInputError, UnderconstrainedError
    from blockgraph.graphs.observations import ImageObservations, PointRole
    from blockgraph.graphs.satellite_block import ProblemInfo, SatelliteBlock
    from blockgraph.io.outputs import to_jsonable
    from blockgraph.io.tables import atomic_write_text
    from blockgraph.sensors.rpc.correction import write_back
    from blockgraph.solvers.incremental import (
        SESSION_FILE,
        ImplausibleObservationError,
        open_session,
        save_session,
    )

    out = Path(out_dir)
    t_start = time.perf_counter()
    prev_options = session_options(out)
    session, ctx = open_session(out)
    if not all(k in ctx for k in ("block", "satellite_options", "info")):
        raise InvalidInputError(
            f"blockgraph update: {out / 'session.pkl'} is a bare AdjustmentSession (saved by the API "
            "without its block and options): `blockgraph update` continues the folder of `blockgraph "
            "adjust satellite`, or of save_session(satellite_adjustment, DIR); reopen this one with "
            "AdjustmentSession.open and update it in Python"
        )
    block: SatelliteBlock = ctx["block"]
    sopts = ctx["satellite_options"]
    info0: ProblemInfo = ctx["info"]
    batch_timing = dict(ctx.get("batch_timing", {}))
    # what the session's observations without a sigma were given (`adjust --image-sigma`) and
    # the geoid undulation of its survey heights (`adjust --geoid-undulation`), kept in the
    # rewritten report.json and in the session (a later update's defaults; review: N was dropped
    # by the first update, so the second read geoid heights as ellipsoidal)
    input_options = {k: v for k, v in {**prev_options, **ctx.get("input_options", {})}.items()
                     if k in INPUT_OPTIONS}  # fmt: skip
    t_open = time.perf_counter() - t_start
    prob = session.problem
    solve_gcps = {prob.point_names[j] for j in prob.gcp.point_index} if prob.gcp is not None else set()  # fmt: skip
    # ---------------------------------------------------------------- the updated block
    if new_points is not None:
        new_points = _fill_gcp_sigmas(new_points, gcp_sigma_xy_m, gcp_sigma_h_m)
        pts, ch = _merge_points(block.points, new_points, solve_gcps, (sopts.gcp_sigma_xy_m, sopts.gcp_sigma_h_m))  # fmt: skip
    else:
        pts, ch = block.points, _PointChanges()
    new_gcps = ch.new_gcps
    if new_obs is not None and len(new_obs):
        new_obs = _without_known_marks(block.observations, new_obs)
        # the same in-image check as `adjust satellite` (file and line, swapped columns named)
        from blockgraph.cli.adjust_satellite import check_observations_in_images

        check_observations_in_images(
            [m for m in block.models if m.name in set(new_obs.image)], new_obs
        )
    if not (ch.new_gcps or ch.corrected_gcps or ch.new_checks or ch.corrected_checks or ch.new_ties) and not (
        new_obs is not None and len(new_obs)
    ):  # fmt: skip
        # every row equals the session's: nothing is solved, archived or rewritten
        return _unchanged(_previous_report(out))
    obs = block.observations
    if new_obs is not None and len(new_obs):
        obs = ImageObservations.concatenate([obs, new_obs])
    nb = SatelliteBlock(block.models, pts, obs, block.strips, block.surface, block.image_extents)
    if sopts.gcp_ids is not None and new_gcps:
        from dataclasses import replace

        sopts = replace(sopts, gcp_ids=tuple(sopts.gcp_ids) + tuple(new_gcps))
    roles = dict(zip(pts.ids, pts.roles, strict=True))
    n_obs = dict.fromkeys(pts.ids, 0)
    for pid in obs.point:
        n_obs[pid] += 1
    unobserved = [pid for pid in new_gcps + ch.new_checks if not n_obs[pid]]
    for pid in unobserved:
        what = ("GCP", "a ground prior alone does not move the biases: give its image marks in "
                "--observations") if roles[pid] is PointRole.GCP else ("check point", "it is not evaluated")  # fmt: skip
        print(f"warning: new {what[0]} {pid} has no image observations; {what[1]}", file=sys.stderr)
    check_obs = (
        [(i, p) for i, p in zip(new_obs.image, new_obs.point, strict=True) if roles[p] is PointRole.CHECK]
        if new_obs is not None
        else []
    )  # fmt: skip
    # ---------------------------------------------------------------- the incremental update
    img_index = {m.name: i for i, m in enumerate(block.models)}
    frame = block.frame
    session_budget = session.max_iterations
    if max_iterations is not None:
        session.max_iterations = max_iterations
    t0 = time.perf_counter()
    reports: list[Any] = []
    try:
        with cli_reports("blockgraph.solvers.incremental", UNCONVERGED_NOTICE):  # (warned below)
            _incremental_steps(session, reports, ch, pts, obs, roles, new_obs is not None and len(new_obs) > 0,
                               sopts, img_index, frame, block, info0)  # fmt: skip
    except UnderconstrainedError as exc:
        # iSAM2 cannot factor a step (e.g. a corrected GCP that was the only control of its
        # image: removing it leaves the image free until it is added again)
        session.max_iterations = session_budget
        return _satellite_fallback(out, nb, sopts, reports, new_gcps, time.perf_counter() - t0, t_open, t_start,
                                   _point_names_in(exc, session.problem.point_names), plots, ch, input_options)  # fmt: skip
    except ImplausibleObservationError as exc:
        # a new mark hundreds of px from its survey (a blunder, col/row swapped): the session
        # cannot follow it; the batch's robust loss judges it, as `blockgraph adjust` would
        session.max_iterations = session_budget
        return _satellite_fallback(out, nb, sopts, reports, new_gcps, time.perf_counter() - t0, t_open, t_start,
                                   exc.detail, plots, ch, input_options,
                                   lead="the session cannot follow the new rows")  # fmt: skip
    update_s = time.perf_counter() - t0
    session.max_iterations = session_budget
    # ---------------------------------------------------------------- results and outputs
    t1 = time.perf_counter()
    try:
        # both raise where the updated solution is undetermined: singular point blocks (a point
        # whose rays the robust loss rejected) in the covariance, or bias sigmas past the limit
        result = session.result(covariance=True)
        check_practically_determined(result, sopts)
    except UnderconstrainedError as exc:
        # The update ended where the block is practically undetermined (measured: a Tukey
        # session on a table far noisier than its declared sigma slid to a lower minimum of the
        # redescending cost that rejects every ray of the image; a tie point promoted to GCP with
        # wrong coordinates rejects the rays of other ties). The batch re-solve of the grown
        # block, as `blockgraph adjust` runs it, replaces it (and raises if it is undetermined too).
        return _satellite_fallback(out, nb, sopts, reports, new_gcps, update_s, t_open, t_start,
                                   _point_names_in(exc, session.problem.point_names), plots, ch, input_options)  # fmt: skip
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
    # the GCPs the robust loss rejected, named (logged), as the batch run does
    warned = control_warnings(result, prob, sopts.robust.value)
    # the batch run's input warnings stand (its strip shifts are the session's); the steps that
    # ended at their budget (also on the console, from the report's steps)
    warnings = strip_shift_warnings(info0.strip_shifts) + warned
    warnings += unconverged_warnings({"steps": [r.as_dict() for r in reports]}, out)
    adj = SatelliteAdjustment(block=nb, options=sopts, info=info, result=result, models=models, errors=errors,
                              checkpoints=summarise(errors, PointRole.CHECK), gcps=summarise(errors, PointRole.GCP),
                              initial_checkpoints=initial, writeback=wb, timing=timing,
                              warnings=warnings)  # fmt: skip
    before = _previous_report(out)
    n_updates = _next_update_count(before)
    old_report = _archive_report(out)
    write_satellite_outputs(adj, out, plots=plots, input_options=input_options, fresh=False)
    report = json.loads(old_report.read_text())
    report["session"] = SESSION_FILE  # saved again below
    summary = _satellite_summary(_steps_summary(reports, bias_blocks=True), ch, check_obs)
    report["timing"] = {**report.get("timing", {}), "update_s": update_s, "solve_s": batch_timing.get("solve_s"),
                        "open_s": t_open, "result_s": result_s, "total_s": time.perf_counter() - t_start}  # fmt: skip
    report["update"] = {"summary": summary, **_changes_dict(ch, check_obs, unobserved, image_sigma_px),
                        "steps": [r.as_dict() for r in reports],
                        "n_updates": n_updates}  # fmt: skip
    atomic_write_text(old_report, json.dumps(to_jsonable(report), indent=2, allow_nan=False) + "\n")
    save_session(session, out, block=nb, satellite_options=sopts, info=info, batch_timing=batch_timing,
                 input_options=input_options)  # fmt: skip
    return report


def _without_known_marks(obs: Any, new_obs: Any) -> Any:
    """``new_obs`` without the rows the session holds already (the same (image, point) within
    ``SAME_MARK_PX``: the same table given again); a row that moves a mark of the session is an
    :class:`~blockgraph.errors.InvalidInputError` naming its file and line."""
    from blockgraph.errors import InvalidInputError

    have = {ip: k for k, ip in enumerate(zip(obs.image, obs.point, strict=True))}
    same: list[int] = []
    moved: list[int] = []
    for k, ip in enumerate(zip(new_obs.image, new_obs.point, strict=True)):
        if ip in have:
            q = have[ip]
            d = max(abs(new_obs.col[k] - obs.col[q]), abs(new_obs.row[k] - obs.row[q]))
            (same if d <= SAME_MARK_PX else moved).append(k)
    if moved:
        k = moved[0]
        q = have[(new_obs.image[k], new_obs.point[k])]
        raise InvalidInputError(
            f"{new_obs.where(k)} is already in the block at col {obs.col[q]:.6f}, row {obs.row[q]:.6f} "
            f"(here col {new_obs.col[k]:.6f}, row {new_obs.row[k]:.6f}; the same mark within {SAME_MARK_PX:g} px)"
            + (f"; {len(moved) - 1} more rows move a mark" if len(moved) > 1 else "")
            + ": an update adds observations; to change a mark, re-run `blockgraph adjust` with "
            "the corrected obs.csv"
        )  # fmt: skip
    if not same:
        return new_obs
    return new_obs.select(~np.isin(np.arange(len(new_obs)), same))


def _incremental_steps(session: Any, reports: list[Any], ch: _PointChanges, pts: Any, obs: Any,
                       roles: dict[str, Any], with_obs: bool, sopts: Any, img_index: dict[str, int],
                       frame: Any, block: Any, info0: Any) -> None:  # fmt: skip
    """The session's update steps for the changes ``ch`` and the grown observations ``obs``
    (their reports appended to ``reports``)."""
    from blockgraph.analysis.satellite import corrected_models
    from blockgraph.graphs.observations import PointRole
    from blockgraph.sensors.intersection import intersect

    if ch.corrected_gcps:
        # their priors, points and observations leave the solve; add_gcps below brings them
        # back with the corrected coordinates and sigmas
        reports.append(session.remove_gcps(ch.corrected_gcps))
    prob = session.problem
    in_solve = set(prob.point_names)
    pairs = {(prob.observations.images[i].name, prob.point_names[j])
             for i, j in zip(prob.observations.image_index, prob.observations.point_index, strict=True)}  # fmt: skip
    add = ch.new_gcps + ch.corrected_gcps
    want = set(add)
    ks = [k for k in range(len(obs)) if obs.point[k] in want and (obs.image[k], obs.point[k]) not in pairs]  # fmt: skip
    # a new GCP no image sees stays out of the solve, as the batch leaves it out (warned above)
    marked = {obs.point[k] for k in ks}
    add = [p for p in add if p in in_solve or p in marked]
    if add:
        j = pts.index_of(add)
        xyz = frame.enu_from_geodetic(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        sxy = np.where(np.isfinite(pts.sigma_xy_m[j]), pts.sigma_xy_m[j], sopts.gcp_sigma_xy_m)
        sh = np.where(np.isfinite(pts.sigma_h_m[j]), pts.sigma_h_m[j], sopts.gcp_sigma_h_m)
        want = set(add)
        ks = [k for k in ks if obs.point[k] in want]
        reports.append(session.add_gcps(
            add, xyz, sxy, sh,
            image_index=[img_index[obs.image[k]] for k in ks], obs_point_names=[obs.point[k] for k in ks],
            uv_px=np.column_stack([obs.col[ks], obs.row[ks]]), sigma_px=obs.sigma_px[ks],
        ))  # fmt: skip
        in_solve |= want
        pairs |= {(obs.image[k], obs.point[k]) for k in ks}
    if with_obs:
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


def _point_names_in(exc: Exception, point_names: Any) -> str:
    """The message of ``exc`` with the solver's point indices ("point 5") replaced by their ids."""
    import re

    names = list(point_names)

    def name(m: re.Match[str]) -> str:
        j = int(m.group(1))
        return names[j] if 0 <= j < len(names) else m.group(0)

    return re.sub(r"\bpoint (\d+)\b", name, str(exc))


def _satellite_summary(steps: str, ch: _PointChanges, check_obs: list[tuple[str, str]]) -> str:
    """report.json ``update.summary``: the solve's steps, then what changes only the evaluation."""
    parts = [steps] if steps else []
    if ch.new_checks:
        parts.append(f"{len(ch.new_checks)} new check points ({_ids(ch.new_checks)}): evaluated, not in the solve")  # fmt: skip
    if ch.corrected_checks:
        parts.append(f"corrected check point coordinates ({_ids(ch.corrected_checks)}): evaluated, not in the solve")  # fmt: skip
    if check_obs:
        parts.append(f"{len(check_obs)} new observations of check points: evaluated, not in the solve")  # fmt: skip
    return "; ".join(parts) or "nothing to update"


def _ids(ids: list[str]) -> str:
    return ", ".join(ids[:5]) + (f" and {len(ids) - 5} more" if len(ids) > 5 else "")


def _changes_dict(ch: _PointChanges, check_obs: list[tuple[str, str]], unobserved: list[str],
                  image_sigma_px: float | None) -> dict[str, Any]:  # fmt: skip
    """report.json ``update`` keys for the changes of the update's tables."""
    d: dict[str, Any] = {"new_gcps": ch.new_gcps, "corrected_gcps": ch.corrected_gcps,
                         "new_checks": ch.new_checks, "corrected_checks": ch.corrected_checks,
                         "new_check_observations": len(check_obs)}  # fmt: skip
    if unobserved:
        d["without_observations"] = unobserved
    if image_sigma_px is not None:
        d["image_sigma_px"] = image_sigma_px  # of the new observations without one
    return d


def _satellite_fallback(out: Path, nb: Any, sopts: Any, reports: list[Any], new_gcps: list[str], update_s: float,
                        t_open: float, t_start: float, reason: str, plots: bool, ch: _PointChanges | None = None,
                        input_options: dict[str, Any] | None = None,
                        lead: str = "the update left the block practically undetermined") -> dict[str, Any]:  # fmt: skip
    """Re-solve the grown block in batch after an update that left it practically undetermined:
    its outputs, a fresh session from the batch solution, and the report saying why. If the
    batch is undetermined too, :class:`UnderconstrainedError` saying so (the folder unchanged)."""
    from blockgraph.analysis.satellite import adjust_satellite, write_satellite_outputs
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.io.outputs import to_jsonable
    from blockgraph.io.tables import atomic_write_text

    said = f"{lead} ({reason}); re-solving the grown block in batch"
    print(f"warning: {said}", file=sys.stderr)
    t_b = time.perf_counter()
    try:
        adj = adjust_satellite(nb, sopts)
        adj = dataclasses.replace(adj, warnings=[said, *adj.warnings])  # (report.json keeps it)
    except UnderconstrainedError as exc:
        gcps = (ch.new_gcps + ch.corrected_gcps) if ch is not None else list(new_gcps)
        hint = f" (check the coordinates of the new or corrected GCPs {_ids(gcps)})" if gcps else ""
        raise UnderconstrainedError(
            f"the update is not applied ({out} is unchanged): the grown block is practically undetermined "
            f"in batch too{hint}: {exc}",
            free=exc.free,
        ) from exc
    batch_s = time.perf_counter() - t_b
    before = _previous_report(out)
    n_updates = _next_update_count(before)
    old_report = _archive_report(out)
    write_satellite_outputs(
        adj, out, plots=plots, session=True, input_options=input_options, fresh=False
    )  # a new session.pkl with it (the history stays: this update archived into it)
    report = json.loads(old_report.read_text())
    report["options"] = {**before.get("options", {}), **report.get("options", {})}
    summary = "; ".join([*filter(None, [_steps_summary(reports)]), "replaced by a batch re-solve"])
    report["timing"] = {**report.get("timing", {}), "update_s": update_s, "open_s": t_open,
                        "fallback_batch_s": batch_s, "total_s": time.perf_counter() - t_start}  # fmt: skip
    changes = _changes_dict(ch, [], [], None) if ch is not None else {"new_gcps": new_gcps}
    report["update"] = {"summary": summary, **changes,
                        "steps": [r.as_dict() for r in reports], "n_updates": n_updates,
                        "fallback": {"to": "batch", "reason": reason, "iterations": int(adj.result.iterations),
                                     "termination": adj.result.termination.value}}  # fmt: skip
    atomic_write_text(old_report, json.dumps(to_jsonable(report), indent=2, allow_nan=False) + "\n")
    return report


if __name__ == "__main__":  # pragma: no cover
    ap = argparse.ArgumentParser(prog="blockgraph")
    register(ap.add_subparsers())
    a = ap.parse_args()
    sys.exit(a.func(a))

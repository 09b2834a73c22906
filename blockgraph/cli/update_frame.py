"""``blockgraph update DIR`` on a UAV frame session (the folder of ``blockgraph adjust frame --out
DIR``, holding ``frame_session.pkl``): :func:`update_frame` turns existing check (or tie) points into
GCPs with surveyed coordinates from ``--points`` (WGS84, ellipsoidal heights) or an ODM
``gcp_list.txt`` (``--gcps``), or adds new GCPs with their image observations, through a
:class:`~blockgraph.solvers.frame_session.FrameSession`, and rewrites the folder's outputs the way
:mod:`blockgraph.cli.update` does for satellite sessions."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.cli.update_common import (
    SAME_MARK_PX,
    _archive_report,
    _m,
    _next_update_count,
    _positive,
    _previous_report,
    _print_update,
    _steps_summary,
    _unchanged,
    cli_reports,
    unconverged_warnings,
    worse_than_session,
)
from blockgraph.solvers.session_report import UNCONVERGED_NOTICE

__all__ = ["update_frame"]


def _print_frame_report(report: dict[str, Any], out_dir: Path) -> int:
    c = report.get("checkpoints") or {}
    checks = (
        f"check points ({c['count']}): plane {_m(c.get('rmse_plane_m'))}, height {_m(c.get('rmse_h_m'))}"
        if c.get("count")
        else None
    )
    fb = report["update"].get("fallback")
    return _print_update(report, out_dir, checks=checks, prior_rejected=lambda o: o.get("kind") == "gcp",
                         hint="coordinates and marks", fallback_s=fb.get("batch_s") if isinstance(fb, dict) else None)  # fmt: skip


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
    lines = _odm_mark_lines(gcp_list)
    obs = ImageObservations(tuple(ctrl.obs_image[k] for k in ks), tuple(ctrl.names[int(ctrl.obs_point[k])] for k in ks),
                            ctrl.obs_uv_px[ks, 0], ctrl.obs_uv_px[ks, 1], np.full(len(ks), float(image_sigma_px)),
                            str(gcp_list.path) if getattr(gcp_list, "path", None) else None,
                            None if lines is None else tuple(lines[k] for k in ks))  # fmt: skip
    return pts, obs


def _odm_mark_lines(gcp_list: Any) -> tuple[int, ...] | None:
    """The line of each mark of a read ODM gcp_list in its file, for messages: the reader keeps
    the marks in the file's order, one per non-empty, non-comment line after the projection line;
    None when the file cannot be read again or no longer matches."""
    path = getattr(gcp_list, "path", None)
    if path is None:
        return None
    try:
        raw = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    ns = [n for n, t in enumerate(raw, start=1) if t.strip() and not t.strip().startswith("#")][1:]
    return tuple(ns) if len(ns) == len(gcp_list.obs_image) else None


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


def _sigma_given(obs: Any) -> Callable[[int], bool]:
    """Whether row ``k`` of ``obs`` gave its ``sigma_px`` itself: False for a row of an obs.csv
    (its file and line, :meth:`ImageObservations.where`) whose sigma_px is missing or empty —
    :func:`~blockgraph.io.tables.read_observations_csv` filled it with its default. Rows not
    from a readable obs.csv count as given."""
    from blockgraph.errors import FileFormatError
    from blockgraph.io.tables import observation_lines_without_sigma

    cache: dict[str, frozenset[int]] = {}

    def without(src: str) -> frozenset[int]:
        if src not in cache:
            try:
                cache[src] = observation_lines_without_sigma(src)
            except (FileFormatError, OSError):
                cache[src] = frozenset()
        return cache[src]

    def given(k: int) -> bool:
        src = obs.sources[k] if obs.sources is not None else obs.source
        line = obs.lines[k] if obs.lines is not None else 0
        return not (src and line > 0 and line in without(src))

    return given


def _new_marks(block: Any, obs: Any, new_ids: Any, odm: bool) -> tuple[Any, list[str], dict[str, list[str]]]:  # fmt: skip
    """The rows of ``obs`` (image marks) the UAV session's ``block`` does not hold: those of the
    new points ``new_ids``, each in an image of the block and inside it; and, for an ODM
    gcp_list (``odm``), the images not in the block its marks were left out of (as `adjust
    frame` leaves them out: the list names every photo of the survey) with, per point, where
    those marks are. Marks of (image, point) pairs the block holds at the same position are
    known (nothing to add). Everything else is refused, naming the file, line and what is wrong:
    a mark in an image the block does not hold (``--observations``), of a point neither in the
    session nor new, outside its image, a changed mark (or, ``--observations``, sigma_px) of a
    pair the block holds, a new mark of a point already in the block."""
    import dataclasses

    from blockgraph.errors import InvalidInputError, closest_key_hint
    from blockgraph.graphs.frame_assembly import mark_outside_image, match_image_names, name_hint

    # image names with a folder prefix on one side match the session's photos by file name, as
    # `adjust frame` matches them (said once; before, such a gcp_list was refused here)
    matched, _ambiguous = match_image_names(obs.image, block.image_names)
    if matched:
        logging.getLogger("blockgraph").warning(
            "%d image names match the session's photos by file name only (a folder prefix ignored): %s",
            len(matched), ", ".join(f"{a!r} -> {b!r}" for a, b in list(matched.items())[:5])
            + (", ..." if len(matched) > 5 else ""),
        )  # fmt: skip
        obs = dataclasses.replace(obs, image=tuple(matched.get(i, i) for i in obs.image))
    img = {n: i for i, n in enumerate(block.image_names)}
    index = {n: j for j, n in enumerate(block.point_names)}
    new = set(new_ids)
    have = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(block.obs_image.tolist(), block.obs_point.tolist(), strict=True))}  # fmt: skip
    n = len(obs)

    def refuse(ks: list[int], what: Any, hint: str) -> None:
        listed = "; ".join(f"{obs.where(k)}: {what(k)}" for k in ks[:5])
        more = f" (and {len(ks) - 5} more such rows)" if len(ks) > 5 else ""
        raise InvalidInputError(f"frame session: {listed}{more}: {hint}")

    def image_hint(name: str) -> str:
        # (as `adjust frame` words it: no neighbouring photo number offered as a typo)
        v = name_hint(name, block.image_names)
        return f" (did you mean {v}?)" if v is not None else ""

    elsewhere = [k for k in range(n) if obs.image[k] not in img]
    left_out: dict[str, list[str]] = {}
    if elsewhere and not odm:
        refuse(elsewhere, lambda k: f"image {obs.image[k]!r} is not in the block{image_hint(obs.image[k])}",
               f"the session's images are the {len(img)} photos of its `adjust frame` ({', '.join(block.image_names[:3])}, ...); "
               "fix the image name or leave the row out")  # fmt: skip
    for k in elsewhere:
        left_out.setdefault(obs.point[k], []).append(f"{obs.where(k)} (image not in the block{image_hint(obs.image[k])})")  # fmt: skip
    ok = [k for k in range(n) if obs.image[k] in img]
    unknown = [k for k in ok if obs.point[k] not in index and obs.point[k] not in new]
    if unknown:
        refuse(unknown, lambda k: f"point {obs.point[k]!r} is neither a point of the session nor a new GCP of the points table"
               f"{closest_key_hint(obs.point[k], [*new, *block.point_names])}",
               "give the point its row (role gcp, surveyed coordinates) in --points, or fix the point id")  # fmt: skip
    known = [k for k in ok if obs.point[k] in index]
    pair = {k: (img[obs.image[k]], index[obs.point[k]]) for k in known}
    moved = [k for k in known if pair[k] in have
             and np.max(np.abs(block.obs_uv_px[have[pair[k]]] - (obs.col[k], obs.row[k]))) > SAME_MARK_PX]  # fmt: skip
    if moved:
        refuse(moved, lambda k: "col {:.6g}, row {:.6g} where the session holds col {:.6g}, row {:.6g}".format(obs.col[k], obs.row[k], *block.obs_uv_px[have[pair[k]]]),
               "a UAV session's update cannot move an existing mark (give the session's mark or leave the row "
               "out; to re-mark a point, run `blockgraph adjust frame` on the corrected tables)")  # fmt: skip
    if (
        not odm
    ):  # (a gcp_list has no sigma of its own: its marks take --image-sigma, or the session's)
        # only a sigma_px the file gives is the user's: a row without one took the reader's
        # default (--image-sigma) and repeats the session's mark, whatever its weight (before: a
        # repeated mark without sigma_px was refused for the --image-sigma it was filled with)
        given = _sigma_given(obs)
        reweighted = [k for k in known if pair[k] in have and given(k) and not np.isclose(
            obs.sigma_px[k], block.obs_sigma_px[have[pair[k]]], rtol=1e-9, atol=0.0)]  # fmt: skip
        if reweighted:
            refuse(reweighted, lambda k: f"sigma_px {obs.sigma_px[k]:.6g} where the session holds {block.obs_sigma_px[have[pair[k]]]:.6g}",
                   "a UAV session's update cannot re-weight an existing mark (give the session's sigma_px, leave "
                   "it empty (a repeated mark without sigma_px keeps the session's), or leave the row out; to "
                   "re-weight, run `blockgraph adjust frame` on the corrected tables)")  # fmt: skip
    extra = [k for k in known if pair[k] not in have]
    if extra:
        refuse(extra, lambda k: f"a new observation of {obs.point[k]!r}, a point already in the block",
               "new observations of points already in the block change its tie structure "
               "(re-run `blockgraph adjust frame`, or leave the row out)")  # fmt: skip
    mine = [k for k in ok if obs.point[k] in new]
    why_out: dict[int, str] = {}
    for k in mine:  # the check `adjust frame` applies (frame_assembly.mark_outside_image)
        cam = block.cameras[int(block.camera_index[img[obs.image[k]]])]
        text = mark_outside_image(obs.image[k], float(obs.col[k]), float(obs.row[k]), cam.width_px, cam.height_px)  # fmt: skip
        if text is not None:
            why_out[k] = text
    if why_out:
        refuse(
            list(why_out),
            lambda k: why_out[k],
            "a mistyped coordinate, col/row swapped or the wrong image",
        )
    keep = np.zeros(n, dtype=bool)
    keep[mine] = True
    return obs.select(keep), sorted({obs.image[k] for k in elsewhere}), left_out


def _say_left_out(block: Any, images: list[str], n_marks: int) -> str | None:
    """On stderr: the gcp_list's marks in photos the block does not hold, left out as `adjust
    frame` leaves them (a list names every photo of the survey) — a warning naming the block's
    photo each near-miss name probably means (before: a list whose every image name was mistyped
    was applied silently, its marks only in report.json ``update.marks_in_other_images``).
    Returns the warning (without ``warning:``), None for none or the note."""
    if not images:
        return None
    from blockgraph.graphs.frame_assembly import near_miss

    def one_char_off(a: str, b: str) -> bool:  # b is a with one character more
        return len(b) == len(a) + 1 and any(b[:i] + b[i + 1 :] == a for i in range(len(b)))

    def guess(n: str) -> str | None:
        # case / extension, or one character dropped or added: survey photos share one name width,
        # so a neighbour's name (IMG_0048 for IMG_0049) is not taken for a typo
        v = near_miss(n, block.image_names)
        if v is not None:
            return repr(v)
        near = [b for b in block.image_names if one_char_off(n, b) or one_char_off(b, n)]
        if len(near) <= 1:
            return repr(near[0]) if near else None
        return "one of " + ", ".join(map(repr, near[:3])) + (", ..." if len(near) > 3 else "")

    typos = [(n, v) for n in images if (v := guess(n)) is not None]
    listed = ", ".join(images[:5]) + (f" and {len(images) - 5} more" if len(images) > 5 else "")
    if typos:
        close = "; ".join(f"{n!r} -> {v}" for n, v in typos[:5])
        text = (f"{n_marks} marks of the GCP list are in {len(images)} photos the block does not hold "
                f"({listed}), left out; names close to the block's photos, mistyped? {close}")  # fmt: skip
        print(f"warning: {text}", file=sys.stderr)
        return text
    print(f"note: {n_marks} marks of the GCP list are in {len(images)} photos the block does not hold "
          f"({listed}): left out, as `adjust frame` leaves them", file=sys.stderr)  # fmt: skip
    return None


def _check_rays(names: list[str], obs: Any, left_out: dict[str, list[str]], given: bool) -> None:
    """Each new point ``names`` needs marks in two or more images of the block (``obs``: the new
    marks, validated); otherwise a named error: where its marks are, and those left out."""
    from blockgraph.errors import InvalidInputError

    if not given:
        raise InvalidInputError(f"frame session: new points {names[:5]} need their image observations (--observations)")  # fmt: skip
    rows: dict[str, list[int]] = {p: [] for p in names}
    for k, p in enumerate(obs.point):
        if p in rows:
            rows[p].append(k)
    few = [p for p in names if len(rows[p]) < 2]
    if not few:
        return
    parts = []
    for p in few[:5]:
        at = "; ".join(obs.where(k) for k in rows[p]) or "none"
        lost = f"; left out: {'; '.join(left_out[p][:5])}" if p in left_out else ""
        parts.append(
            f"new GCP {p!r} has marks in {len(rows[p])} image(s) of the block ({at}{lost})"
        )
    raise InvalidInputError(
        f"frame session: {'; '.join(parts)}: a new GCP needs image observations in two or more images "
        "of the block (give its marks in the session's photos)"
    )


def _console_reports_fallbacks() -> Any:
    """While it runs: the FrameSession's log records announcing a fallback to the batch re-solve
    (tagged :data:`~blockgraph.solvers.frame_session.FALLBACK_NOTICE`) or an unconverged update
    (:data:`~blockgraph.solvers.session_report.UNCONVERGED_NOTICE`) are dropped, for
    :func:`update_frame` prints those warnings itself (before: the logger's WARNING, then the
    same reason again as ``warning:``)."""
    from blockgraph.solvers.frame_session import FALLBACK_NOTICE

    return cli_reports("blockgraph.solvers.frame_session", FALLBACK_NOTICE, UNCONVERGED_NOTICE)


def update_frame(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool = True,
                 gcp_list: Any = None, image_sigma_px: float | None = None, gcp_sigma_xy_m: float | None = None,
                 gcp_sigma_h_m: float | None = None, points_source: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Make points of the UAV session in ``out_dir`` GCPs (``new_points`` rows with role ``gcp``:
    surveyed WGS84 lon/lat/ellipsoidal h, optional sigmas): existing check or tie points, or new
    points whose image observations come in ``new_obs`` (two or more images each) — or all of it
    from ``gcp_list``, a read ODM GCP list (image sigma ``image_sigma_px``, default the
    session's ``adjust frame --image-sigma``); update the
    session with a :class:`~blockgraph.solvers.frame_session.FrameSession`, rewrite the folder's
    outputs (previous report.json to ``history/``) and save the session again; the new report.
    ``gcp_sigma_xy_m``, ``gcp_sigma_h_m``: horizontal and vertical sigmas of the rows without one
    (default: the session's ``adjust frame --gcp-sigma-h/--gcp-sigma-v``). ``points_source``: the
    file ``new_points`` were read from (named in the messages refusing its rows).

    A gcp row of a GCP of the session with other coordinates or sigmas (beyond round-off:
    ``SAME_COORDINATE_M``, ``SAME_SIGMA_REL``) corrects it: its prior is replaced (report.json
    ``update.corrected_gcps``); rows equal to the session's change nothing
    (``update.already_gcps`` for GCPs; check rows of its check points and tie rows of its tie
    points are not reported).

    Not supported (a named :class:`~blockgraph.errors.InvalidInputError`, the folder unchanged):
    a GCP or check point made a check or tie point, new check or tie points, a check point's
    coordinates corrected; new observations of points that are already in the block (they
    change its tie structure: re-run ``adjust frame``). Image marks are validated first (see
    :func:`_new_marks`: unknown images of ``--observations``, unknown points, marks outside
    their image, changed marks of pairs the session holds are refused by file and line).

    The new report keeps the sections it does not recompute (:data:`KEPT_SECTIONS`, e.g. the
    ``matching`` of an ``--images`` run, and ``georeferencing``), and its ``warnings`` hold the
    adjust run's georeferencing warnings (its Helmert stands), what the update warned about (the
    log, a fallback to the batch re-solve, steps or a re-solve stopped at their iteration limit)
    and, when the result is clearly worse than the session's
    (:func:`~blockgraph.cli.update_common.worse_than_session`: tie RMSE up, outliers multiplied),
    that too (also report.json ``update.worse_than_session`` and the console).
    """
    from blockgraph.graphs.frame_assembly import logged_warnings

    with logged_warnings("blockgraph") as logged:
        return _update_frame(out_dir, new_points, new_obs, plots=plots, gcp_list=gcp_list, image_sigma_px=image_sigma_px,
                             gcp_sigma_xy_m=gcp_sigma_xy_m, gcp_sigma_h_m=gcp_sigma_h_m, points_source=points_source,
                             logged=logged)  # fmt: skip


#: report.json sections of the session's run that an update does not recompute and that stay
#: valid (the tie-point matching of an `adjust frame --images` run); ``georeferencing`` (the
#: initial Helmert) comes with the session. Not kept: ``dem_of_difference``, of the tie points
#: the update moves.
KEPT_SECTIONS = ("matching",)


def _update_frame(out_dir: str | Path, new_points: Any, new_obs: Any, *, plots: bool, gcp_list: Any,
                  image_sigma_px: float | None, gcp_sigma_xy_m: float | None, gcp_sigma_h_m: float | None,
                  points_source: str | None, logged: list[str]) -> dict[str, Any]:  # fmt: skip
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
    source = str(gcp_list.path) if gcp_list is not None and getattr(gcp_list, "path", None) else (points_source or "--points")  # fmt: skip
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
    left_out: dict[str, list[str]] = {}
    left_out_warning: str | None = None
    names = [new_points.ids[q] for q in fresh]
    given = new_obs is not None and len(new_obs) > 0
    if given:
        # every mark validated before anything is written (a refusal leaves the folder as it
        # was): the new points' marks remain; marks the block holds (a check point's marks
        # repeated in a gcp_list) are known, nothing to add
        new_obs, dropped, left_out = _new_marks(block, new_obs, names, odm=gcp_list is not None)
        left_out_warning = _say_left_out(block, dropped, sum(len(v) for v in left_out.values()))
    if fresh:
        pos = [rows.index(q) for q in fresh]
        _check_rays(names, new_obs, left_out, given)
        img = {n: i for i, n in enumerate(block.image_names)}
        ks = list(range(len(new_obs)))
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
    t1 = t_open = time.perf_counter() - t_start
    reason: str | None = None
    fallback_warning: str | None = None
    solved: Any = None
    # the session's own notices of a fallback (its log records) are left to the lines below:
    # the user reads each once, as "warning: ..." on stderr (and in report.json update.fallback)
    with _console_reports_fallbacks():
        try:
            if not pj:
                # nothing new (every row equals the session's): nothing solved, archived or
                # rewritten (as on satellite sessions)
                return _unchanged(_previous_report(out), already_gcps=already)
            else:
                session = FrameSession(
                    block, saved.options, result=saved, marginalize_ties=not ties
                )
                t_open = time.perf_counter() - t_start
                # an update the session cannot follow (RTK GCPs arriving on a GPS-only block move it
                # by metres, beyond its once-expanded models) is replaced by the session's own
                # batch re-solve of the grown block (FrameSession.add_gcps, on_failure="batch")
                from blockgraph.solvers.incremental import ImplausibleObservationError

                try:
                    reports = [session.add_gcps(pj, enu, sh, sv)]
                except ImplausibleObservationError as exc:
                    # a survey a km and 100 sigmas from where the session puts the point: a typo
                    # in the coordinates (found in review: the API's advice on ENU arrays, no
                    # file named); nothing changed
                    q = exc.rows[0] if exc.rows else None
                    at = f", point {new_points.ids[rows[q]]!r}" if q is not None and q < len(rows) else ""  # fmt: skip
                    raise InvalidInputError(
                        f"{source}{at}: {exc.detail.replace(f' (control_enu[{q}])', '')}: check its "
                        f"surveyed coordinates (a typo?) and CRS; the update is not applied ({out} is unchanged)"
                    ) from None
                if reports[-1].fallback is not None:
                    fallback_warning = (
                        f"{reports[-1].fallback}; replaced by a batch re-solve of the grown block"
                    )
                    print(f"warning: {fallback_warning}", file=sys.stderr)
                    fallback = {
                        "to": "batch",
                        "reason": reports[-1].fallback,
                        "batch_s": session.fallback_batch_s,
                        "iterations": reports[-1].iterations,
                        "termination": "converged" if reports[-1].converged else "max_iterations",
                    }
                t1 = time.perf_counter()
                result = session.result()
        except UnderconstrainedError as exc:
            if getattr(exc, "batch_failed", False):
                # the session's own batch re-solve of the grown block failed: not solved again
                raise UnderconstrainedError(
                    f"the update is not applied ({out} is unchanged): {str(exc).removeprefix('FrameSession: ')}",
                    free=exc.free,
                ) from exc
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
            fallback_warning = f"{reason}; re-solving the grown block in batch"
            print(f"warning: {fallback_warning}", file=sys.stderr)
            solved = adjust_frame_block(block_with_gcps(block, pj, enu, sh, sv), saved.options)
            batch_s = time.perf_counter() - t_b
        else:
            fallback_warning = reason
            print(f"warning: {reason}", file=sys.stderr)
            batch_s = solved_s
        result = solved
        fallback = {"to": "batch", "reason": reason, "batch_s": batch_s,
                    "iterations": int(solved.iterations), "termination": solved.termination.value}  # fmt: skip
        # the update's time is what replaced it (from the session's open)
        update_s = time.perf_counter() - t_start - t_open
        t1 = time.perf_counter()
    result_s = time.perf_counter() - t1
    batch_timing = dict(ctx.get("batch_timing", {}))
    previous = _previous_report(out)  # the session's report, which this one replaces
    n_updates = _next_update_count(previous)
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
    # the sections the update does not recompute: from the session (newer sessions carry them),
    # else from the report it replaces (a session written before they were saved with it)
    kept = {
        k: ctx[k] if ctx.get(k) is not None else previous.get(k)
        for k in ("georeferencing", *KEPT_SECTIONS)
    }
    kept = {k: v for k, v in kept.items() if v is not None or k == "georeferencing"}
    extra = {**kept, "session": "frame_session.pkl", "update": update_info}  # fmt: skip
    georef = kept.get("georeferencing")
    warnings = list(georef.get("warnings") or []) if isinstance(georef, dict) else []
    warnings += [*logged, *filter(None, [left_out_warning, fallback_warning])]
    warnings += unconverged_warnings(update_info, out)

    def worse(rep: dict[str, Any]) -> list[str]:
        msg = worse_than_session(previous, rep)
        if msg is None:
            return []
        rep["update"]["worse_than_session"] = msg  # (the console prints it from there)
        return [msg]

    def keep_session(stage: Path) -> None:
        save_frame_session(
            stage, result, **{**ctx, **{k: v for k, v in kept.items() if v is not None}}
        )

    report = write_frame_outputs(
        result, out, ctx.get("crs", "EPSG:4979"), ctx.get("options", {}), timing, extra,
        ctx.get("geoid_undulation_m"), plots=plots, extra_files=keep_session, warnings=warnings,
        report_warnings=worse, fresh=False,
    )  # fmt: skip
    return report  # (a plot not drawn: the writer removed the previous one)

"""``blockgraph adjust frame``: UAV / aerial frame-camera block adjustment from the shell.

Registration: the ``adjust`` command group is shared with ``adjust satellite``; the CLI's
``main.py`` creates it and calls :func:`register_adjust` with its sub-parsers. :func:`register`
creates the group itself for a CLI where no other module does.

Pipeline (:func:`run_frame_adjustment`): read the model (COLMAP text, OpenSfM reconstruction, or
images → SIFT tie points + GPS/EXIF initialisation), GPS and GCP / check files; build the local
ENU frame; bring the model into it (OpenSfM: its reference frame; then a 7-parameter Helmert from
the model to GPS or GCPs, with a robust refit); adjust with the robust schedule; write the
outputs atomically.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.frame_report import (
    implausible_checks,
    rejected_gcp_names,
    rejected_gcps,
    rejected_gcps_named,
)
from blockgraph.cli.block_run import (
    RECENT_ITERATIONS,
    CostFall,
    check_needed_options,
    check_positive,
    progress_output,
    unconverged_message,
    warn_unconverged,
)
from blockgraph.errors import InvalidInputError
from blockgraph.factors.frame import RobustLoss
from blockgraph.frames.crs import GEODETIC_3D
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.map_crs import geodetic_from_map
from blockgraph.graphs.frame_assembly import (
    FrameDefaults,
    FrameInputs,
    FrameModelParts,
    assemble_frame_block,
)
from blockgraph.io.odm_gcp import GcpList
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, RobustStrategy, adjust_frame_block

__all__ = [
    "register",
    "register_adjust",
    "run_frame_adjustment",
    "rejected_gcps",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]

DESCRIPTION = """\
Adjust a frame-camera block (UAV, aerial) on a GTSAM factor graph: reprojection of tie points,
GPS priors on the camera centres, GCP priors and observations, robust schedule L2 -> Huber ->
Tukey (or GTSAM GNC). Check points (--checks, or role=check in the GCP file) are never used in the
solve. An imported model in an arbitrary frame is first brought into the map frame by a
7-parameter Helmert from GPS or GCPs.

Files: --gps CSV header image,x,y,z[,sigma_h_m,sigma_v_m] in --gps-crs (default EPSG:4979:
x=lon, y=lat, z=ellipsoidal height). --gcps / --checks: ODM gcp_list.txt (projection line,
then 'x y z px py image [name] [sigma_h_m=.. sigma_v_m=.. role=check]'); heights in the CRS's
vertical datum (a compound CRS such as EPSG:32633+5773 means geoid heights: give
--geoid-undulation when PROJ has no geoid grid offline).
DEM of difference (DoD): with --pre-dtm DTM.tif (a GeoTIFF in a projected CRS), post - pre on
the DTM's grid, post being the --post-dsm raster (resampled onto that grid) or else the adjusted
tie points (mean height per cell); a change smaller than --dod-min-change m is not counted.
report.json dem_of_difference: loss, gain and net volumes (m3), loss, gain and valid areas
(m2), cell area and that level of detection; dod.png maps it.

outputs in --out DIR (written atomically, only when the run succeeds)
  report.json          options, check point and GCP RMSEs (px and m), check_table and
                       control_points with dE/dN/dH, per-image GPS residuals, the intrinsics, the
                       Helmert georeferencing, termination, costs, outliers, warnings, timing;
                       with --pre-dtm also dem_of_difference (above)
  residuals.csv        image,point,role,dcol_px,drow_px,weight,outlier (measured - predicted)
  cameras.csv          image,x,y,z,omega_deg,phi_deg,kappa_deg in --crs
  cameras.geojson      camera centres (WGS84, for GIS)
  points.geojson       GCPs and check points with their dE/dN/dH (WGS84, for GIS)
  colmap/              the adjusted model as COLMAP text
  residuals.png        planimetric errors of the GCPs and check points, GPS residuals, and a
                       histogram of the image residuals (not with --no-plots)
  dod.png              the DEM of difference (with --pre-dtm, not with --no-plots)
  frame_session.pkl    the adjustment as a session (a Python pickle: open only folders you
                       trust): `blockgraph update DIR --gcps FILE` adds GCPs to it (iSAM2) and
                       keeps each earlier report.json as history/report_NNN.json; an adjust into
                       DIR removes an earlier session and its history/
"""

EPILOG = """\
examples:
  blockgraph adjust frame --opensfm reconstruction.json --tracks tracks.csv --gps opensfm \\
      --gcps ground_control_points.json --out result/
                       an OpenSfM reconstruction, its shots' GPS and its GCPs
  blockgraph adjust frame --images photos/ --gcps gcp_list.txt --check-names gcp04 \\
      --gcp-sigma-h 3 --gcp-sigma-v 50 --out result/
                       SIFT tie points between the photos, control from an ODM gcp_list.txt
                       (gcp04 a check point), no GPS
  blockgraph adjust frame --images photos/ --gps exif --gps-sigma-h 10 --gps-sigma-v 15 --out result/
                       the photos' EXIF GPS as camera-centre priors
  blockgraph adjust frame --colmap sparse/ --gps gps.csv --gcps gcp_list.txt --out result/
  blockgraph update result/ --gcps new_gcp_list.txt
                       add GCPs to the finished adjustment (the session in result/)
"""


def _gps_from_args(
    args: argparse.Namespace, parts: FrameModelParts, image_dir: Path | None
) -> tuple[F64, F64, F64]:
    n = len(parts.image_names)
    llh = np.full((n, 3), np.nan)
    sh = np.full(n, np.nan)
    sv = np.full(n, np.nan)
    if args.gps is None:
        return llh, sh, sv
    if args.gps == "exif":
        from blockgraph.io.exif import read_exif

        if image_dir is None:
            raise InvalidInputError(
                "--gps exif needs --images DIR (or --image-dir) to read the EXIF from"
            )
        absent: list[str] = []
        no_gps: list[str] = []
        for i, name in enumerate(parts.image_names):
            path = image_dir / name
            if path.is_file():
                e = read_exif(path)
                if e.has_gps:
                    llh[i] = geodetic_from_map(
                        np.array([[e.lon_deg, e.lat_deg, e.alt_m]]),
                        args.gps_crs,
                        args.geoid_undulation,
                    )[0]
                else:
                    no_gps.append(name)
            else:
                absent.append(name)
        if absent:
            log.warning(
                "--gps exif: %d of the model's %d photos are not in --image-dir %s (no GPS for them): %s",
                len(absent), len(parts.image_names), image_dir, _first_names(absent),
            )  # fmt: skip
        _warn_no_exif_gps(no_gps, len(parts.image_names) - len(absent))
        return llh, sh, sv
    from blockgraph.io.gps_csv import read_gps_csv

    table = read_gps_csv(Path(args.gps), args.gps_crs)
    g = (
        geodetic_from_map(table.xyz_map, table.crs, args.geoid_undulation)
        if len(table.images)
        else np.zeros((0, 3))
    )
    index = {nm: i for i, nm in enumerate(parts.image_names)}
    unknown = [nm for nm in table.images if nm not in index]
    if unknown and len(unknown) == len(table.images):
        _refuse_unmatched_gps(args.gps, table.images, parts.image_names)
    if unknown:
        log.warning(
            "%d of %d GPS rows name photos that are not in the model (left out: photos that did not "
            "register, or names the model does not hold): %s",
            len(unknown),
            len(table.images),
            _hints(unknown, parts.image_names),
        )
    for q, nm in enumerate(table.images):
        if nm in index:
            llh[index[nm]] = g[q]
            sh[index[nm]] = table.sigma_h_m[q]
            sv[index[nm]] = table.sigma_v_m[q]
    return llh, sh, sv


def _refuse_unmatched_gps(path: str, table_images: Any, image_names: Any) -> None:
    """A ``--gps`` CSV none of whose rows names an image of the model (or of the ``--images``
    folder): an InvalidInputError naming the file, its names and the model's
    (:func:`~blockgraph.graphs.frame_assembly.no_image_match_message`). Before: a warning, then
    a run without any GPS. A partial mismatch is warned about only (photos that did not
    register)."""
    from blockgraph.graphs.frame_assembly import no_image_match_message

    raise InvalidInputError(
        f"--gps {path}: "
        + no_image_match_message("GPS rows", list(table_images), list(image_names))
    )


def _first_names(names: list[str], n: int = 5) -> str:
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def _warn_no_exif_gps(no_gps: list[str], n_photos: int) -> None:
    """The warning (log: on the console and in report.json ``warnings``) for photos read for
    their EXIF GPS that have none: they get no GPS prior (before: no word, for 0 of the 6 COPR kite
    photos or 2 of 8 in a mixed folder)."""
    if not no_gps:
        return
    rest = (
        "the datum rests on the GCPs"
        if len(no_gps) == n_photos
        else "they get no GPS prior; the others' GPS and the GCPs fix the datum"
    )
    log.warning(
        "EXIF GPS: %d of %d photos have no GPS position in their EXIF (%s): %s",
        len(no_gps), n_photos, _first_names(no_gps), rest,
    )  # fmt: skip


def _hints(unknown: list[str], valid: tuple[str, ...] | list[str]) -> str:
    """``'a' (did you mean 'a.jpg'?), 'b', ...`` for the first few unknown names: a name meant
    only for a near miss (:func:`~blockgraph.graphs.frame_assembly.name_hint`: case, extension,
    folder, one character), not the closest spelling — a photo that did not register is no
    typo of its neighbour (before: "'25.jpg' (did you mean '24.jpg'?)")."""
    from blockgraph.graphs.frame_assembly import name_hint

    out = []
    for nm in unknown[:5]:
        miss = name_hint(nm, valid)
        out.append(f"{nm!r} (did you mean {miss}?)" if miss else repr(nm))
    return ", ".join(out) + (f" and {len(unknown) - 5} more" if len(unknown) > 5 else "")


def _check_image_folder(d: Path, names: list[str]) -> None:
    """Refuse an ``--images`` folder holding fewer than 2 photos with a suffix of
    :data:`~blockgraph.features.initialise.IMAGE_SUFFIXES`, naming the folder, the accepted
    extensions and what it holds instead (before: an empty folder was "0 photos in DIR have a GPS
    position ... need 3 of either", as if the GPS were at fault)."""
    from blockgraph.features.initialise import IMAGE_SUFFIXES

    if len(names) >= 2:
        return
    accepted = ", ".join(IMAGE_SUFFIXES)
    if names:
        raise InvalidInputError(
            f"adjust frame: --images {d} holds one image ({names[0]}): a block needs at least 2 "
            f"photos (accepted extensions, any case: {accepted})"
        )
    entries = sorted(d.iterdir()) if d.is_dir() else []
    others = [q.name + ("/" if q.is_dir() else "") for q in entries if not q.name.startswith(".")]
    held = (
        f"it holds {len(others)} entries, none an image: {', '.join(others[:5])}"
        + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        + (" (subfolders are not searched)" if any(q.is_dir() for q in entries) else "")
        if others
        else "it is empty"
    )
    raise InvalidInputError(
        f"adjust frame: no images in {d}: the photos must be files in it with the extension "
        f"{accepted} (any case); {held}"
    )


def _validate_before_matching(
    args: argparse.Namespace, gcps: GcpList | Literal["opensfm"] | None, checks: GcpList | None
) -> int:
    """Checks of the ``--images`` inputs that need no tie points, run before the (slow) matching:
    GCP / check names that repeat, GPS rows and control marks that name no photo of the folder
    (warned, with the closest name), and a datum that cannot be fixed (fewer than 3 GPS
    positions and fewer than 3 GCPs marked in 2 photos) -> UnderconstrainedError. Returns the
    number of photos with a GPS position (EXIF or the --gps CSV's)."""
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.features.initialise import IMAGE_SUFFIXES
    from blockgraph.graphs.frame_block import PointRole

    d = Path(args.images)
    names = (
        sorted(q.name for q in d.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
        if d.is_dir()
        else []
    )
    _check_image_folder(d, names)
    if isinstance(gcps, GcpList) and checks is not None:
        dup = sorted(set(gcps.names) & set(checks.names))
        if dup:
            raise InvalidInputError(
                f"points named in both --gcps {args.gcps} and --checks {args.checks}: {dup[:5]} "
                "(a point is a GCP or a check point, not both)"
            )
    n_gps = 0
    if args.gps in ("exif", None):  # --images reads the EXIF GPS when no --gps is given
        from blockgraph.io.exif import read_exif

        has = [read_exif(d / nm).has_gps for nm in names]
        n_gps = sum(has)
        if args.gps == "exif" or 0 < n_gps < len(names):  # (none without --gps: a GCP-only block)
            _warn_no_exif_gps([nm for nm, h in zip(names, has, strict=True) if not h], len(names))
    elif args.gps is not None:
        from blockgraph.io.gps_csv import read_gps_csv

        table = read_gps_csv(Path(args.gps), args.gps_crs)
        unknown = [nm for nm in table.images if nm not in names]
        n_gps = len(set(table.images) & set(names))
        if unknown and len(unknown) == len(table.images):
            _refuse_unmatched_gps(args.gps, table.images, names)
        if unknown:
            log.warning(
                "%d of %d GPS rows in %s name no image in %s (left out): %s",
                len(unknown), len(table.images), args.gps, d, _hints(unknown, names),
            )  # fmt: skip
    n_gcp = 0
    for lst in (gcps, checks):
        if not isinstance(lst, GcpList):
            continue
        from blockgraph.graphs.frame_assembly import match_image_names, near_miss

        # names with a folder prefix match the photos by file name (the assembly says so)
        by_file = match_image_names(lst.obs_image, names)[0]
        images = [by_file.get(im, im) for im in lst.obs_image]
        missing = sorted({im for im in images if im not in names})

        misnamed = [im for im in missing if near_miss(im, names) is not None]
        if misnamed:
            log.warning(
                "%d image names in %s match no photo in %s but one differs only in case or extension (marks left out): %s",
                len(misnamed), lst.path, d, _hints(misnamed, names),
            )  # fmt: skip
        if lst is gcps:
            marks = np.bincount(
                [q for q, im in zip(lst.obs_point.tolist(), images, strict=True) if im in names],
                minlength=len(lst.names),
            )  # fmt: skip
            n_gcp = int(
                sum(m >= 2 and r is PointRole.GCP for m, r in zip(marks, lst.roles, strict=True))
            )
    if gcps == "opensfm":
        return n_gps  # OpenSfM GCPs are read once the image sizes are known
    if n_gps < 3 and n_gcp < 3:
        raise UnderconstrainedError(
            f"the datum cannot be fixed: {n_gps} photos in {d} have a GPS position "
            f"({'EXIF' if args.gps in ('exif', None) else args.gps}) and {n_gcp} GCPs are marked in 2 of "
            "its photos; need 3 of either (see the warnings above for names that match no photo)",
            ["datum"],
        )
    return n_gps


def _exif_altitude_warning(args: argparse.Namespace, n_exif_gps: int | None) -> str | None:
    """The warning for EXIF GPSAltitudes read as ellipsoidal heights (``--gps-crs EPSG:4979``),
    or None: for ``--gps exif`` (``n_exif_gps`` None: asked for, before anything is read), and
    for ``--images`` without ``--gps`` only once ``n_exif_gps`` photos are found with an EXIF GPS
    position (before: also printed for photos without any GPS, e.g. the COPR kite block
    adjusted on its GCPs alone)."""
    if args.gps_crs != GEODETIC_3D:  # (--geoid-undulation applies to compound CRSs only)
        return None
    if args.gps == "exif":
        which = "--gps exif"
    elif args.gps is None and getattr(args, "images", None) and n_exif_gps:
        which = (
            f"the EXIF GPS of the {n_exif_gps} photos that have one (read as no --gps was given)"
        )
    else:
        return None
    return (f"{which} with --gps-crs EPSG:4979 reads the EXIF GPSAltitude as an ellipsoidal "
            "height, but most cameras write it above mean sea level: the GPS heights are then off by the "
            "geoid undulation (about 40-50 m in Europe). If yours does, give --gps-crs EPSG:4326+5773 "
            "(EGM96 heights; with --geoid-undulation N where PROJ has no geoid grid offline)")  # fmt: skip


#: what `adjust frame` advises for a solve stopped at its iteration limit
UNCONVERGED_ADVICE = "raise --max-iterations, or look at the datum (GPS / GCPs, the warnings above) and the outliers"  # fmt: skip
#: how :func:`~blockgraph.cli.block_run.unconverged_message` begins
UNCONVERGED_HEAD = "the adjustment stopped at its iteration limit after "


def further_cost_fall(
    result: Any, opts: FrameAdjustOptions, n: int = RECENT_ITERATIONS
) -> CostFall | None:
    """How much the cost of a frame solve stopped at its iteration limit still falls: ``n``
    further LM iterations of its last stage (the same loss, tolerances and ordering) from its
    solution, tried and not kept (the written solution is the solver's). GTSAM's LM reports no
    cost per iteration to the solver's result, so the fall over the last iterations is measured
    ahead instead (the real Berlin block: 1.3e-5 over its last 10 iterations, 1.1e-5 over 10
    further ones, 0.2 s). None for a GNC solve, or when the restart does not start at the
    solver's final cost (the last stage's graph could not be rebuilt as it was)."""
    import dataclasses

    import gtsam

    from blockgraph.factors.frame import BehindCameraLog
    from blockgraph.graphs.frame_block import (
        build_frame_graph,
        initial_values,
        points_first_ordering,
    )
    from blockgraph.solvers import frame_adjust

    if opts.strategy is RobustStrategy.GNC:
        return None
    try:
        block = result.adjusted_block()
        losses = frame_adjust.stage_losses(opts)[-1]
        fgraph = build_frame_graph(block, losses, opts.self_calibrate, warn_weak_datum=False)
        values = initial_values(block, fgraph)
        order = points_first_ordering(block, fgraph)
        params = frame_adjust._lm_params(dataclasses.replace(opts, max_iterations=n), True, order)
        with BehindCameraLog().capture():  # (GTSAM's reports of points behind a camera: said once)
            lm = gtsam.LevenbergMarquardtOptimizer(fgraph.graph, values, params)
            e0 = lm.error()
            lm.optimize()
            e1, k = lm.error(), lm.iterations()
    except Exception as exc:  # noqa: BLE001 - a diagnostic only: the warning then says less
        log.debug("further iterations not tried: %s", exc)
        return None
    if not (np.isfinite(e1) and np.isclose(e0, result.final_cost, rtol=1e-6, atol=0.0)):
        return None
    return CostFall(int(k), float(e0), float(e1), further=True)


def _missing_geoid_grid(crs: str) -> str | None:
    """The grids PROJ's most accurate transformation EPSG:4979 -> ``crs`` needs and does not have
    offline, joined (None when it has them): :func:`blockgraph.frames.map_crs.best_missing_grids`."""
    from blockgraph.frames.map_crs import best_missing_grids

    return ", ".join(best_missing_grids(GEODETIC_3D, crs)) or None


def _check_crs(what: str, crs: str, geoid_undulation_m: float | None) -> None:
    """``crs`` (given as ``what``: ``--crs``, ``--gps-crs``, a file's CRS line) is one PROJ knows
    and, holding geoid heights, can convert offline (or ``--geoid-undulation`` is given); else
    a one-line InvalidInputError naming the option and the reason, without PROJ's internals
    (before: ``--crs EPSG:99999`` failed after the matching and the solve with "Internal Proj
    Error: proj_create: ...", ``EPSG:32611+5703`` without its grid with a list of 21 grids)."""
    from blockgraph.frames.crs import parse_crs
    from blockgraph.frames.map_crs import has_geoid_heights
    from blockgraph.io.odm_gcp import crs_refusal_reason

    try:
        c = parse_crs(crs)
    except InvalidInputError as exc:
        raise InvalidInputError(
            f"adjust frame: {what} {crs!r} is not a CRS: {crs_refusal_reason(str(exc))} (give e.g. "
            "EPSG:32611, EPSG:32611+5773 for EGM96 heights, or a PROJ string)"
        ) from None
    if c.is_vertical and not c.is_compound:
        raise InvalidInputError(
            f"adjust frame: {what} {crs!r} is a vertical CRS only ({c.name}); give a horizontal "
            f"or compound one (e.g. EPSG:32611+{c.to_epsg() or 5773})"
        )
    if geoid_undulation_m is None and has_geoid_heights(crs):
        grid = _missing_geoid_grid(crs)
        if grid is not None:
            vertical = next((s.name for s in c.sub_crs_list if s.is_vertical), "a vertical datum")
            grids = grid.split(", ")
            them = f"the grid {grid}" if len(grids) == 1 else f"the grids {grid}"
            raise InvalidInputError(
                f"adjust frame: {what} {crs} has geoid heights ({vertical}), and PROJ has not {them} "
                f"it needs to convert them offline: `projsync --file {grids[0]}`"
                f"{' (and the others)' if len(grids) > 1 else ''} installs {'it' if len(grids) == 1 else 'them'} "
                "(PROJ_NETWORK=ON alone does not: grids are judged offline), or give --geoid-undulation N "
                "(m, h = H + N)"
            )


def _gps_crs_read(args: argparse.Namespace) -> bool:
    """Whether the run reads GPS coordinates in ``--gps-crs``: a CSV or the EXIF (``--gps exif``,
    or ``--images`` without ``--gps``); not the OpenSfM shots."""
    return args.gps not in (None, "opensfm") or bool(args.gps is None and getattr(args, "images", None))  # fmt: skip


def _check_geoid_undulation(args: argparse.Namespace, gcps: GcpList | Literal["opensfm"] | None, checks: GcpList | None) -> None:  # fmt: skip
    """``--geoid-undulation N`` converts the geoid heights of compound CRSs (h = H + N); refused
    when no CRS of the run has them — the GPS's (``--gps-crs``), the GCP and check files', the
    output's (``--crs``): it would change nothing, while report.json recorded it (before: silently
    ignored). Not judged with ``--pre-dtm``, whose CRS is read later."""
    from blockgraph.frames.map_crs import has_geoid_heights

    if args.geoid_undulation is None or args.pre_dtm:
        return
    crss = [("--crs", args.crs)] if args.crs else []
    if _gps_crs_read(args):
        crss.append(("--gps-crs", args.gps_crs))
    for flag, lst in (("--gcps", gcps), ("--checks", checks)):
        if isinstance(lst, GcpList):
            crss.append((f"the CRS line of {flag} {lst.path}", lst.crs))
    if any(has_geoid_heights(c) for _, c in crss):
        return
    named = "; ".join(f"{w} {c!r}" for w, c in crss) or "EPSG:4979 only"
    raise InvalidInputError(
        f"adjust frame: --geoid-undulation {args.geoid_undulation:g} converts geoid heights, those of a "
        f"compound CRS (e.g. EPSG:32633+5773, EPSG:4326+5773), but no CRS of this run has them ({named}): "
        "their heights are ellipsoidal, and it would change nothing. Leave it out, or give the compound "
        "CRS your heights are in"
    )


def _check_options(args: argparse.Namespace) -> None:
    """The option values, before anything is read or matched (before: a sigma of 0 failed after
    the 10 s of SIFT matching, as ``FrameBlock.gps_enu: image '01.jpg' has partial GPS``) and
    the image folders."""

    check_positive(args, ("--image-sigma", "--gcp-sigma-h", "--gcp-sigma-v", "--gps-sigma-h", "--gps-sigma-v", "--tukey-c", "--focal-px"), "adjust frame: ")  # fmt: skip
    # the DoD options without --pre-dtm did nothing, without a word; a negative level of
    # detection was refused after the solve as "min_change_m must be >= 0"
    check_needed_options(args, (("--post-dsm", "--pre-dtm"), ("--dod-min-change", "--pre-dtm")))
    lod = getattr(args, "dod_min_change", None)
    if lod is not None and not (np.isfinite(lod) and lod >= 0):
        raise InvalidInputError(
            f"adjust frame: --dod-min-change must be a change in metres, 0 or more, got {lod}"
        )
    if getattr(args, "max_iterations", None) is not None and args.max_iterations < 1:
        raise InvalidInputError(f"adjust frame: --max-iterations must be at least 1, got {args.max_iterations}")  # fmt: skip
    p = getattr(args, "outlier_probability", None)
    if p is not None and not (0.0 < p < 1.0):
        raise InvalidInputError(f"adjust frame: --outlier-probability must be in (0, 1), got {p}")
    for flag in ("--images", "--image-dir"):
        d = getattr(args, flag[2:].replace("-", "_"), None)
        if d is not None and not Path(d).is_dir():
            what = "is a file, not a folder" if Path(d).exists() else "does not exist"
            raise InvalidInputError(
                f"adjust frame: {flag} {d} {what} (give the folder of the photos)"
            )
    if args.crs:
        _check_crs("--crs", args.crs, args.geoid_undulation)
    if _gps_crs_read(args):  # (--images reads the EXIF GPS when no --gps is given)
        _check_crs("--gps-crs", args.gps_crs, args.geoid_undulation)


def run_frame_adjustment(args: argparse.Namespace) -> dict[str, Any]:
    """Run the whole pipeline for parsed CLI arguments; returns the report dict. Its
    ``warnings`` hold what the run warned about: the log's warnings (Helmert, weak datum,
    orientation prior, names matching no photo), the EXIF-altitude warning, the iteration limit
    and the rejected GCPs (:func:`~blockgraph.analysis.frame_report.rejected_gcps_named`, every
    one named, and :func:`~blockgraph.analysis.frame_report.rejected_gcps`, most of them)."""
    from blockgraph.graphs.frame_assembly import logged_warnings

    warned: list[str] = []

    def say(text: str | None) -> None:
        if text is not None:
            print(f"warning: {text}", file=sys.stderr)
            warned.append(text)

    with logged_warnings("blockgraph") as logged:
        return _run(args, say, logged, warned)


def _run(args: argparse.Namespace, say: Any, logged: list[str], warned: list[str]) -> dict[str, Any]:  # fmt: skip
    from blockgraph.analysis.frame_report import write_frame_outputs
    from blockgraph.io.odm_gcp import read_odm_gcp_list

    t0 = time.perf_counter()
    _check_options(args)
    progress, _ = progress_output(getattr(args, "quiet", False))  # lines on stderr
    say(_exif_altitude_warning(args, None))  # --gps exif: before anything is read
    model_frame: LocalFrame | None = None
    image_dir: Path | None = Path(args.image_dir) if args.image_dir else None
    timing: dict[str, float] = {}
    info_feat: dict[str, Any] | None = None
    gcps: GcpList | Literal["opensfm"] | None = None
    if args.gcps and Path(args.gcps).suffix.lower() == ".json":
        gcps = "opensfm"  # read once the image sizes are known
    elif args.gcps:
        gcps = read_odm_gcp_list(args.gcps)
    if isinstance(gcps, GcpList) and args.check_names:
        gcps = gcps.with_checks(
            frozenset(s.strip() for s in args.check_names.split(",") if s.strip())
        )
    checks = read_odm_gcp_list(args.checks).as_checks() if args.checks else None
    for flag, lst in (("--gcps", gcps), ("--checks", checks)):  # a geoid grid: before matching
        if isinstance(lst, GcpList):
            _check_crs(f"the CRS line of {flag} {lst.path}:", lst.crs, args.geoid_undulation)
    _check_geoid_undulation(args, gcps, checks)
    if args.colmap:
        from blockgraph.io.colmap import parts_from_colmap, read_colmap_text

        parts = parts_from_colmap(read_colmap_text(args.colmap))
        gps_llh, gps_sh, gps_sv = _gps_from_args(args, parts, image_dir)

    elif args.opensfm:
        from blockgraph.io.opensfm import read_opensfm_reconstruction, read_opensfm_tracks

        rec = read_opensfm_reconstruction(args.opensfm)
        tracks = Path(args.tracks) if args.tracks else Path(args.opensfm).with_name("tracks.csv")
        if not tracks.is_file():
            raise InvalidInputError(f"OpenSfM tracks file {tracks} not found (give --tracks FILE)")
        rec = rec.with_tracks(*read_opensfm_tracks(tracks, rec.image_sizes()))
        parts, model_frame = rec.parts, rec.frame
        if args.gps == "opensfm":
            ok = np.isfinite(rec.gps_enu).all(axis=1)
            gps_llh = np.full((len(parts.image_names), 3), np.nan)
            lon, lat, h = rec.frame.geodetic_from_enu(rec.gps_enu[ok])
            gps_llh[ok] = np.column_stack([lon, lat, h])
            gps_sh = np.where(ok, rec.gps_dop_m, np.nan)
            gps_sv = 2.0 * gps_sh
        else:
            gps_llh, gps_sh, gps_sv = _gps_from_args(args, parts, image_dir)
    else:
        from blockgraph.features.initialise import parts_from_images

        image_dir = Path(args.images)
        n_gps = _validate_before_matching(args, gcps, checks)
        exif_gps = args.gps == "exif" or args.gps is None
        if args.gps is None:  # EXIF GPS, read as no --gps was given: warned when there is some
            say(_exif_altitude_warning(args, n_gps))
        t1 = time.perf_counter()
        parts, gps_llh, info_feat = parts_from_images(
            image_dir, gps_csv=None if exif_gps else Path(args.gps), gps_crs=args.gps_crs,
            geoid_undulation_m=args.geoid_undulation, focal_px=args.focal_px, progress=progress,
        )  # fmt: skip
        timing["features_s"] = time.perf_counter() - t1
        gps_sh = np.full(len(parts.image_names), np.nan)
        gps_sv = np.full(len(parts.image_names), np.nan)
        if not exif_gps:  # the CSV's per-image sigmas (parts_from_images used its positions)
            gps_llh, gps_sh, gps_sv = _gps_from_args(args, parts, image_dir)
    if gcps == "opensfm":
        from blockgraph.io.opensfm import read_opensfm_gcps

        sizes = {
            n: (parts.cameras[c].width_px, parts.cameras[c].height_px)
            for n, c in zip(parts.image_names, parts.camera_index.tolist(), strict=True)
        }
        gcps = read_opensfm_gcps(args.gcps, sizes)
        if args.check_names:
            gcps = gcps.with_checks(
                frozenset(s.strip() for s in args.check_names.split(",") if s.strip())
            )
    defaults = FrameDefaults(
        args.image_sigma, args.gcp_sigma_h, args.gcp_sigma_v, args.gps_sigma_h, args.gps_sigma_v
    )
    control = gcps.to_control(args.geoid_undulation) if isinstance(gcps, GcpList) else None
    if checks is not None:
        chk = checks.to_control(args.geoid_undulation)
        control = chk if control is None else control.concatenate(chk)
    gps_source = {"exif": "exif (the photos' EXIF)", "opensfm": "opensfm (the OpenSfM shots)"}.get(
        str(args.gps), args.gps or "exif (the photos' EXIF, read as no --gps was given)"
    )
    inputs = FrameInputs(parts, model_frame, gps_llh, gps_sh, gps_sv, control,
                         gps_source=gps_source, gcp_source=args.gcps)  # fmt: skip
    block, info = assemble_frame_block(inputs, defaults)
    opts = FrameAdjustOptions(
        robust=RobustLoss.parse(args.robust), strategy=RobustStrategy.parse(args.strategy), self_calibrate=args.self_calibrate,
        max_iterations=args.max_iterations, tukey_c=args.tukey_c, outlier_probability=args.outlier_probability,
    )  # fmt: skip
    result = adjust_frame_block(block, opts, progress=progress)
    fall = None
    if result.termination.value == "max_iterations":
        progress(f"the solve stopped at its iteration limit: trying {RECENT_ITERATIONS} further iterations (not kept)")  # fmt: skip
        fall = further_cost_fall(result, opts)
    unconverged = unconverged_message(
        result.termination.value, result.iterations, UNCONVERGED_ADVICE, fall
    )
    crs = args.crs or (
        gcps.crs if gcps is not None else (checks.crs if checks is not None else GEODETIC_3D)
    )
    options = {
        "input": "colmap" if args.colmap else ("opensfm" if args.opensfm else "images"),
        "robust": opts.robust.value, "strategy": opts.strategy.value, "huber_k": opts.huber_k, "tukey_c": opts.tukey_c, "outlier_probability": opts.outlier_probability,
        "self_calibrate": opts.self_calibrate, "image_sigma_px": defaults.image_sigma_px,
        "gcp_sigma_h_m": defaults.gcp_sigma_h_m, "gcp_sigma_v_m": defaults.gcp_sigma_v_m,
        "gps": args.gps, "gps_crs": args.gps_crs, "gps_sigma_h_m": defaults.gps_sigma_h_m, "gps_sigma_v_m": defaults.gps_sigma_v_m,
        "crs": crs, "geoid_undulation_m": args.geoid_undulation, "max_iterations": opts.max_iterations,
    }  # fmt: skip
    timing["total_s"] = time.perf_counter() - t0
    dod = _dem_of_difference(args, result) if args.pre_dtm else None
    from blockgraph.solvers.frame_session import FRAME_SESSION_FILE, save_frame_session

    extra: dict[str, Any] = {"georeferencing": info, "session": FRAME_SESSION_FILE}
    if info_feat is not None:
        extra["matching"] = info_feat

    def session(stage: Path) -> None:  # the output folder is the session: `blockgraph update`
        save_frame_session(stage, result, crs=crs, options=options, batch_timing=dict(timing),
                           geoid_undulation_m=args.geoid_undulation, georeferencing=info,
                           **({"matching": info_feat} if info_feat is not None else {}))  # fmt: skip

    # what the run warned about: the log's warnings and the CLI's, in their order, then the
    # iteration limit (printed by _cmd after the summary line, as before)
    run_warnings = [*logged, *warned] + ([unconverged] if unconverged else [])

    return write_frame_outputs(
        result,
        args.out,
        crs,
        options,
        timing,
        extra,
        args.geoid_undulation,
        plots=not args.no_plots,
        dod=dod,
        extra_files=session,
        warnings=run_warnings,
    )


def _dem_of_difference(
    args: argparse.Namespace, result: Any
) -> tuple[Any, tuple[float, float, float, float]]:
    """DoD of the post surface (``--post-dsm`` raster, else the adjusted tie points gridded onto
    the DTM) against ``--pre-dtm``; the points go to the DTM's CRS (vertical datum included)."""
    from blockgraph.analysis.dem_difference import dem_of_difference, grid_points
    from blockgraph.frames.map_crs import map_from_enu
    from blockgraph.io.dod_rasters import read_dem_grid, read_dem_pair

    if args.post_dsm:
        pair = read_dem_pair(args.pre_dtm, args.post_dsm)
        post = pair.post_z
    else:
        pair = read_dem_grid(args.pre_dtm)
        b = result.block
        keep = b.tie_mask & np.isfinite(result.points_enu).all(axis=1)
        pts = map_from_enu(result.points_enu[keep], pair.crs_wkt, b.frame, args.geoid_undulation)
        x0, dx, _, y0, _, dy = pair.transform
        post = grid_points(pts, x0, y0, dx, dy, pair.pre_z.shape)
    lod = 0.0 if args.dod_min_change is None else args.dod_min_change
    return dem_of_difference(pair.pre_z, post, pair.cell_area_m2, lod), pair.extent


def _cmd(args: argparse.Namespace) -> int:
    report = run_frame_adjustment(args)
    c, g = report["checkpoints"], report["gcps"]

    def f(v: Any) -> str:
        return "n/a" if v is None else f"{v:.4g}"

    n_rejected = len(rejected_gcp_names(report))
    print(
        f"{report['termination']} after {report['iterations']} iterations; "
        f"checks: {c['count']} pts rmse plane {f(c['rmse_plane_m'])} m, h {f(c['rmse_h_m'])} m, {f(c['rmse_px'])} px; "
        f"GCPs: {g['count']} pts rmse plane {f(g['rmse_plane_m'])} m"
        + (f", {n_rejected} rejected" if n_rejected else "")
        + f"; outliers: {len(report['outliers'])}; "
        f"tie rmse {f(report['tie_points']['rmse_px'])} px -> {args.out}"
    )
    # the iteration-limit warning of the run (with how much the cost still falls), as report.json
    limit = [w for w in report.get("warnings", ()) if w.startswith(UNCONVERGED_HEAD)]
    if limit:
        print(f"warning: {limit[0]}", file=sys.stderr)
    else:
        warn_unconverged(report["termination"], report["iterations"], UNCONVERGED_ADVICE)
    # every rejected GCP named, then the majority warning (report.json holds both)
    for text in (rejected_gcps_named(report), rejected_gcps(report), implausible_checks(report)):
        if text:
            print(f"warning: {text}", file=sys.stderr)
    return 0


def register_adjust(adjust_sub: Any) -> None:
    """Add ``frame`` to the ``adjust`` command group's sub-parsers."""
    d = FrameDefaults()
    p = adjust_sub.add_parser(
        "frame", help="UAV / aerial frame-camera bundle adjustment with GPS, GCPs and robust tie points",
        description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--colmap",
        metavar="DIR",
        help="COLMAP text model (cameras.txt, images.txt, points3D.txt); one of --colmap, --opensfm, "
        "--images is required",
    )
    src.add_argument(
        "--opensfm",
        metavar="FILE",
        help="OpenSfM reconstruction.json (tracks from --tracks or tracks.csv beside it); one of "
        "--colmap, --opensfm, --images is required",
    )
    src.add_argument(
        "--images",
        metavar="DIR",
        help="images: SIFT tie points, initialisation from GPS + EXIF focal length; one of --colmap, "
        "--opensfm, --images is required",
    )
    p.add_argument(
        "--tracks",
        metavar="FILE",
        help="OpenSfM tracks.csv (default: tracks.csv beside reconstruction.json)",
    )
    p.add_argument(
        "--image-dir",
        metavar="DIR",
        help="image folder for --gps exif with --colmap/--opensfm (default: none; --images is its own)",
    )
    p.add_argument(
        "--gps",
        metavar="exif|opensfm|FILE",
        help="GPS source: EXIF of the images, the OpenSfM shots, or a CSV image,x,y,z[,sigma_h_m,sigma_v_m] "
        "(default: the photos' EXIF GPS with --images, none with --colmap / --opensfm)",
    )
    p.add_argument(
        "--gps-crs",
        default=GEODETIC_3D,
        metavar="CRS",
        help="CRS of the GPS coordinates (default: %(default)s, lon, lat, ellipsoidal h)",
    )
    p.add_argument(
        "--gcps",
        metavar="FILE",
        help="control points: ODM gcp_list.txt, or OpenSfM ground_control_points.json (default: none)",
    )
    p.add_argument(
        "--checks",
        metavar="FILE",
        help="check points in gcp_list.txt format, never used in the solve (default: none; also "
        "role=check in --gcps)",
    )
    p.add_argument(
        "--check-names",
        metavar="A,B,...",
        help="names in --gcps to use as check points instead (default: none)",
    )
    p.add_argument(
        "--crs",
        metavar="CRS",
        help="output CRS of cameras.csv and colmap/ (default: the GCP file's, else EPSG:4979)",
    )
    p.add_argument(
        "--geoid-undulation",
        type=float,
        metavar="N_M",
        help="constant geoid undulation N (m, h = H + N) for the geoid heights of compound CRSs when "
        "PROJ has no geoid grid (refused when no CRS of the run is compound) (default: none, PROJ's "
        "geoid grids)",
    )
    p.add_argument(
        "--robust",
        default="tukey",
        choices=[m.value for m in RobustLoss],
        help="final robust loss (default: %(default)s, reached via L2 -> Huber -> Tukey)",
    )
    p.add_argument(
        "--strategy",
        default="schedule",
        choices=[m.value for m in RobustStrategy],
        help="robust strategy: schedule (L2 -> ... -> the final loss), gnc (GTSAM GNC from the L2 "
        "optimum) or direct (the final loss only) (default: %(default)s)",
    )
    p.add_argument(
        "--tukey-c",
        type=float,
        default=4.685,
        metavar="C",
        help="Tukey threshold on whitened residuals (default: %(default)s)",
    )
    p.add_argument(
        "--outlier-probability",
        type=float,
        default=0.999,
        metavar="P",
        help="flag residuals whose squared whitened norm exceeds this chi-square quantile (default: %(default)s)",
    )
    p.add_argument(
        "--image-sigma",
        type=float,
        default=d.image_sigma_px,
        metavar="PX",
        help="image observation sigma (default: %(default)s px)",
    )
    p.add_argument(
        "--gcp-sigma-h",
        type=float,
        default=d.gcp_sigma_h_m,
        metavar="M",
        help="GCP horizontal sigma when the file gives none (default: %(default)s m)",
    )
    p.add_argument(
        "--gcp-sigma-v",
        type=float,
        default=d.gcp_sigma_v_m,
        metavar="M",
        help="GCP vertical sigma when the file gives none (default: %(default)s m)",
    )
    p.add_argument(
        "--gps-sigma-h",
        type=float,
        default=d.gps_sigma_h_m,
        metavar="M",
        help="GPS horizontal sigma when the file gives none (default: %(default)s m)",
    )
    p.add_argument(
        "--gps-sigma-v",
        type=float,
        default=d.gps_sigma_v_m,
        metavar="M",
        help="GPS vertical sigma when the file gives none (default: %(default)s m)",
    )
    p.add_argument(
        "--self-calibrate",
        action="store_true",
        help="estimate focal length, principal point and k1, k2, p1, p2 (default: intrinsics fixed)",
    )
    p.add_argument(
        "--focal-px",
        type=float,
        metavar="PX",
        help="focal length in pixels for --images when EXIF has none (default: the EXIF's)",
    )
    p.add_argument(
        "--max-iterations",
        type=int,
        default=100,
        metavar="N",
        help="LM iterations per stage (default: %(default)s)",
    )
    p.add_argument(
        "--pre-dtm",
        metavar="TIF",
        help="pre-event DTM (GeoTIFF, projected CRS): report a DEM of difference, report.json "
        "dem_of_difference and dod.png (default: none, no DoD)",
    )
    p.add_argument(
        "--post-dsm",
        metavar="TIF",
        help="post-event DSM raster for the DoD, with --pre-dtm (default: the adjusted tie points, gridded)",
    )
    p.add_argument(
        "--dod-min-change",
        type=float,
        metavar="M",
        help="level of detection for the DoD, with --pre-dtm: smaller changes are not counted (default: 0 m)",
    )
    p.add_argument(
        "--no-plots",
        action="store_true",
        help="skip the plots, residuals.png and, with --pre-dtm, dod.png; report.json still has "
        "dem_of_difference (default: drawn)",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress output (matching, solve) on stderr (default: shown)",
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output folder, written atomically (required)"
    )
    p.set_defaults(func=_cmd)


def register(sub: Any) -> None:
    """Create the ``adjust`` group and add ``frame`` (only for a CLI where nothing else creates it)."""
    p = sub.add_parser("adjust", help="block adjustment (frame cameras, satellites)")
    register_adjust(p.add_subparsers(dest="adjust_command", metavar="SENSOR", required=True))

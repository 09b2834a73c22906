"""``blockgraph adjust satellite``: RPC bias compensation of a satellite block."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

DESCRIPTION = """\
Adjust the image-space biases of RPC images with GCPs and tie points (one GTSAM-style factor
graph solved by Levenberg-Marquardt with Schur elimination of the ground points).

inputs
  --rpc FILE...        RPC files in any format blockgraph reads; each image is named by the file
                       stem without _RPC (foo_RPC.TXT and foo.RPB -> foo)
  --points FILE        points.csv: id,role,lon_deg,lat_deg,h_m[,sigma_xy_m,sigma_h_m]; role is
                       gcp, check or tie; WGS84 degrees, ellipsoidal heights; tie rows may leave
                       coordinates empty. An ASP .gcp file or a GeoJSON of GCP marks
                       (orthority's gcps.geojson: Point lon,lat,h; properties id, filename, ji =
                       [col, row]) is accepted too (its image observations are added).
  --observations FILE  obs.csv: image,point,col,row[,sigma_px]; col/row 0-based, pixel centre
                       (the GDAL/rpcm convention)
  --strips FILE        strips.csv: image,strip; scenes of one strip share one bias (virtual strip)

outputs in --out DIR (written only when the run succeeds)
  report.json          options, check point and GCP RMSEs (px and m: X, Y, plane, H, 3-D),
                       tie point residuals (ties: rmse_px, max_px over the rays kept), per-image
                       bias parameters and sigmas with their frame (images.*.bias_frame:
                       dcol = sum a_n phi_n(u, v), drow = sum b_n phi_n(u, v), phi in basis,
                       u = (col + offset_col_px - col0_px) / scale_px, v likewise with rows;
                       a parameter is the shift it causes at u or v = 1, about the image edge),
                       termination, costs, outliers, warnings, timing, rpc_writeback_max_px
  residuals.csv        image,point,role,dcol_px,drow_px,weight,outlier,dcol_surveyed_px,
                       drow_surveyed_px,prior_outlier: measured - predicted, tie points and GCPs
                       through their adjusted coordinates, check points through their surveyed
                       ones; GCP rows also through the surveyed coordinates (as report.json's gcps)
                       and whether the robust loss rejected the GCP's ground prior
  points.csv           adjusted tie/GCP points and intersected check points with sigmas
  points.geojson       the same points (WGS84 lon/lat, ellipsoidal h) for GIS, check points and
                       GCPs with their survey and error dx/dy/dh_m, GCPs rejected flagged
  rpc/<image>_RPC.TXT  adjusted RPCs (GDAL format) reproducing RPC + bias
  residuals.png        check point and GCP residual vectors over the image footprints (not with
                       --no-plots)
  residuals_hist.png   histograms of the radial image residuals (px): check points, GCPs, tie points
                       (not with --no-plots)
  session.pkl          the adjustment as a session (a Python pickle: open only folders you trust):
                       `blockgraph update DIR` adds GCPs, tie points and observations to it
                       (iSAM2) and keeps each earlier report.json as history/report_NNN.json; an
                       adjust into DIR removes an earlier session and its history/
"""

EPILOG = """\
defaults: --bias affine, --robust tukey (L2 -> Huber -> Tukey 4.685 schedule), image sigma 1 px,
GCP sigmas 0.5 m horizontal / 1.0 m vertical where points.csv gives none. Check points are never
used in the solve. A block that the observations cannot determine (e.g. an affine bias on an
image without GCPs and without a bias prior) stops with an error naming the free parameters;
add GCPs or --bias-prior-sigma. Before the solve, an observation outside its image (W x H px by
its RPC, col in [-0.5, W - 0.5], 1 px of tolerance) stops with an error naming its file and line.

example:
  blockgraph adjust satellite --rpc img1_RPC.TXT img2_RPC.TXT --points points.csv \\
      --observations obs.csv --bias affine --out result/
"""


def check_observations_in_images(models: Sequence[Any], obs: Any) -> None:
    """Refuse an observation outside its image, naming its file and line: the image is the one
    its RPC describes, ``W = 2 |col_scale|`` by ``H = 2 |row_scale|`` px with pixel centres at
    ``0..W-1`` (col in ``[-0.5, W - 0.5]``, the box ``col_off ± col_scale`` included) ±
    :data:`~blockgraph.graphs.observations.OBSERVATION_TOLERANCE_PX`, as ``adjust pushbroom``
    checks; when every such observation lies inside with col and row swapped, the message says so.
    Skipped for an image whose RPC box does not describe its observations, nor them with col and
    row exchanged (a crop RPC, whose offsets describe the full scene: :meth:`RpcModel.box_describes`). Before: only marks beyond
    twice the box were refused, so col/row swapped in obs.csv (col 20421 in an image 18609 px wide)
    was solved and blamed on "a table noisier than --image-sigma" (median normalised residual
    2.75e3)."""
    from blockgraph.errors import InvalidInputError
    from blockgraph.graphs.observations import OBSERVATION_TOLERANCE_PX as tol

    for m in models:
        ks = np.flatnonzero(np.array([i == m.name for i in obs.image], dtype=bool))
        c, r = obs.col[ks], obs.row[ks]
        if not ks.size or not (m.box_describes(c, r) or m.box_describes(r, c)):
            continue  # (described with col and row exchanged: the whole table swapped, not a crop)
        e = m.extent()
        w, h = round(2.0 * abs(m.col_scale)), round(2.0 * abs(m.row_scale))
        c0, c1 = min(-0.5, e.col_min), max(w - 0.5, e.col_max)
        r0, r1 = min(-0.5, e.row_min), max(h - 0.5, e.row_max)

        def inside(c: Any, r: Any) -> Any:
            return (c >= c0 - tol) & (c <= c1 + tol) & (r >= r0 - tol) & (r <= r1 + tol)  # noqa: B023

        out = ~inside(c, r)
        if not out.any():
            continue
        k = int(ks[np.flatnonzero(out)[0]])
        n = int(out.sum())
        hint = (
            f"with col and row exchanged {'it' if n == 1 else f'all {n}'} would lie inside: are the two "
            "columns swapped? (col is the sample, across the image's width, row the line; the header "
            "names the columns, so it must give them in the order of the values)"
            if bool(inside(r[out], c[out]).all())
            else "check the col and row columns (col is the sample, row the line), the pixel convention "
            "(0-based pixel centres) and that the observation belongs to this image"
        )
        raise InvalidInputError(
            f"{obs.where(k)}: col {obs.col[k]:.3f}, row {obs.row[k]:.3f} lies outside image {m.name!r} "
            f"(by its RPC: col in [{c0:g}, {c1:g}], row in [{r0:g}, {r1:g}], 0-based pixel centres, "
            f"± {tol:g} px); {n} of the image's {ks.size} observations are outside; {hint}"
        )


def register_adjust(adjust_sub: Any) -> None:
    from blockgraph.cli.block_run import (
        add_height_arguments,
        add_output_arguments,
        add_robust_arguments,
        add_run_arguments,
        add_sigma_arguments,
    )

    p = adjust_sub.add_parser(
        "satellite",
        help="RPC bias compensation (shift, shift-drift, affine, poly2) with GCPs and tie points",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--rpc",
        type=Path,
        nargs="+",
        required=True,
        metavar="FILE",
        help="RPC files, one per image (required)",
    )
    p.add_argument(
        "--points",
        type=Path,
        required=True,
        metavar="FILE",
        help="points.csv (or an ASP .gcp file, or a GeoJSON of GCP marks) (required)",
    )
    p.add_argument(
        "--observations",
        type=Path,
        metavar="FILE",
        help="obs.csv (required unless --points is a .gcp or GeoJSON file)",
    )
    p.add_argument(
        "--bias",
        default="affine",
        choices=["shift", "shift-drift", "affine", "poly2"],
        help="image-space bias model (default: %(default)s)",
    )
    p.add_argument(
        "--strips",
        type=Path,
        metavar="FILE",
        help="strips.csv (image,strip): enables virtual strips (default: none, no strips)",
    )
    p.add_argument("--scope", default="auto", choices=["auto", "scene", "virtual-strip"],
                   help="which images share a bias: auto = virtual-strip when --strips is given, else scene (default: %(default)s)")  # fmt: skip
    add_robust_arguments(p)
    p.add_argument(
        "--dem",
        type=Path,
        metavar="FILE",
        help="DEM (SRTM .hgt or GeoTIFF) for the virtual-strip shifts (with --strips; unused otherwise) "
        "(default: none, the shifts at the mean height of the surveyed points)",
    )
    p.add_argument("--dem-geoid-offset", type=float, metavar="N_M",
                   help="geoid undulation N (m) to add to a DEM of orthometric heights (h = H + N); needs --dem "
                        "(default: none: the DEM must hold ellipsoidal heights; a geoid one, e.g. SRTM, is refused without it)")  # fmt: skip
    add_sigma_arguments(p)
    add_height_arguments(p, "points.csv (or of the ASP .gcp file, or of the GeoJSON of GCP marks)")
    p.add_argument(
        "--bias-prior-sigma",
        type=float,
        metavar="PX",
        help="weak zero-mean prior on every bias parameter (default: none, no prior: every bias "
        "parameter must be determined by the GCPs and tie points)",
    )
    add_run_arguments(p)
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from blockgraph.analysis.satellite import (
        SatelliteOptions,
        adjust_satellite,
        solution_rejected_gcps,
        write_satellite_outputs,
    )
    from blockgraph.cli.block_run import (
        CostTrace,
        check_needed_options,
        check_options,
        ellipsoidal_heights,
        input_options,
        print_summary,
        progress_output,
        read_points_and_observations,
        say_promoted,
    )
    from blockgraph.errors import InvalidInputError
    from blockgraph.factors.bias import BiasModel
    from blockgraph.factors.robust import RobustLoss
    from blockgraph.graphs.observations import ImageObservations
    from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock
    from blockgraph.io import read_dem, read_rpc
    from blockgraph.io.gcp_geojson import is_gcp_geojson, read_gcp_geojson
    from blockgraph.io.tables import read_asp_gcp, read_observations_csv, read_strips_csv

    check_options(args)
    check_needed_options(args, (("--dem-geoid-offset", "--dem"),))
    if args.dem is not None and not args.dem.is_file():  # (before: not opened without --strips)
        what = "a folder, not a DEM file" if args.dem.is_dir() else "no such file"
        raise InvalidInputError(f"--dem {args.dem}: {what}")
    t0 = time.perf_counter()
    say, progress = progress_output(args.quiet)

    models = tuple(read_rpc(p) for p in args.rpc)
    by_name: dict[str, list[str]] = {}
    for path, m in zip(args.rpc, models, strict=True):
        by_name.setdefault(m.name, []).append(str(path))
    twice = {n: ps for n, ps in by_name.items() if len(ps) > 1}
    if twice:  # (before: "duplicate image names [...]" without the files)
        n, ps = next(iter(twice.items()))
        raise InvalidInputError(
            f"--rpc: {len(ps)} files give the image name {n!r} (an image is named after its RPC file's "
            f"stem): {', '.join(ps)}"
            + (f"; and {len(twice) - 1} more such names" if len(twice) > 1 else "")
        )
    # (an --out whose rpc/ holds the input RPCs is refused by the CLI's output guard, io.outputs)
    say(f"read {len(models)} RPC models: {', '.join(m.name for m in models)}")
    geojson = is_gcp_geojson(args.points)
    if args.points.suffix.lower() == ".gcp" or geojson:
        points, obs = (
            read_gcp_geojson(
                args.points, default_sigma_px=args.image_sigma, image_names=[m.name for m in models]
            )
            if geojson
            else read_asp_gcp(args.points)
        )
        if args.observations is not None:
            obs = ImageObservations.concatenate(
                [obs, read_observations_csv(args.observations, default_sigma_px=args.image_sigma)]
            )
    else:
        if args.observations is None:
            raise InvalidInputError(
                "--observations is required unless --points is an ASP .gcp file or a GeoJSON of GCP marks"
            )
        points, obs = read_points_and_observations(args.points, args.observations, args.image_sigma)
    points = ellipsoidal_heights(points, args.geoid_undulation)
    say_promoted(points, args.gcps)
    check_observations_in_images(models, obs)
    strips = read_strips_csv(args.strips) if args.strips else None
    scope = (
        BiasScope.VIRTUAL_STRIP
        if (args.scope == "virtual-strip" or (args.scope == "auto" and strips))
        else BiasScope.SCENE
    )
    surface = None
    unused: list[str] = []
    if args.dem and scope is not BiasScope.VIRTUAL_STRIP:
        # (before: read and ignored without a word, even a DEM of another continent; then said on
        # the console only, report.json did not record it)
        unused.append(f"--dem {args.dem} is not used: the DEM serves the virtual-strip shifts "
                      "(--strips, --scope virtual-strip); each scene here has its own bias")  # fmt: skip
        print(f"warning: {unused[-1]}", file=sys.stderr)
    elif args.dem:
        try:
            surface = (
                read_dem(args.dem, geoid_offset_m=args.dem_geoid_offset)
                if args.dem_geoid_offset is not None
                else read_dem(args.dem)
            )
        except InvalidInputError as exc:
            # the reader speaks its API (geoid_offset_m=N): the option here is --dem-geoid-offset
            msg = str(exc)
            if "geoid_offset_m=N" in msg:
                raise InvalidInputError(
                    f"{args.dem}: the DEM holds geoid (orthometric) heights, not ellipsoidal ones: give "
                    "--dem-geoid-offset N, the geoid undulation N (m) of the area (h = H + N; e.g. about "
                    "+47 m in central Europe; 0 uses the heights unchanged, an error of |N|)"
                ) from exc
            raise
    if scope is BiasScope.VIRTUAL_STRIP and strips is None:
        raise InvalidInputError("--scope virtual-strip needs --strips")
    block = SatelliteBlock(models, points, obs, strips, surface)
    say(
        f"block: {len(points)} points, {len(obs)} observations, scope {scope.value}, bias {args.bias}"
    )
    options = SatelliteOptions(
        bias=BiasModel.parse(args.bias), scope=scope, robust=RobustLoss.parse(args.robust),
        tukey_threshold=args.tukey_threshold,
        gcp_sigma_xy_m=args.gcp_sigma_xy, gcp_sigma_h_m=args.gcp_sigma_h,
        bias_prior_sigma_px=args.bias_prior_sigma, max_iterations=args.max_iterations,
        gcp_ids=tuple(args.gcps) if args.gcps else None,
    )  # fmt: skip

    trace = CostTrace(progress)  # the costs of the last stage: how much they still fell
    adj = adjust_satellite(block, options, callback=trace)
    if unused:
        adj = dataclasses.replace(adj, warnings=[*unused, *adj.warnings])
    out = write_satellite_outputs(
        adj,
        args.out,
        plots=not args.no_plots,
        input_options=input_options(args),
        session=True,  # the output folder is the session that `blockgraph update DIR` continues
    )
    # the tie figures as report.json holds them (computed once, when the report was written)
    ts = json.loads((out / "report.json").read_text())["ties"]
    ties: tuple[str, ...] = (
        (f"tie points ({ts['count']}, {ts['n_observations']} rays): {ts['rmse_px']:.3f} px RMS, max {ts['max_px']:.3f} px "
         f"over the rays kept; {ts['n_outliers']} rejected",)
        if ts["count"] and ts["rmse_px"] is not None else ()
    )  # fmt: skip
    dropped = adj.info.dropped_points
    if dropped:  # (before: only report.json dropped_points said so)
        ties += (f"left out of the solve: {len(dropped)} tie point(s) seen in fewer than two images or "
                 f"points never observed ({', '.join(dropped[:5])}{', ...' if len(dropped) > 5 else ''}; "
                 "report.json dropped_points)",)  # fmt: skip
    print_summary(adj.result, adj.checkpoints, adj.initial_checkpoints, adj.gcps, details=ties,
                  outliers_note=f"; RPC write-back max error {adj.rpc_writeback_max_px:.2e} px",
                  out=out, t0=t0, solve_s=adj.timing["solve_s"],
                  gcps_rejected=solution_rejected_gcps(adj).ids, trace=trace)  # fmt: skip
    return 0

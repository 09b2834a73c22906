"""``blockgraph adjust pushbroom``: rigorous pushbroom (attitude/ephemeris) adjustment."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

DESCRIPTION = """\
Adjust the exterior orientation of rigorous pushbroom models (attitude roll/pitch/yaw offsets and
time polynomials in the orbital frame; optionally an orbital position bias and a look-angle scale)
with GCPs and tie points, and regenerate RPC00B from the adjusted models.

inputs
  --model FILE...      physical models: Pleiades DIMAP v1 (PHRDIMAP_*.XML), DigitalGlobe XML with
                       IMD/EPH/ATT/GEO, usgscsm line-scan ISD JSON; each image is named by the file
                       stem (PHRDIMAP_P1BP--2018122638935449CP.XML -> PHRDIMAP_P1BP--2018122638935449CP)
  --points FILE        points.csv: id,role,lon_deg,lat_deg,h_m[,sigma_xy_m,sigma_h_m]; role is
                       gcp, check or tie; degrees on the models' body ellipsoid (WGS84 for Earth),
                       ellipsoidal heights; tie rows may leave coordinates empty
  --observations FILE  obs.csv: image,point,col,row[,sigma_px]; col/row 0-based, pixel centre
                       (the internal convention; vendor conventions are converted by the readers)
  --groups FILE        image,strip table: the scenes of one strip share one correction whose time
                       polynomials span the strip

outputs in --out DIR (written only when the run succeeds)
  report.json          options, check point and GCP RMSEs (px and m: X, Y, plane, H, 3-D), the
                       correction parameters and sigmas per group (attitude in urad, position in m,
                       look scale in ppm), termination, costs, outliers, timing, rpc_fit_max_px
  residuals.csv        image,point,role,dcol_px,drow_px,weight,outlier (measured - predicted:
                       adjusted coordinates, check points surveyed), dcol_surveyed_px,
                       drow_surveyed_px, prior_outlier (GCP rows: against the survey, and
                       whether the GCP's ground prior was rejected)
  points.csv           adjusted tie/GCP points and intersected check points with sigmas
  points.geojson       the same points (WGS84 lon/lat, ellipsoidal h) for GIS, check points and
                       GCPs with their survey and error dx/dy/dh_m (not for a Mars or Moon model:
                       GeoJSON is WGS84)
  rpc/<image>_RPC.TXT  RPC00B fitted to each adjusted rigorous model (GDAL format) over the
                       image and the surveyed points' heights ± 500 m (within the model's range;
                       report.json images.*.rpc_fit: fit/check errors, fit_h_range_m); points
                       outside that height range do not project through it
  residuals.png        check point and GCP residual vectors over the image footprints (not with
                       --no-plots)
  residuals_hist.png   histograms of the radial image residuals (px): check points, GCPs, tie points
                       (not with --no-plots)
  no session.pkl: `blockgraph update` does not continue a pushbroom adjustment (an earlier run's
  session.pkl and history/ in DIR are removed)
"""

EPILOG = """\
defaults: --attitude-order 0 (constant roll/pitch/yaw offsets; N adds tau^1..tau^N drifts, tau the
image time normalised to [-1, 1]), no position bias, no look-angle scale, --robust tukey
(L2 -> Huber -> Tukey 4.685), image sigma 1 px, GCP sigmas 0.5 m horizontal / 1.0 m vertical where
points.csv gives none. Check points are never used in the solve. A set-up the observations cannot
determine (GCPs on one line with a drift term, an order above what the GCPs support, a position
bias without a prior on a single image...) stops with an error naming the free parameters and
pointing to --attitude-order / --attitude-prior-sigma / --position-prior-sigma. Before the solve,
an observation outside its image, or a surveyed point that does not project into an image it is
observed in (lon/lat swapped, geoid heights, wrong image; beyond max(10 %, 500 px) of the image),
stops with an error naming it; after it, a solution that rejects most observations or makes the
check points much worse stops with an error naming the suspect GCPs. Nothing is written then.

example:
  blockgraph adjust pushbroom --model PHRDIMAP_A.XML PHRDIMAP_B.XML --points points.csv \\
      --observations obs.csv --attitude-order 1 --out result/
"""


#: the highest --attitude-order (CorrectionSet's limit, refused there as
#: "CorrectionSet.attitude_order must be an integer in [0, 8]", an API name on the command line)
MAX_ATTITUDE_ORDER = 8
#: an RPC regenerated from an adjusted rigorous model worse than this (px, max) is warned about
RPC_FIT_WARN_PX = 0.1
#: the --rpc-grid accepted: nodes per image axis, height layers (the fit needs at least 3 x 3 and
#: 4, a cubic in height; 101 x 101 x 41 took 27 s and 0.8 GB for a Pleiades scene; before, no upper
#: limit: 1000 100 asked for 24 GB and ended in a numpy _ArrayMemoryError traceback)
RPC_GRID_NXY = (3, 101)
RPC_GRID_NH = (4, 41)
#: and at least this many nodes in all, NXY² × NH (the RPC fit's minimum of correspondences)
RPC_GRID_MIN_NODES = 60


def check_rpc_grid(n_xy: int, n_h: int) -> None:
    """Refuse an ``--rpc-grid NXY NH`` outside :data:`RPC_GRID_NXY` / :data:`RPC_GRID_NH` or with
    fewer than :data:`RPC_GRID_MIN_NODES` nodes, naming the flag and the range."""
    from blockgraph.errors import InvalidInputError

    (lo, hi), (hlo, hhi) = RPC_GRID_NXY, RPC_GRID_NH
    if not (lo <= n_xy <= hi and hlo <= n_h <= hhi):
        raise InvalidInputError(
            f"--rpc-grid {n_xy} {n_h}: NXY (nodes per image axis) must lie in {lo}..{hi} and NH (height "
            f"layers) in {hlo}..{hhi} (default 15 7)"
        )
    if n_xy * n_xy * n_h < RPC_GRID_MIN_NODES:
        raise InvalidInputError(
            f"--rpc-grid {n_xy} {n_h}: {n_xy * n_xy * n_h} nodes, the RPC fit needs at least "
            f"{RPC_GRID_MIN_NODES} (NXY x NXY x NH; e.g. 4 4 or 3 7)"
        )


def _output_warnings(adj: Any) -> list[str]:
    """What the written RPCs of a pushbroom adjustment cannot carry: another body than WGS84
    (GDAL's RPC format has none: a Mars model's RPC reads as an Earth one), a fit coarser than
    ``RPC_FIT_WARN_PX`` (before: said in the summary line only)."""
    from blockgraph.frames.geodesy import WGS84

    out = []
    for m in adj.block.models:
        e = m.ellipsoid
        if m.name in adj.rpc_fits and (abs(e.a_m - WGS84.a_m) > 1.0 or abs(e.b_m - WGS84.b_m) > 1.0):  # fmt: skip
            out.append(f"the ellipsoid of {m.name} is not WGS84 (a {e.a_m:.1f} m, b {e.b_m:.1f} m: another body), "
                       f"but rpc/{m.name}_RPC.TXT cannot say so: GDAL and other RPC readers take its lon/lat/h "
                       "as WGS84 (Earth); use it only with tools told the body (report.json images.*.ellipsoid)")  # fmt: skip
    for name, f in adj.rpc_fits.items():
        worst = max(f.fit_max_px, f.check_max_px if np.isfinite(f.check_max_px) else 0.0)
        if worst > RPC_FIT_WARN_PX:
            out.append(f"the RPC fitted to {name}'s adjusted model reproduces it to {worst:.3g} px only "
                       f"(max over the fit and check grids; > {RPC_FIT_WARN_PX:g} px): tools reading "
                       f"rpc/{name}_RPC.TXT lose that much; {_rpc_fit_advice(f)}")  # fmt: skip
    return out


#: a check-grid error (between the fit nodes) above this factor × the fit-grid error (at them)
#: is the grid's (a finer --rpc-grid helps); below, the RPC's own limit for the model
RPC_GRID_HELPS = 2.0


def _rpc_fit_advice(f: Any) -> str:
    """What helps a coarse RPC fit, as measured by its fit and check grids (real models: WV1
    0.195 px at the nodes, 0.367 px between them, 0.349 px with a 31 x 11 grid; CTX 0.64 / 0.73,
    0.65 px; LRO NAC 7.2 / 28.6 px, 11 px with 31 x 11; before, a finer --rpc-grid was advised
    for every model)."""
    if not np.isfinite(f.check_max_px) or f.check_max_px > RPC_GRID_HELPS * f.fit_max_px:
        return "a finer --rpc-grid should help (it misses most between the grid's nodes), or use the rigorous model"  # fmt: skip
    return (
        f"that is the RPC's own limit for this model (it misses by {f.fit_max_px:.3g} px at the fit "
        "grid's nodes already): a finer --rpc-grid will not help much; use the rigorous model where "
        "it matters"
    )


def check_points_table(path: Path) -> None:
    """Refuse a ``--points`` file that is an ASP ``.gcp`` file or GeoJSON (a ``.geojson``, or a
    file whose text starts with ``{`` or ``[``): ``adjust satellite`` reads them, ``adjust
    pushbroom`` takes points.csv only, and said "unknown column '{'" (review 10)."""
    from blockgraph.errors import InvalidInputError
    from blockgraph.io.gcp_geojson import is_gcp_geojson

    what = None
    if path.suffix.lower() == ".gcp":
        what = "an ASP .gcp file"
    elif is_gcp_geojson(path):
        what = "a GeoJSON file"
    elif path.is_file():
        try:
            with path.open("rb") as f:
                head = f.read(256).decode("utf-8", errors="ignore").lstrip("\ufeff \t\r\n")
        except OSError:
            return  # (the reader says why it cannot be read)
        if head[:1] in ("{", "["):
            what = "JSON (a GeoJSON?)"
    if what is not None:
        raise InvalidInputError(
            f"--points {path} is {what}: adjust pushbroom takes a points.csv "
            "(id,role,lon_deg,lat_deg,h_m[,sigma_xy_m,sigma_h_m]) with the image marks in --observations "
            "obs.csv (image,point,col,row[,sigma_px]); GeoJSON and ASP .gcp input is for adjust satellite only"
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
        "pushbroom",
        help="rigorous pushbroom adjustment (attitude offsets/drifts, position bias) with GCPs and tie points",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--model", type=Path, nargs="+", required=True, metavar="FILE", help="physical model files, one per image (required)")  # fmt: skip
    p.add_argument("--points", type=Path, required=True, metavar="FILE", help="points.csv (required; an ASP .gcp file or a GeoJSON of GCP marks is for adjust satellite only)")  # fmt: skip
    p.add_argument(
        "--observations", type=Path, required=True, metavar="FILE", help="obs.csv (required)"
    )
    p.add_argument("--attitude-order", type=int, default=0, metavar="N", help="attitude polynomial degree, 0..8 (default: %(default)s, constant offsets)")  # fmt: skip
    p.add_argument("--position", action="store_true", help="also estimate an orbital along/across/radial position bias (m) (default: off)")  # fmt: skip
    p.add_argument("--position-prior-sigma", type=float, metavar="M", help="zero-mean prior sigma of the position bias (e.g. the ephemeris accuracy); needs --position (default: none, no prior)")  # fmt: skip
    p.add_argument("--look-scale", action="store_true", help="also estimate a look-angle (focal length) scale (ppm) (default: off)")  # fmt: skip
    p.add_argument("--look-scale-prior-sigma", type=float, metavar="PPM", help="zero-mean prior sigma of the look-angle scale; needs --look-scale (default: none, no prior)")  # fmt: skip
    p.add_argument("--attitude-prior-sigma", type=float, metavar="URAD", help="weak zero-mean prior on every attitude coefficient (default: none, no prior)")  # fmt: skip
    p.add_argument("--groups", type=Path, metavar="FILE", help="image,strip table: scenes sharing one correction (default: none, one correction per image)")  # fmt: skip
    add_robust_arguments(p)
    add_sigma_arguments(p)
    add_height_arguments(p, "points.csv")
    add_run_arguments(p)
    p.add_argument("--rpc-grid", type=int, nargs=2, default=(15, 7), metavar=("NXY", "NH"), help="RPC fit grid: nodes per image axis (3..101) and height layers (4..41), at least 60 nodes in all (default: 15 7)")  # fmt: skip
    p.add_argument(
        "--no-rpc",
        action="store_true",
        help="skip the RPC regeneration: no rpc/ (default: RPCs fitted and written)",
    )
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from blockgraph.analysis.pushbroom import (
        PushbroomOptions,
        adjust_pushbroom,
        write_pushbroom_outputs,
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
    from blockgraph.factors.robust import RobustLoss
    from blockgraph.graphs.pushbroom_block import PushbroomBlock
    from blockgraph.io.physical import read_physical_model
    from blockgraph.io.tables import read_strips_csv

    check_options(args)
    check_needed_options(args, (("--position-prior-sigma", "--position"), ("--look-scale-prior-sigma", "--look-scale")))  # fmt: skip
    check_rpc_grid(*args.rpc_grid)
    check_points_table(args.points)
    if not 0 <= args.attitude_order <= MAX_ATTITUDE_ORDER:
        raise InvalidInputError(
            f"--attitude-order must be in 0..{MAX_ATTITUDE_ORDER} (the degree of the attitude time "
            f"polynomials; 0: constant offsets), got {args.attitude_order}"
        )
    t0 = time.perf_counter()
    say, progress = progress_output(args.quiet)
    models = tuple(dataclasses.replace(read_physical_model(p), name=p.stem) for p in args.model)
    say(f"read {len(models)} physical models: {', '.join(m.name for m in models)}")
    points, obs = read_points_and_observations(args.points, args.observations, args.image_sigma)
    points = ellipsoidal_heights(points, args.geoid_undulation)
    say_promoted(points, args.gcps)
    groups = read_strips_csv(args.groups) if args.groups else None
    block = PushbroomBlock(models, points, obs, groups)
    options = PushbroomOptions(
        attitude_order=args.attitude_order, position=args.position, look_scale=args.look_scale,
        position_prior_sigma_m=args.position_prior_sigma, look_scale_prior_sigma_ppm=args.look_scale_prior_sigma,
        attitude_prior_sigma_urad=args.attitude_prior_sigma, robust=RobustLoss.parse(args.robust),
        tukey_threshold=args.tukey_threshold,
        gcp_sigma_xy_m=args.gcp_sigma_xy, gcp_sigma_h_m=args.gcp_sigma_h,
        max_iterations=args.max_iterations, gcp_ids=tuple(args.gcps) if args.gcps else None,
        rpc_fit=not args.no_rpc, rpc_n_xy=args.rpc_grid[0], rpc_n_h=args.rpc_grid[1],
    )  # fmt: skip
    say(f"block: {len(points)} points, {len(obs)} observations, parameters {', '.join(options.corrections.param_names)}")  # fmt: skip

    trace = CostTrace(progress)  # the costs of the last stage: how much they still fell
    adj = adjust_pushbroom(block, options, callback=trace)
    extra = _output_warnings(adj)
    adj = dataclasses.replace(adj, warnings=adj.warnings + extra)
    out = write_pushbroom_outputs(
        adj,
        args.out,
        plots=not args.no_plots,
        input_options=input_options(args),
    )
    s = adj.solution
    estimates = [
        f"{e.group}: " + ", ".join(f"{n} {v:.3f}±{sg:.3f}" for n, v, sg in zip(e.names, e.values, e.sigmas, strict=True))
        for e in s.estimates
    ]  # fmt: skip
    fit = f"; RPC fit max error {adj.rpc_fit_max_px:.2e} px" if adj.rpc_fits else ""
    print_summary(s, adj.checkpoints, adj.initial_checkpoints, adj.gcps, details=estimates,
                  outliers_note=fit, out=out, t0=t0, solve_s=adj.timing["solve_s"],
                  gcps_rejected=adj.rejected.ids, trace=trace)  # fmt: skip
    for w in extra:
        print(f"warning: {w}", file=sys.stderr)
    return 0

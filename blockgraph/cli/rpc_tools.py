"""``blockgraph rpc info|project|localise``: inspect and use one RPC file from the shell."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

FILE_HELP = (
    "the RPC file: GDAL _RPC.TXT, GeoEye/IKONOS _rpc.txt, DigitalGlobe .RPB or XML, Pleiades/SPOT "
    "DIMAP XML, OSSIM .geom, DFC JSON, or a GeoTIFF with RPC tags (needs the [raster] extra); the "
    "format is recognised from the content"
)

CONVENTIONS = """\
conventions: image coordinates (col, row) are pixels, 0-based, at the pixel centre: the centre of
the top-left pixel is (0, 0), its outer corner (-0.5, -0.5) (GDAL/rpcm; DIMAP v1/v2 files, whose
first pixel centre is (1, 1), are shifted by -1 when read). col grows to the right, row down. Ground
points are lon, lat in degrees and heights in metres above the WGS84 ellipsoid (not geoid/MSL).
"""

INFO_DESCRIPTION = """\
Print what an RPC file says about its model and check blockgraph's localisation on it.

  lon_deg, lat_deg, h_m  the RPC normalisation domain on the ground: offset ± scale of each axis
  col_px, row_px         the RPC normalisation domain in the image: offset ± scale (pixels). This
                         is what the file's offsets and scales describe, not the raster size: for
                         a full scene it is often -0.5 .. size - 0.5, but it need not be (a crop's
                         RPC may keep the box of the scene it was cut from); read the raster size
                         from the image itself
  valid_domain           where `rpc project` / `rpc localise` accept ground points: offset ± 1.5 ×
                         scale per axis (wider than the lines above)
  has_image_to_ground_rfm
                         whether the file also holds an image->ground RFM (used only as the start
                         of the localisation, never as the answer)
  localisation_round_trip_max_px
                         max |project(localise(col, row, h_off)) - (col, row)| (px) over the
                         points of a 25 x 25 grid on the col_px x row_px domain, at the height
                         offset, that localise: it tests
                         blockgraph's own Newton inversion of the forward (ground->image) RPC, not
                         the accuracy of a vendor's inverse RFM

--json prints the same keys as one JSON object.
exit status: 0; 2 when the file cannot be read (the reason on stderr) or localisation fails
everywhere on the grid.
"""

PROJECT_DESCRIPTION = """\
Project ground points (lon, lat, h) into the image with the RPC (ground -> image).

--lon, --lat and --h take one value or a list each; lists have equal length, a single value is
repeated (e.g. one height for every point).
output: CSV on stdout, header lon_deg,lat_deg,h_m,col,row,valid; col, row in pixels (0-based,
pixel centre); valid False (col, row nan) for a point outside the RPC's validity domain (offset
± 1.5 × scale) or at a vanishing denominator, with the reason on stderr.
exit status: 0 when every point is projected; 3 when some are not; 2 on an unreadable file or
lists of unequal length.
"""

LOCALISE_DESCRIPTION = """\
Localise image points (col, row) at given heights on the ground (image -> ground): Newton
iterations on the forward RPC (a vendor image->ground RFM in the file only starts them).

--col, --row and --h take one value or a list each; lists have equal length, a single value is
repeated (e.g. one height for every point).
output: CSV on stdout, header col,row,h_m,lon_deg,lat_deg,converged; lon, lat in degrees
(WGS84); converged False (lon, lat nan) when the inversion does not converge or its solution lies
outside the RPC's validity domain, with the reason on stderr.
exit status: 0 when every point is localised; 3 when some are not; 2 on an unreadable file or
lists of unequal length.
"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "rpc",
        help="inspect an RPC file, project ground points or localise image points",
        description="Work with one RPC00B model (any format blockgraph reads: GDAL _RPC.TXT, "
        "DG .RPB/XML, IKONOS _rpc.txt, DIMAP XML, OSSIM .geom, GeoTIFF tags, DFC JSON). "
        "Image coordinates are (col, row), 0-based pixel centre; heights are ellipsoidal (WGS84). "
        "project / localise print CSV on stdout and exit with status 3 when a point cannot be "
        "projected / localised (its row says valid/converged False, the reason goes to stderr).",
        epilog=CONVENTIONS
        + """
examples:
  blockgraph rpc info scene_RPC.TXT
  blockgraph rpc project scene_RPC.TXT --lon 13.40 13.41 --lat 52.50 52.51 --h 40
  blockgraph rpc localise scene_RPC.TXT --col 100 2000 --row 50 3000 --h 40
""",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rsub = p.add_subparsers(dest="rpc_command", metavar="ACTION", required=True)

    info = rsub.add_parser(
        "info",
        help="normalisation domain (offset ± scale), validity domain and a localisation round trip",
        description=INFO_DESCRIPTION,
        epilog=CONVENTIONS
        + """
examples:
  blockgraph rpc info scene_RPC.TXT
  blockgraph rpc info PHRDIMAP.XML --json
""",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    info.add_argument("file", type=Path, help=FILE_HELP)
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=_info)

    proj = rsub.add_parser(
        "project",
        help="ground (lon, lat, h) -> image (col, row)",
        description=PROJECT_DESCRIPTION,
        epilog=CONVENTIONS
        + """
examples:
  blockgraph rpc project scene_RPC.TXT --lon 13.4 --lat 52.5 --h 40
  blockgraph rpc project scene.RPB --lon 13.40 13.41 13.42 --lat 52.50 52.51 52.52 --h 40
""",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    proj.add_argument("file", type=Path, help=FILE_HELP)
    proj.add_argument("--lon", type=float, nargs="+", required=True, help="longitude(s), degrees")
    proj.add_argument("--lat", type=float, nargs="+", required=True, help="latitude(s), degrees")
    proj.add_argument(
        "--h", type=float, nargs="+", required=True, help="ellipsoidal height(s), metres"
    )
    proj.set_defaults(func=_project)

    loc = rsub.add_parser(
        "localise",
        help="image (col, row) at height h -> ground (lon, lat)",
        description=LOCALISE_DESCRIPTION,
        epilog=CONVENTIONS
        + """
examples:
  blockgraph rpc localise scene_RPC.TXT --col 8191.5 --row 3599.5 --h 40
  blockgraph rpc localise scene_RPC.TXT --col 0 16383 --row 0 7199 --h 40
""",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    loc.add_argument("file", type=Path, help=FILE_HELP)
    loc.add_argument(
        "--col",
        type=float,
        nargs="+",
        required=True,
        help="image column(s), pixels: 0-based, pixel centre (the top-left pixel's centre is 0)",
    )
    loc.add_argument(
        "--row",
        type=float,
        nargs="+",
        required=True,
        help="image row(s), pixels: 0-based, pixel centre, growing down",
    )
    loc.add_argument(
        "--h", type=float, nargs="+", required=True, help="ellipsoidal height(s), metres"
    )
    loc.set_defaults(func=_localise)


def _read(path: Path):
    from blockgraph.io import read_rpc

    return read_rpc(path)


def _info(args: argparse.Namespace) -> int:
    m = _read(args.file)
    e = m.extent()
    out = {
        "name": m.name,
        "lon_deg": [m.lon_off - abs(m.lon_scale), m.lon_off + abs(m.lon_scale)],
        "lat_deg": [m.lat_off - abs(m.lat_scale), m.lat_off + abs(m.lat_scale)],
        "h_m": [e.h_min_m, e.h_max_m],
        "col_px": [e.col_min, e.col_max],
        "row_px": [e.row_min, e.row_max],
        # where project / localise accept ground points (offset ± 1.5 × scale; the lines above
        # are the RPC's normalisation domain, offset ± scale)
        "valid_domain": {k: list(v) for k, v in m.ground_domain().items()},
        "has_image_to_ground_rfm": m.inverse is not None,
        "localisation_round_trip_max_px": m.check_localisation(),
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        for k, v in out.items():
            print(f"{TEXT_LABELS.get(k, k):44s} {v}")
    return 0


#: ``rpc info``'s text labels (the JSON keys are the plain names): the lon/lat/h and col/row
#: lines are the RPC's normalisation domain, offset ± scale (before, "col_px [-0.5, 16383.5]"
#: read as the raster size, and the help called it the image extent)
TEXT_LABELS = {
    "lon_deg": "lon_deg (normalisation, offset ± scale)",
    "lat_deg": "lat_deg (normalisation, offset ± scale)",
    "h_m": "h_m (normalisation, offset ± scale)",
    "col_px": "col_px (normalisation, not the raster size)",
    "row_px": "row_px (normalisation, not the raster size)",
    "valid_domain": "valid_domain (offset ± 1.5 × scale)",
    "localisation_round_trip_max_px": "localisation_round_trip_max_px (Newton)",
}


def _broadcast(*lists: list[float]) -> list[np.ndarray]:
    from blockgraph.errors import InvalidInputError

    n = max(len(v) for v in lists)
    if any(len(v) not in (1, n) for v in lists):
        raise InvalidInputError(
            f"coordinate lists must have equal length (or 1), got {[len(v) for v in lists]}"
        )
    return [np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in lists]


def _project(args: argparse.Namespace) -> int:
    m = _read(args.file)
    lon, lat, h = _broadcast(args.lon, args.lat, args.h)
    p = m.project(lon, lat, h)
    print("lon_deg,lat_deg,h_m,col,row,valid")
    for a, b, c, col, row, ok in zip(lon, lat, h, p.col, p.row, p.valid, strict=True):
        print(f"{float(a)!r},{float(b)!r},{float(c)!r},{float(col)!r},{float(row)!r},{bool(ok)}")
    bad = np.flatnonzero(~p.valid)
    if bad.size:  # why (before: nan,nan,False and exit 3, nothing more)
        x, y, z = m.normalise_ground(lon, lat, h)
        lim = m.domain_limit
        for q in bad[:10].tolist():
            why = [f"{what} {v:.6g} (valid {c0 - lim * abs(sc):.6g}..{c0 + lim * abs(sc):.6g}{unit})"
                   for what, v, n, c0, sc, unit in (("lon", lon[q], x[q], m.lon_off, m.lon_scale, " deg"),
                                                    ("lat", lat[q], y[q], m.lat_off, m.lat_scale, " deg"),
                                                    ("h", h[q], z[q], m.h_off, m.h_scale, " m"))
                   if not abs(n) <= lim]  # fmt: skip
            reason = (f"outside the RPC's validity domain (offset ± {lim:g} × scale): " + ", ".join(why)
                      if why else "a vanishing RPC denominator")  # fmt: skip
            print(f"point {q + 1}: not projected: {reason}", file=sys.stderr)
    return 0 if p.valid.all() else 3


def _localise(args: argparse.Namespace) -> int:
    m = _read(args.file)
    col, row, h = _broadcast(args.col, args.row, args.h)
    lon, lat, ok = m.localise(col, row, h)
    print("col,row,h_m,lon_deg,lat_deg,converged")
    for a, b, c, x, y, k in zip(col, row, h, lon, lat, ok, strict=True):
        print(f"{float(a)!r},{float(b)!r},{float(c)!r},{float(x)!r},{float(y)!r},{bool(k)}")
    for q in np.flatnonzero(~np.asarray(ok))[:10].tolist():
        print(f"point {q + 1}: not localised: the inversion did not converge (image position or height outside "
              f"the RPC's domain? image {m.box_text()}, heights {m.ground_domain()['h_m'][0]:.6g}..{m.ground_domain()['h_m'][1]:.6g} m "
              f"(the validity domain, offset ± {m.domain_limit:g} × scale))",
              file=sys.stderr)  # fmt: skip
    return 0 if ok.all() else 3

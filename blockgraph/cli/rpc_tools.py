"""``blockgraph rpc info|project|localise``: inspect and use one RPC file from the shell."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass


def register(sub: Any) -> None:
    p = sub.add_parser(
        "rpc",
        help="inspect an RPC file, project ground points or localise image points",
        description="Work with one RPC00B model (any format blockgraph reads: GDAL _RPC.TXT, "
        "DG .RPB/XML, IKONOS _rpc.txt, DIMAP XML, OSSIM .geom, GeoTIFF tags, DFC JSON). "
        "Image coordinates are (col, row), 0-based pixel centre; heights are ellipsoidal (WGS84). "
        "project / localise print CSV on stdout and exit with status 3 when a point cannot be "
        "projected / localised (its row says valid/converged False, the reason goes to stderr).",
    )
    rsub = p.add_subparsers(dest="rpc_command", metavar="ACTION", required=True)

    info = rsub.add_parser("info", help="domain, image extent and localisation consistency")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=_info)

    proj = rsub.add_parser("project", help="ground (lon, lat, h) -> image (col, row)")
    proj.add_argument("file", type=Path)
    proj.add_argument("--lon", type=float, nargs="+", required=True, help="longitude(s), degrees")
    proj.add_argument("--lat", type=float, nargs="+", required=True, help="latitude(s), degrees")
    proj.add_argument(
        "--h", type=float, nargs="+", required=True, help="ellipsoidal height(s), metres"
    )
    proj.set_defaults(func=_project)

    loc = rsub.add_parser("localise", help="image (col, row) at height h -> ground (lon, lat)")
    loc.add_argument("file", type=Path)
    loc.add_argument("--col", type=float, nargs="+", required=True)
    loc.add_argument("--row", type=float, nargs="+", required=True)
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
        # are the vendor's box, offset ± scale)
        "valid_domain": {k: list(v) for k, v in m.ground_domain().items()},
        "has_image_to_ground_rfm": m.inverse is not None,
        "localisation_round_trip_max_px": m.check_localisation(),
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        for k, v in out.items():
            print(f"{k:34s} {v}")
    return 0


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

"""GPS positions of images from a CSV file.

Header ``image,x,y,z`` with optional ``sigma_h_m,sigma_v_m`` (any column order; other columns
are refused, naming them, and so are rows with more fields than the header: a decimal comma?).
``image`` is the image file name as in the COLMAP / OpenSfM model; coordinates are in the CRS
given by the caller (``--gps-crs``, default ``EPSG:4979``: x = lon_deg, y = lat_deg,
z = ellipsoidal height). Empty sigma cells mean "use the default".

The file is UTF-8 (a leading byte-order mark is accepted). In a geographic CRS, x must be a
longitude in [-180, 180] and y a latitude in [-90, 90]; in any CRS but a geocentric one, z must be
a height in [-12 km, +100 km]; in a projected CRS with an area of use, x and y must be plausible
in it (:func:`blockgraph.io.odm_gcp.implausible_map_coordinates`). A file without rows is refused.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError
from blockgraph.frames.crs import GEODETIC_3D, parse_crs
from blockgraph.frames.map_crs import is_geographic
from blockgraph.io.tables import (
    check_geographic,
    check_height,
    number_error,
    parse_number,
    table_rows,
)

__all__ = ["GpsTable", "read_gps_csv", "write_gps_csv"]

F64 = NDArray[np.float64]
REQUIRED = ("image", "x", "y", "z")
OPTIONAL = ("sigma_h_m", "sigma_v_m")


@dataclass(frozen=True)
class GpsTable:
    """``images (N,)``, ``xyz_map (N, 3)`` in ``crs``, ``sigma_h_m, sigma_v_m (N,)`` (NaN = default)."""

    images: tuple[str, ...]
    xyz_map: F64
    sigma_h_m: F64
    sigma_v_m: F64
    crs: str = GEODETIC_3D


def _gps_header(header: list[str]) -> str | None:
    """The refusal of a header that is blockgraph's own ``cameras.csv`` (adjusted centres and
    orientations), or None."""
    if {"omega_deg", "phi_deg", "kappa_deg"} <= set(header):
        return (
            "this is the cameras.csv that blockgraph adjust frame writes (adjusted centres and omega, "
            "phi, kappa, in its output CRS), not a GPS file: to use its centres as GPS positions, keep "
            f"the columns image,x,y,z (with {','.join(OPTIONAL)} for their sigmas) and give its CRS "
            "as --gps-crs"
        )
    return None


def read_gps_csv(path: str | Path, crs: str = GEODETIC_3D) -> GpsTable:
    """Read a GPS CSV; bad rows raise :class:`FileFormatError` with line and column.

    The table rules of :func:`blockgraph.io.tables.table_rows` hold: the header holds the
    required columns; other columns (a flight log's yaw, time, ...) are ignored with a warning,
    but a near miss of a known one is refused (before: a misspelt ``sigma_h`` was ignored and the
    defaults used); a row with more non-empty fields than the header is refused (before: a
    decimal comma in z, ``47.369,499,323``, read z = 499), a trailing comma read."""
    p = Path(path)
    geographic = is_geographic(crs)  # an unknown CRS is refused before the file is read
    has_height = not parse_crs(crs).is_geocentric
    images: list[str] = []
    first: dict[str, int] = {}
    rows: list[list[float]] = []
    lines: list[int] = []
    for n, rec in table_rows(p, REQUIRED, OPTIONAL, "GPS file", _gps_header, ignore_unknown=True):
        name = rec["image"]
        if not name:
            raise FileFormatError("empty image name", path=p, line=n, field="image")
        if name in first:
            raise FileFormatError(
                f"duplicate image {name!r} (first on line {first[name]})",
                path=p, line=n, field="image",
            )  # fmt: skip
        first[name] = n
        vals = []
        for col in ("x", "y", "z") + OPTIONAL:
            cell = rec.get(col, "")
            if not cell and col in OPTIONAL:
                vals.append(np.nan)
                continue
            try:
                v = parse_number(cell)
            except ValueError as exc:
                raise FileFormatError(number_error(cell, exc), path=p, line=n, field=col) from None
            if not np.isfinite(v) or (col in OPTIONAL and v <= 0):
                raise FileFormatError(
                    f"{'sigma must be positive' if col in OPTIONAL else 'value must be finite'}, got {cell!r}",
                    path=p,
                    line=n,
                    field=col,
                )
            vals.append(v)
        if geographic:
            check_geographic(vals[0], vals[1], path=p, line=n, fields=("x", "y"),
                             hint=f"{crs} takes x = lon, y = lat in degrees")  # fmt: skip
        if has_height:
            check_height(vals[2], path=p, line=n, field="z")
        images.append(name)
        rows.append(vals)
        lines.append(n)
    if not images:
        raise FileFormatError("no GPS rows (only the header)", path=p)
    a = np.array(rows, float).reshape(-1, 5)
    from blockgraph.io.odm_gcp import implausible_map_coordinates

    bad = implausible_map_coordinates(a[:, 0], a[:, 1], crs)
    if bad is not None:  # (lon/lat read as UTM: GPS positions near the false origin)
        q, why = bad
        raise FileFormatError(
            f"x {a[q, 0]:.10g}, y {a[q, 1]:.10g} are not plausible in {crs}, the CRS the file is "
            f"read in (--gps-crs): {why}", path=p, line=lines[q], field="x",
        )  # fmt: skip
    return GpsTable(tuple(images), a[:, :3], a[:, 3], a[:, 4], crs)


def write_gps_csv(table: GpsTable, path: str | Path) -> None:
    """Write ``table`` with the sigma columns (empty cells for NaN)."""
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(REQUIRED + OPTIONAL)
        for name, xyz, sh, sv in zip(
            table.images, table.xyz_map, table.sigma_h_m, table.sigma_v_m, strict=True
        ):
            w.writerow(
                [name]
                + [repr(float(v)) for v in xyz]
                + ["" if np.isnan(s) else repr(float(s)) for s in (sh, sv)]
            )

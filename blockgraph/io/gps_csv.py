"""GPS positions of images from a CSV file.

Header ``image,x,y,z`` with optional ``sigma_h_m,sigma_v_m`` (any column order; extra columns
are ignored). ``image`` is the image file name as in the COLMAP / OpenSfM model; coordinates are
in the CRS given by the caller (``--gps-crs``, default ``EPSG:4979``: x = lon_deg, y = lat_deg,
z = ellipsoidal height). Empty sigma cells mean "use the default".

The file is UTF-8 (a leading byte-order mark is accepted). In a geographic CRS, x must be a
longitude in [-180, 180] and y a latitude in [-90, 90]; in any CRS but a geocentric one, z must be
a height in [-12 km, +100 km]; in a projected CRS with an area of use, x and y must be plausible
in it (:func:`blockgraph.io.odm_gcp.implausible_map_coordinates`). A file without rows is refused.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, closest_key_hint
from blockgraph.frames.crs import GEODETIC_3D, parse_crs
from blockgraph.frames.map_crs import is_geographic
from blockgraph.io.tables import check_geographic, check_height, read_text_file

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


def read_gps_csv(path: str | Path, crs: str = GEODETIC_3D) -> GpsTable:
    """Read a GPS CSV; bad rows raise :class:`FileFormatError` with line and column."""
    p = Path(path)
    geographic = is_geographic(crs)  # an unknown CRS is refused before the file is read
    has_height = not parse_crs(crs).is_geocentric
    text = read_text_file(p, "GPS file")
    with io.StringIO(text, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise FileFormatError(
                "empty GPS file (expected header image,x,y,z)", path=p, line=1
            ) from None
        for col in REQUIRED:
            if col not in header:
                near = next((h for h in header if closest_key_hint(h, [col])), "")
                raise FileFormatError(
                    f"missing column {col!r}{f' (found {near!r})' if near else ''}; header must contain {list(REQUIRED)}",
                    path=p,
                    line=1,
                    field=col,
                )
        idx = {h: header.index(h) for h in REQUIRED + OPTIONAL if h in header}
        images: list[str] = []
        rows: list[list[float]] = []
        lines: list[int] = []
        for n, rec in enumerate(reader, start=2):
            if not rec or all(not c.strip() for c in rec):
                continue
            if len(rec) < len(header):
                raise FileFormatError(
                    f"expected {len(header)} fields, got {len(rec)}", path=p, line=n
                )
            name = rec[idx["image"]].strip()
            if not name:
                raise FileFormatError("empty image name", path=p, line=n, field="image")
            if name in images:
                raise FileFormatError(f"duplicate image {name!r}", path=p, line=n, field="image")
            vals = []
            for col in ("x", "y", "z") + OPTIONAL:
                if col not in idx:
                    vals.append(np.nan)
                    continue
                cell = rec[idx[col]].strip()
                if not cell and col in OPTIONAL:
                    vals.append(np.nan)
                    continue
                try:
                    v = float(cell)
                except ValueError:
                    raise FileFormatError(
                        f"expected a number, got {cell!r}", path=p, line=n, field=col
                    ) from None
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

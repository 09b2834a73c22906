"""Readers and writers of the observation tables of an adjustment.

``points.csv``
    header ``id,role,lon_deg,lat_deg,h_m`` with optional ``sigma_xy_m,sigma_h_m``; ``role`` is
    ``gcp``, ``check`` or ``tie``; heights ellipsoidal (WGS84); tie rows may leave the
    coordinates empty. Sigmas left empty take the adjustment's defaults.
``obs.csv``
    header ``image,point,col,row`` with optional ``sigma_px``; ``image`` is the image's name (the
    RPC file stem); col/row in the internal convention (0-based, pixel centre).
``strips.csv``
    header ``image,strip``: which images form one (virtual) strip.
ASP ``.gcp``
    one GCP per line: ``id lat lon height sigma_x sigma_y sigma_z`` then, per image,
    ``image col row sigma_col sigma_row`` (whitespace or commas; ``#`` comments). Latitude comes
    first in this format; pixels are 0-based with the pixel centre at integer values. The image is
    named by its file stem.

Files are UTF-8 (a leading byte-order mark is accepted; other encodings are refused with the
byte and its offset). Longitudes must lie in [-180, 360] (east-positive; planetary data such as
ISIS's give 0..360), latitudes in [-90, 90], heights in [-12 km, +100 km] (the Earth, Mars and the
Moon alike); values beyond 1000 are taken for projected metres (UTM) and refused as such (convert
them to WGS84 degrees). Every problem — a missing file or a folder included — is a
:class:`~blockgraph.errors.FileFormatError` with the file, the 1-based line and the column name.
"""

from __future__ import annotations

import csv
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from blockgraph.errors import FileFormatError, InvalidInputError, closest_key_hint
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole, sigma_problem

logger = logging.getLogger(__name__)

__all__ = [
    "read_points_csv",
    "read_observations_csv",
    "observations_without_sigma",
    "observation_lines_without_sigma",
    "read_strips_csv",
    "read_asp_gcp",
    "write_points_csv",
    "write_observations_csv",
    "image_name_from_path",
    "table_rows",
    "parse_number",
    "number_error",
    "other_separator_hint",
    "atomic_write_text",
]

POINT_COLUMNS = ("id", "role", "lon_deg", "lat_deg", "h_m")
POINT_OPTIONAL = ("sigma_xy_m", "sigma_h_m")
OBS_COLUMNS = ("image", "point", "col", "row")
OBS_OPTIONAL = ("sigma_px",)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()
#: the mode of every file blockgraph writes: what ``open()`` would give (``mkstemp`` creates 0600)
FILE_MODE = 0o666 & ~_UMASK


def image_name_from_path(path: str | Path) -> str:
    """The image name of a model file: its stem without ``_RPC``/``_rpc`` (``foo_RPC.TXT`` → ``foo``).

    Folders are dropped with ``/`` and ``\\`` alike: a file name written on Windows
    (``C:\\data\\qb2_basic1b.tif``, in a GeoJSON or an ASP .gcp) names image ``qb2_basic1b`` on
    any system (before: ``C:\\data\\qb2_basic1b`` off Windows)."""
    stem = str(path).replace("\\", "/").rstrip("/").rsplit("/", 1)[-1]
    for suffix in (".gz",):
        stem = stem.removesuffix(suffix)
    stem = stem.rsplit(".", 1)[0] if "." in stem else stem
    for tail in ("_RPC", "_rpc", "_Rpc"):
        if stem.endswith(tail) and len(stem) > len(tail):
            return stem[: -len(tail)]
    return stem


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, FILE_MODE)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_BOM = b"\xef\xbb\xbf"
#: plausible heights of points near a body's surface (GCPs, GPS of cameras), metres: below the
#: deepest ocean trench with margin (Mars's Hellas basin is -8 km), above any aircraft; outside is
#: a unit or CRS mistake
H_MIN_M, H_MAX_M = -12_000.0, 100_000.0


def read_text_file(path: str | Path, what: str = "file") -> str:
    """The text of a UTF-8 file, a leading byte-order mark dropped.

    A missing file, a folder, an unreadable file or bytes that are not UTF-8 raise
    :class:`FileFormatError` naming the file (and, for bad bytes, the line and byte offset);
    ``what`` names the file's role in the message (``"GPS file"``).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise FileFormatError(f"{what} not found", path=p) from None
    except IsADirectoryError:
        raise FileFormatError(f"is a folder, not a file (expected a {what})", path=p) from None
    except OSError as exc:
        if p.is_dir():  # Windows reports a folder as PermissionError
            raise FileFormatError(f"is a folder, not a file (expected a {what})", path=p) from None
        raise FileFormatError(f"cannot read {what}: {exc.strerror or exc}", path=p) from None
    skip = len(_BOM) if data.startswith(_BOM) else 0
    try:
        return data[skip:].decode("utf-8")
    except UnicodeDecodeError as exc:
        at = skip + exc.start
        raise FileFormatError(
            f"not UTF-8 text (byte 0x{data[at]:02x} at offset {at}): save the file as UTF-8 "
            "(e.g. `iconv -f latin1 -t utf-8`)",
            path=p, line=data.count(b"\n", 0, at) + 1,
        ) from None  # fmt: skip


def parse_number(text: str, kind: type = float) -> float:
    """``float(text)`` (or ``int``) of a number as a file holds one: Python's own extension, the
    underscore digit separator, is refused (``1_1047.835`` is no number: ``float`` read it as
    11047.835). Raises :class:`ValueError` with the reason; callers add the file, line and field
    (:func:`number_error`)."""
    if "_" in text:
        raise ValueError("an underscore is no part of a number (a digit separator or a typo?)")
    return kind(text)


def number_error(text: str, exc: ValueError, kind: str = "a number") -> str:
    """The message for ``text`` that :func:`parse_number` refused with ``exc``."""
    why = str(exc) if "underscore" in str(exc) else ""
    return f"expected {kind}, got {text!r}" + (f": {why}" if why else "")


#: characters that separate the fields of a file that is not comma-separated
_OTHER_SEPARATORS = {";": "semicolons", "\t": "tabs"}


def other_separator_hint(header_line: str) -> str | None:
    """The refusal of a header line that separates its fields by semicolons or tabs (a spreadsheet
    export), not commas, or None (before: "unknown column 'id;role;lon_deg;...'")."""
    for sep, name in _OTHER_SEPARATORS.items():
        if sep in header_line and header_line.count(sep) >= header_line.count(","):
            why = (
                "a spreadsheet's export in a locale with decimal commas? Then its numbers may have "
                "decimal commas too, 47,369 for 47.369"
                if sep == ";"
                else "a tab-separated export?"
            )
            return (
                f"comma-separated values expected; this file uses {sep!r} ({name}) between its fields "
                f"({why}): export it as CSV with commas between fields and points in numbers"
            )
    return None


#: the widest longitudes accepted where planetary blocks come from (points.csv, ASP .gcp): east
#: longitudes in -180..180 or 0..360 (ISIS, Mars/Moon products); geodetic -> ECEF is periodic
LON_MAX_PLANETARY_DEG = 360.0


#: a longitude or latitude beyond this (degrees) is no angle at all: projected metres (UTM
#: eastings are 166 000..834 000, northings 0..10 000 000)
PROJECTED_MIN = 1000.0


def projected_hint(table: str) -> str:
    """The advice for a ``table`` (e.g. ``"points.csv"``) whose coordinates look projected."""
    return (
        f"{table} needs WGS84 longitude and latitude in degrees: convert projected coordinates first, "
        "e.g. with pyproj, Transformer.from_crs('EPSG:32631', 'EPSG:4326', always_xy=True) (lon, lat "
        "out), or PROJ's cs2cs EPSG:32631 EPSG:4326 (lat, lon out), with your CRS's code for EPSG:32631"
    )


def check_geographic(
    lon_deg: float,
    lat_deg: float,
    *,
    path: Path,
    line: int | None,
    fields: tuple[str, str],
    hint: str,
    lon_max_deg: float = 180.0,
    projected: str | None = None,
) -> None:
    """Refuse a longitude outside [-180, ``lon_max_deg``] or a latitude outside [-90, 90]
    (``fields``: the two column names; ``hint`` ends the message, e.g. ``"x = lon, y = lat?"``).
    ``lon_max_deg`` is 180 for Earth-only inputs (UAV GPS, ODM lists), or
    :data:`LON_MAX_PLANETARY_DEG` for tables that may hold 0..360 east longitudes.
    ``projected``: the advice when a value is beyond :data:`PROJECTED_MIN` (projected metres, e.g.
    UTM, not degrees; :func:`projected_hint`), instead of ``hint`` (before: "latitude 4850073.971
    outside [-90, 90] (lon before lat?)" for a UTM points.csv)."""
    if projected is not None and max(abs(lon_deg), abs(lat_deg)) > PROJECTED_MIN:
        bad = 1 if not -90.0 <= lat_deg <= 90.0 else 0
        raise FileFormatError(
            f"longitude {float(lon_deg)} and latitude {float(lat_deg)} are not degrees: they look like "
            f"projected coordinates in metres (e.g. UTM easting, northing); {projected}",
            path=path, line=line, field=fields[bad],
        )  # fmt: skip
    if not -90.0 <= lat_deg <= 90.0:
        raise FileFormatError(
            f"latitude {float(lat_deg)} outside [-90, 90] ({hint})",
            path=path,
            line=line,
            field=fields[1],
        )
    if not -180.0 <= lon_deg <= lon_max_deg:
        raise FileFormatError(
            f"longitude {float(lon_deg)} outside [-180, {lon_max_deg:g}] ({hint})",
            path=path, line=line, field=fields[0],
        )  # fmt: skip


def check_height(h_m: float, *, path: Path, line: int | None, field: str) -> None:
    """Refuse a height outside [:data:`H_MIN_M`, :data:`H_MAX_M`], implausible for a point at or
    above a planet's surface (the Earth, Mars, the Moon)."""
    if not H_MIN_M <= h_m <= H_MAX_M:
        raise FileFormatError(
            f"height {float(h_m)} m is implausible for a point near a planet's surface (expected within "
            f"[{H_MIN_M / 1000:g} km, +{H_MAX_M / 1000:g} km]; feet, ECEF or a wrong CRS?)",
            path=path, line=line, field=field,
        )  # fmt: skip


def table_rows(
    path: Path,
    required: tuple[str, ...],
    optional: tuple[str, ...],
    what: str,
    check_header: Callable[[list[str]], str | None] | None = None,
    *,
    ignore_unknown: bool = False,
) -> Iterator[tuple[int, dict[str, str]]]:
    """The rows of the comma-separated table ``path`` (``what``: its role, for messages) as
    ``(line, {column: stripped cell})``, blank rows and rows starting with ``#`` skipped.

    The header must hold the ``required`` columns, and no others than ``optional`` ones, each
    once (unknown ones are refused naming them and the known ones, with a did-you-mean); empty
    names after the last column (a trailing comma) are allowed when their cells are empty.
    ``check_header(header)`` may refuse a header first (its message). With ``ignore_unknown``
    (tables exported with other columns, e.g. a flight log's yaw and time) unknown columns are
    logged and ignored, except a near miss of a known name (``sigma_h`` for ``sigma_h_m``),
    which is refused with its did-you-mean. A row with more non-empty fields than the header is
    refused: more fields are said to be a decimal comma or an unquoted comma in a name (before:
    read without them, in the GPS table: z 47.369,499 read as 499); empty cells after the last
    column (a trailing comma) are read."""
    lines = read_text_file(path, what).splitlines()
    reader = csv.reader(lines)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise FileFormatError(
            f"empty file; expected a header {','.join(required)}", path=path, line=1
        ) from None
    refusal = other_separator_hint(lines[0])
    if refusal is None and check_header is not None:
        refusal = check_header(header)
    if refusal:
        raise FileFormatError(refusal, path=path, line=1)
    n_named = len(header)
    while n_named and not header[n_named - 1]:
        n_named -= 1  # (a trailing comma: unnamed columns, whose cells must be empty)
    named = header[:n_named]
    allowed = required + optional
    unknown = [h for h in named if h not in allowed]
    for name in required:
        if name not in named:
            near = [u for u in unknown if closest_key_hint(u, [name])]
            raise FileFormatError(
                f"missing column {name!r}{f' (found {near[0]!r})' if near else ''}; header is {named}"
                + (f", whose {_quoted(unknown)} {'is' if len(unknown) == 1 else 'are'} unknown: expected "
                   f"{list(allowed)}" if unknown else ""),
                path=path, line=1, field=name,
            )  # fmt: skip
    if unknown and ignore_unknown:
        near = [u for u in unknown if u and _near_known(u, allowed)]
        if not near and all(unknown):
            logger.warning("%s: %s: columns %s ignored (known: %s)", path, what, _quoted(unknown), list(allowed))  # fmt: skip
            unknown = []
        else:
            unknown = near or unknown
    if unknown:
        name = unknown[0]
        raise FileFormatError(
            f"unknown column{'s' if len(unknown) > 1 else ''} {_quoted(unknown)}; expected "
            f"{list(required)}, optional {list(optional)}{closest_key_hint(name, allowed)}"
            + ("" if name else " (an empty column name)"),
            path=path, line=1, field=name,
        )  # fmt: skip
    dups = {h for h in named if named.count(h) > 1}
    if dups:
        raise FileFormatError(f"duplicated column(s) {sorted(dups)}", path=path, line=1)
    for lineno, values in enumerate(reader, start=2):
        if not values or all(not v.strip() for v in values) or values[0].lstrip().startswith("#"):
            continue
        if len(values) > n_named and any(v.strip() for v in values[n_named:]):
            raise FileFormatError(
                f"expected {n_named} values, got {len(values)}: more fields than the header "
                f"({','.join(named)}); a decimal comma (47,369 for 47.369: write a point) or a comma "
                "inside a value (quote it: \"a,b\")?",
                path=path, line=lineno,
            )  # fmt: skip
        if len(values) < n_named:
            raise FileFormatError(
                f"expected {n_named} values, got {len(values)} (header {','.join(named)})",
                path=path, line=lineno,
            )  # fmt: skip
        yield lineno, {h: v.strip() for h, v in zip(named, values, strict=False)}


def _near_known(name: str, known: tuple[str, ...]) -> bool:
    """Whether ``name`` looks like a misspelling of a known column (``sigma_h`` for ``sigma_h_m``,
    ``Z`` for ``z``), not another column (``time`` is not ``image``, ``yaw_deg`` not ``y``): equal
    ignoring case, a known name cut short (3 characters or more), or a close spelling (difflib
    ratio ≥ 0.8)."""
    import difflib

    a = name.lower()
    for k in known:
        b = k.lower()
        if a == b or (len(a) >= 3 and b.startswith(a)):  # (a truncated name: sigma_h)
            return True
        if difflib.SequenceMatcher(None, a, b).ratio() >= 0.8:
            return True
    return False


def _quoted(names: list[str]) -> str:
    return ", ".join(map(repr, names))


def _number(row: dict[str, str], name: str, path: Path, line: int, *, allow_empty: bool) -> float:
    text = row.get(name, "")
    if text == "":
        if allow_empty:
            return float("nan")
        raise FileFormatError("value is empty; expected a number", path=path, line=line, field=name)
    try:
        value = parse_number(text)
    except ValueError as exc:
        raise FileFormatError(number_error(text, exc), path=path, line=line, field=name) from None
    if not np.isfinite(value):
        raise FileFormatError(
            f"expected a finite number, got {text!r}", path=path, line=line, field=name
        )
    return value


def _not_output(header: list[str]) -> str | None:
    if "sigma_x_m" in header and "sigma_y_m" in header:
        return (
            "this is the points.csv that blockgraph adjust writes (columns sigma_x_m, sigma_y_m, "
            "sigma_h_m: posterior sigmas of adjusted positions; its gcp rows hold adjusted, not "
            "surveyed, coordinates and its check rows intersections), not an input table: give the "
            "points.csv the block was adjusted from. To use adjusted positions as control, keep "
            "id,role,lon_deg,lat_deg,h_m and give the survey's sigmas as sigma_xy_m,sigma_h_m"
        )
    return None


#: header names of projected coordinates (a points.csv exported from a GIS in UTM)
_PROJECTED_COLUMNS = ("easting", "northing", "east", "north", "e_m", "n_m", "x_m", "y_m", "x", "y")


def _points_header(header: list[str]) -> str | None:
    """:func:`_not_output`, then a header naming projected coordinates (easting, northing)."""
    refusal = _not_output(header)
    if refusal or "lon_deg" in header:
        return refusal
    named = [h for h in header if h.lower() in _PROJECTED_COLUMNS]
    if named:
        return (
            f"columns {named} look like projected coordinates (expected id,role,lon_deg,lat_deg,h_m); "
            + projected_hint("points.csv")
        )
    return None


def read_points_csv(path: str | Path) -> GroundPoints:
    """Read ``points.csv`` (see the module docstring) into :class:`GroundPoints`.

    Longitudes must lie in [-180, 360] (0..360 east longitudes of planetary data too),
    latitudes in [-90, 90] and heights in [:data:`H_MIN_M`, :data:`H_MAX_M`] (points near a
    planet's surface). The ``points.csv``
    that ``blockgraph adjust`` writes (``sigma_x_m, sigma_y_m, sigma_h_m``: posterior sigmas; gcp
    rows adjusted and check rows intersected, not surveyed) is refused with a message saying so:
    re-using it would take estimates for surveys and compare check points with themselves.
    """
    path = Path(path)
    ids: list[str] = []
    roles: list[PointRole] = []
    vals: list[list[float]] = []
    seen: dict[str, int] = {}
    for line, row in table_rows(
        path, POINT_COLUMNS, POINT_OPTIONAL, "points table", _points_header
    ):
        pid = row["id"]
        if not pid:
            raise FileFormatError("empty point id", path=path, line=line, field="id")
        if pid in seen:
            raise FileFormatError(
                f"duplicate point id {pid!r} (first on line {seen[pid]})",
                path=path,
                line=line,
                field="id",
            )
        seen[pid] = line
        try:
            role = PointRole.parse(row["role"])
        except InvalidInputError as exc:
            raise FileFormatError(str(exc), path=path, line=line, field="role") from None
        coords = [
            _number(row, c, path, line, allow_empty=role is PointRole.TIE)
            for c in ("lon_deg", "lat_deg", "h_m")
        ]
        n_given = sum(np.isfinite(c) for c in coords)
        if n_given not in (0, 3):
            missing = [
                c
                for c, v in zip(("lon_deg", "lat_deg", "h_m"), coords, strict=True)
                if not np.isfinite(v)
            ]
            raise FileFormatError(
                "coordinates must be all given or all empty", path=path, line=line, field=missing[0]
            )
        if n_given:
            check_geographic(coords[0], coords[1], path=path, line=line,
                             fields=("lon_deg", "lat_deg"), hint="lon before lat?",
                             lon_max_deg=LON_MAX_PLANETARY_DEG, projected=projected_hint("points.csv"))  # fmt: skip
            check_height(coords[2], path=path, line=line, field="h_m")
        sig = [_number(row, c, path, line, allow_empty=True) for c in POINT_OPTIONAL]
        for c, s in zip(POINT_OPTIONAL, sig, strict=True):
            # the bound GroundPoints holds every sigma to (MIN_SIGMA_M), checked per row for the
            # file and line (before: "point 'g2': sigma_xy_m must be at least ...", no file)
            why = sigma_problem(s, "m") if np.isfinite(s) else None  # (NaN: not given)
            if why is not None:
                raise FileFormatError(f"point {pid!r}: {c} {why}", path=path, line=line, field=c)
        ids.append(pid)
        roles.append(role)
        vals.append(coords + sig)
    if not ids:
        raise FileFormatError("no points", path=path)
    a = np.array(vals, dtype=float)
    return GroundPoints(tuple(ids), tuple(roles), a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def observations_without_sigma(path: str | Path) -> int:
    """How many rows of ``obs.csv`` give no ``sigma_px`` (the column missing or empty): the rows
    a reader's default sigma applies to (malformed files are left to
    :func:`read_observations_csv` to name)."""
    return len(observation_lines_without_sigma(path))


def observation_lines_without_sigma(path: str | Path) -> frozenset[int]:
    """The 1-based lines of the rows of ``obs.csv`` that give no ``sigma_px`` (the column
    missing or empty), as :attr:`ImageObservations.lines` of :func:`read_observations_csv` holds
    them: the rows whose sigma is the reader's default, not the user's (malformed files are left
    to :func:`read_observations_csv` to name)."""
    return frozenset(line for line, row in table_rows(Path(path), OBS_COLUMNS, OBS_OPTIONAL, "observations table") if not (row.get("sigma_px") or "").strip())  # fmt: skip


def read_observations_csv(path: str | Path, *, default_sigma_px: float = 1.0) -> ImageObservations:
    """Read ``obs.csv`` (see the module docstring); rows without ``sigma_px`` get ``default_sigma_px``."""
    path = Path(path)
    images: list[str] = []
    points: list[str] = []
    vals: list[tuple[float, float, float]] = []
    lines: list[int] = []
    seen: dict[tuple[str, str], int] = {}
    for line, row in table_rows(path, OBS_COLUMNS, OBS_OPTIONAL, "observations table"):
        for name in ("image", "point"):
            if not row[name]:
                raise FileFormatError(f"empty {name} name", path=path, line=line, field=name)
        key = (row["image"], row["point"])
        if key in seen:
            raise FileFormatError(
                f"duplicate observation of point {key[1]!r} in image {key[0]!r} (first on line {seen[key]})",
                path=path, line=line,
            )  # fmt: skip
        seen[key] = line
        col = _number(row, "col", path, line, allow_empty=False)
        rw = _number(row, "row", path, line, allow_empty=False)
        sigma = _number(row, "sigma_px", path, line, allow_empty=True)
        if not np.isfinite(sigma):
            sigma = default_sigma_px
        elif sigma <= 0:
            raise FileFormatError(
                f"sigma must be positive, got {sigma}", path=path, line=line, field="sigma_px"
            )
        images.append(row["image"])
        points.append(row["point"])
        vals.append((col, rw, sigma))
        lines.append(line)
    if not images:
        raise FileFormatError("no observations", path=path)
    a = np.array(vals, dtype=float)
    return ImageObservations(tuple(images), tuple(points), a[:, 0], a[:, 1], a[:, 2], str(path), tuple(lines))  # fmt: skip


class SourcedTable(dict[str, str]):
    """A ``{key: value}`` table read from a file that remembers where each key came from, so that
    a later check (e.g. an image the block does not hold) names the file and line."""

    path: Path | None = None
    lines: dict[str, int]

    def where(self, key: str) -> str:
        line = getattr(self, "lines", {}).get(key)
        return (
            f"{self.path}, line {line}"
            if self.path is not None and line
            else str(self.path or "table")
        )


def read_strips_csv(path: str | Path) -> dict[str, str]:
    """Read ``strips.csv``: returns ``{image: strip}`` (a :class:`SourcedTable`: each image's line)."""
    path = Path(path)
    out = SourcedTable()
    out.path, out.lines = path, {}
    for line, row in table_rows(path, ("image", "strip"), (), "strips table"):
        out.lines[row["image"]] = line
        if not row["image"] or not row["strip"]:
            raise FileFormatError("empty image or strip name", path=path, line=line)
        if row["image"] in out:
            raise FileFormatError(
                f"image {row['image']!r} listed twice", path=path, line=line, field="image"
            )
        out[row["image"]] = row["strip"]
    if not out:
        raise FileFormatError("no rows", path=path)
    return out


def read_asp_gcp(path: str | Path) -> tuple[GroundPoints, ImageObservations]:
    """Read an ASP-style ``.gcp`` file (see the module docstring): GCPs and their image observations."""
    path = Path(path)
    text = read_text_file(path, "ASP .gcp file")
    ids: list[str] = []
    coords: list[tuple[float, float, float, float, float]] = []
    o_img: list[str] = []
    o_pt: list[str] = []
    o_val: list[tuple[float, float, float]] = []
    o_line: list[int] = []
    fields = ("id", "lat_deg", "lon_deg", "h_m", "sigma_x_m", "sigma_y_m", "sigma_z_m")
    for line, raw in enumerate(text.splitlines(), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s or s.upper().startswith(("WKT", "PROJCS", "GEOGCS", "GEOGCRS")):
            continue
        tok = s.replace(",", " ").split()
        if len(tok) < 7 or (len(tok) - 7) % 5 != 0:
            raise FileFormatError(
                f"expected 7 values (id lat lon height sigma_x sigma_y sigma_z) plus 5 per image "
                f"(image col row sigma_col sigma_row), got {len(tok)}",
                path=path, line=line,
            )  # fmt: skip
        nums = []
        for name, t in zip(fields[1:], tok[1:7], strict=True):
            try:
                v = parse_number(t)
            except ValueError as exc:
                raise FileFormatError(
                    number_error(t, exc), path=path, line=line, field=name
                ) from None
            if not np.isfinite(v):
                raise FileFormatError(
                    f"expected a finite number, got {t!r}", path=path, line=line, field=name
                )
            nums.append(v)
        lat, lon, h, sx, sy, sz = nums
        check_geographic(lon, lat, path=path, line=line, fields=("lon_deg", "lat_deg"),
                         hint="ASP files put latitude first", lon_max_deg=LON_MAX_PLANETARY_DEG,
                         projected=projected_hint("an ASP .gcp file"))  # fmt: skip
        check_height(h, path=path, line=line, field="h_m")
        if min(sx, sy, sz) <= 0:
            raise FileFormatError("sigmas must be positive", path=path, line=line, field="sigma")
        pid = tok[0]
        if pid in ids:
            raise FileFormatError(f"duplicate GCP id {pid!r}", path=path, line=line, field="id")
        ids.append(pid)
        coords.append((lon, lat, h, float(np.hypot(sx, sy) / np.sqrt(2.0)), sz))
        for b in range(7, len(tok), 5):
            img = image_name_from_path(tok[b])
            try:
                c, r, sc, sr = (parse_number(t) for t in tok[b + 1 : b + 5])
            except ValueError as exc:
                why = str(exc) if "underscore" in str(exc) else ""
                raise FileFormatError(
                    f"image block {tok[b : b + 5]} has a non-numeric value{f' ({why})' if why else ''}",
                    path=path, line=line,
                ) from None  # fmt: skip
            if not (np.isfinite([c, r, sc, sr]).all() and sc > 0 and sr > 0):
                raise FileFormatError(
                    f"image block {tok[b : b + 5]}: values must be finite, sigmas positive",
                    path=path,
                    line=line,
                )
            o_img.append(img)
            o_pt.append(pid)
            o_val.append((c, r, float(np.sqrt(sc * sr))))
            o_line.append(line)
    if not ids:
        raise FileFormatError("no GCPs", path=path)
    a = np.array(coords, dtype=float)
    pts = GroundPoints(
        tuple(ids), tuple(PointRole.GCP for _ in ids), a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4]
    )
    ov = np.array(o_val, dtype=float).reshape(-1, 3)
    # each mark names its file and line in messages (before: none, and warnings said "obs.csv")
    obs = ImageObservations(tuple(o_img), tuple(o_pt), ov[:, 0], ov[:, 1], ov[:, 2], str(path), tuple(o_line))  # fmt: skip
    return pts, obs


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def write_points_csv(path: str | Path, points: GroundPoints) -> None:
    """Write ``points.csv`` with full double precision (atomically)."""
    lines = [",".join(POINT_COLUMNS + POINT_OPTIONAL)]
    for j, pid in enumerate(points.ids):
        vals = (
            points.lon_deg[j],
            points.lat_deg[j],
            points.h_m[j],
            points.sigma_xy_m[j],
            points.sigma_h_m[j],
        )
        lines.append(",".join([pid, points.roles[j].value] + [_fmt(v) for v in vals]))
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_observations_csv(path: str | Path, obs: ImageObservations) -> None:
    """Write ``obs.csv`` with full double precision (atomically)."""
    lines = [",".join(OBS_COLUMNS + OBS_OPTIONAL)]
    for k in range(len(obs)):
        lines.append(
            f"{obs.image[k]},{obs.point[k]},{_fmt(obs.col[k])},{_fmt(obs.row[k])},{_fmt(obs.sigma_px[k])}"
        )
    atomic_write_text(path, "\n".join(lines) + "\n")

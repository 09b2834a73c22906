"""OpenDroneMap ``gcp_list.txt``: ground control (and check) points with image observations.

Format (ODM): the first non-empty line is the projection — a PROJ string
(``+proj=utm +zone=11 +datum=WGS84 ...``), an ``EPSG:<code>`` or ODM's ``WGS84 UTM <zone><N|S>``.
Then one observation per line, whitespace- or tab-separated::

    geo_x geo_y geo_z px py image_name [gcp_name] [key=value ...]

``px, py`` are (column, row) pixels with the first pixel centre at (0, 0) — the internal
convention, as OpenSfM reads them (no conversion). Lines starting with ``#`` are comments.
Rows without a name are named from their coordinates; rows sharing a name must share
coordinates.

blockgraph extension (ignored by ODM, which skips extra columns): ``key=value`` tokens after
the image name (and name) —

* ``sigma_h_m=<float>`` / ``sigma_v_m=<float>``: per-point horizontal / vertical prior sigma (m);
* ``role=check``: the point is a check point (never used in the solve); ``role=gcp`` is the default.

A point's keys hold for the point, not the line: lines of one point that give other sigmas or
roles are refused, naming both lines, and so is ``role=check`` on some of its lines only (the
others say gcp); a sigma given on one of its lines only applies to the point.

Heights are in the CRS's vertical datum: ellipsoidal for a horizontal-only CRS, geoid for a
compound one (see :mod:`blockgraph.frames.map_crs`).

The file is UTF-8 (a leading byte-order mark is accepted). In a geographic CRS (``EPSG:4326``)
geo_x must be a longitude in [-180, 180] and geo_y a latitude in [-90, 90]; geo_z must be a
height in [-12 km, +100 km] (unless the CRS is geocentric). In a projected CRS with an area of
use, the coordinates must be plausible in it (:func:`implausible_map_coordinates`: not lon/lat
degrees, not far beyond the area). A list without GCP rows is refused.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import BlockgraphError, FileFormatError, closest_key_hint
from blockgraph.frames.crs import parse_crs, transformer
from blockgraph.frames.map_crs import geodetic_from_map, horizontal_crs, is_geographic
from blockgraph.graphs.frame_assembly import ControlPoints
from blockgraph.graphs.observations import PointRole
from blockgraph.io.tables import (
    check_geographic,
    check_height,
    number_error,
    parse_number,
    read_text_file,
)

__all__ = [
    "GcpList",
    "read_odm_gcp_list",
    "write_odm_gcp_list",
    "odm_projection_to_crs",
    "crs_refusal_reason",
    "implausible_map_coordinates",
]

F64 = NDArray[np.float64]
_KEYS = ("sigma_h_m", "sigma_v_m", "role")
_ODM_UTM = re.compile(r"^\s*WGS84\s+UTM\s+(\d{1,2})\s*([NS])\s*$", re.IGNORECASE)


def crs_refusal_reason(message: str) -> str:
    """PROJ's reason in the message of a CRS string :func:`~blockgraph.frames.crs.parse_crs`
    refused, in a few words and without PROJ's internals (``Internal Proj Error: proj_create:
    crs not found: EPSG:99999`` -> ``EPSG:99999 is not in PROJ's database``)."""
    m = re.search(r"proj_create: (.*?)\)?\s*$", message)
    why = m.group(1) if m else message.rsplit(": ", 1)[-1]
    why = re.sub(
        r"^Error \d+ \(.*?\): ", "", why
    )  # "Error 1027 (Invalid value ...): Unknown projection"
    if why.startswith("crs not found"):
        code = why.partition(": ")[2]
        return f"{code or 'it'} is not in PROJ's database"
    if why.startswith("several objects matching this name: "):
        return f"an ambiguous name ({why.partition(': ')[2]})"
    if why == "unrecognized format / unknown name":
        return "neither an EPSG code, a PROJ string nor WKT"
    return why


def odm_projection_to_crs(text: str) -> str:
    """ODM's projection line → a CRS string pyproj accepts (raises on unknown text)."""
    s = text.strip()
    m = _ODM_UTM.match(s)
    if m:
        zone, hemi = int(m.group(1)), m.group(2).upper()
        return f"EPSG:{(32600 if hemi == 'N' else 32700) + zone}"
    parse_crs(s)  # raises InvalidInputError with pyproj's reason
    return s


@dataclass(frozen=True)
class GcpList:
    """Points ``(P,)``: ``names``, ``roles``, ``xyz_map (P, 3)`` in ``crs``, ``sigma_h_m,
    sigma_v_m (P,)`` (NaN = use the defaults). Observations ``(M,)``: ``obs_point`` (index into
    names), ``obs_image`` (image file names), ``obs_uv_px (M, 2)`` internal convention;
    ``obs_line (M,)``: the line of ``path`` each mark is on (None: not read from lines);
    ``obs_field (M,)``: where in ``path`` each mark is when it has no lines (a JSON path such as
    ``points[3].observations[1]``), or None."""

    crs: str
    names: tuple[str, ...]
    roles: tuple[PointRole, ...]
    xyz_map: F64
    sigma_h_m: F64
    sigma_v_m: F64
    obs_point: NDArray[np.int64]
    obs_image: tuple[str, ...]
    obs_uv_px: F64
    path: Path | None = None
    obs_line: tuple[int, ...] | None = None
    obs_field: tuple[str, ...] | None = None

    def with_checks(self, check_names: set[str] | frozenset[str]) -> GcpList:
        """A copy where the named points are check points (unknown names raise)."""
        unknown = sorted(set(check_names) - set(self.names))
        if unknown:
            raise BlockgraphError(
                f"check point names not in {self.path or 'the GCP list'}: {unknown}{closest_key_hint(unknown[0], self.names)}"
            )
        roles = tuple(
            PointRole.CHECK if n in check_names else r
            for n, r in zip(self.names, self.roles, strict=True)
        )
        return replace(self, roles=roles)

    def to_control(self, geoid_undulation_m: float | None = None) -> ControlPoints:
        """Geodetic control (EPSG:4979, ellipsoidal heights) for the block assembly; geoid heights
        of a compound CRS need PROJ's grid or an explicit ``geoid_undulation_m``."""
        llh = (
            geodetic_from_map(self.xyz_map, self.crs, geoid_undulation_m)
            if len(self.names)
            else np.zeros((0, 3))
        )
        return ControlPoints(
            self.names,
            self.roles,
            llh,
            self.sigma_h_m,
            self.sigma_v_m,
            self.obs_point,
            self.obs_image,
            self.obs_uv_px,
            self._obs_where(),
            None if self.path is None else (str(self.path),) * len(self.obs_image),
        )

    def _obs_where(self) -> tuple[str, ...] | None:
        """``path, line n`` of each mark (``path`` alone without lines), for messages."""
        if self.path is None:
            return None
        if self.obs_field is not None and len(self.obs_field) == len(self.obs_image):
            return tuple(f"{self.path}, {f}" for f in self.obs_field)
        if self.obs_line is None or len(self.obs_line) != len(self.obs_image):
            return (str(self.path),) * len(self.obs_image)
        return tuple(f"{self.path}, line {n}" for n in self.obs_line)

    def as_checks(self) -> GcpList:
        """All points as check points (for a ``--checks`` file)."""
        return self.with_checks(frozenset(self.names))


def _float(path: Path, n: int, field: str, text: str) -> float:
    try:
        v = parse_number(text)
    except ValueError as exc:
        raise FileFormatError(number_error(text, exc), path=path, line=n, field=field) from None
    if not np.isfinite(v):
        raise FileFormatError(f"value must be finite, got {text!r}", path=path, line=n, field=field)
    return v


def _check_point_keys(path: Path, n: int, name: str, extra: dict[str, str], role: PointRole, sh: float, sv: float, first: dict[tuple[str, str], tuple[int, str]]) -> None:  # fmt: skip
    """The role and sigmas line ``n`` gives point ``name`` against the earlier lines' (``first``:
    ``(name, key) -> (line, value)`` of the first line giving each, updated here): a sigma given
    otherwise than on an earlier line, a role other than an earlier line's, or a role on some
    lines only (the others mean the default, gcp) is refused naming both lines — as differing
    coordinates are (before: the last line given won, silently). A sigma left out on a line keeps
    the one given on another."""
    values = {"role": role.value if "role" in extra else "", "sigma_h_m": sh, "sigma_v_m": sv}
    for key, value in values.items():
        if key != "role" and np.isnan(value):
            continue
        text = value if isinstance(value, str) else repr(float(value))
        line0, text0 = first.setdefault((name, key), (n, text))
        if text0 == text or (key == "role" and (text0 or "gcp") == (text or "gcp")):
            continue  # (no role= is role=gcp)
        if key != "role":
            how = f"a point has one {key}: give the same on every line that gives one (or on one line only)"  # fmt: skip
        elif text and text0:
            how = "a point has one role: give the same on every line that marks it"
        else:
            how = f"a point has one role: give role={text or text0} on every line that marks it, or on none"  # fmt: skip
        raise FileFormatError(
            f"point {name!r} has {_key_said(key, text)} here but {_key_said(key, text0)} on line {line0}: {how}",
            path=path, line=n, field=key,
        )  # fmt: skip


def _key_said(key: str, text: str) -> str:
    if key != "role":
        return f"{key}={float(text):g}"
    return f"role={text}" if text else "no role= (role gcp, the default)"


#: coordinates beyond their projected CRS's area of use by more than its size on that axis (and
#: this, m) are no coordinates of it
IMPLAUSIBLE_MARGIN_M = 50_000.0


def implausible_map_coordinates(x: F64, y: F64, crs: str) -> tuple[int, str] | None:
    """``(row, why)`` for coordinates ``x, y (N,)`` that cannot be in the projected ``crs`` (the
    first such row and what they look like), judged against its area of use: all of them
    longitude / latitude degrees inside that area (UTM 11N eastings of -119.9 and northings of
    34.4), or a row beyond the area's projected box by more than its size on that axis (and
    :data:`IMPLAUSIBLE_MARGIN_M`): x and y swapped, another datum's or zone's numbers, a typo.
    None when they are plausible or the CRS cannot be judged (not projected, no area of use)."""
    h = horizontal_crs(crs)
    c = parse_crs(h)
    if not c.is_projected or not len(x):
        return None
    area = c.area_of_use
    if area is None and c.to_epsg() is not None:  # a PROJ string PROJ identifies (+proj=utm ...)
        area = parse_crs(f"EPSG:{c.to_epsg()}").area_of_use
    if area is None or area.west > area.east:  # (none, or across the antimeridian)
        return None
    w, s, e, n = area.bounds
    unit = c.axis_info[0].unit_name if c.axis_info else "metre"
    try:
        x0, y0, x1, y1 = transformer("EPSG:4326", h).transform_bounds(w, s, e, n, densify_pts=21)
    except Exception:  # noqa: BLE001 (PROJ cannot bound it: not judged)
        return None
    where = (
        f"{c.name}, area of use lon {w:g}..{e:g}, lat {s:g}..{n:g}: x {x0:.0f}..{x1:.0f}, "
        f"y {y0:.0f}..{y1:.0f} {unit}s"
    )
    mx, my = np.median(x), np.median(y)
    degrees = bool(np.all(np.abs(x) <= 180.0) and np.all(np.abs(y) <= 90.0))
    if degrees and w - 1.0 <= mx <= e + 1.0 and s - 1.0 <= my <= n + 1.0:
        return 0, (
            f"they look like longitude / latitude degrees, not {unit}s of the CRS ({where}); "
            "lon/lat need a geographic CRS (EPSG:4326), or give their projected coordinates"
        )
    to_m = c.axis_info[0].unit_conversion_factor if c.axis_info else 1.0
    slack = IMPLAUSIBLE_MARGIN_M / (to_m or 1.0)
    dx, dy = max(x1 - x0, slack), max(y1 - y0, slack)
    far = (x < x0 - dx) | (x > x1 + dx) | (y < y0 - dy) | (y > y1 + dy)
    if far.any():
        return int(np.argmax(far)), (
            f"they lie far outside the CRS's area of use ({where}): x and y swapped, numbers of "
            "another CRS (zone, datum) or a mistyped coordinate"
        )
    return None


def _looks_like_a_row(line: str) -> bool:
    """``x y z px py image ...``: five numbers, then a name."""
    tok = line.split()
    if len(tok) < 6:
        return False
    try:
        [float(t) for t in tok[:5]]
    except ValueError:
        return False
    return True


def read_odm_gcp_list(path: str | Path) -> GcpList:
    """Read an ODM ``gcp_list.txt`` (with the optional blockgraph key=value extension)."""
    p = Path(path)
    raw = read_text_file(p, "GCP list").splitlines()
    lines = [
        (n, s.strip())
        for n, s in enumerate(raw, start=1)
        if s.strip() and not s.strip().startswith("#")
    ]
    if not lines:
        raise FileFormatError("empty GCP list (expected a projection line)", path=p, line=1)
    n0, header = lines[0]
    try:
        crs = odm_projection_to_crs(header)
    except BlockgraphError as exc:
        if header.startswith(("{", "[")) or "," in header:
            # another format given where an ODM list is expected (before: PROJ's "unrecognised
            # projection '{'" for an OpenSfM JSON or a CSV); asked only once PROJ refused it (a
            # +towgs84=... or URN projection line has commas)
            what = (
                "a JSON file (OpenSfM ground_control_points.json?)"
                if header[0] in "{["
                else "a CSV file"
            )
            raise FileFormatError(
                f"not an ODM gcp_list.txt but {what}: a gcp_list starts with its projection line (e.g. "
                "'EPSG:32632' or '+proj=utm +zone=32 +datum=WGS84'), then 'x y z px py image [name]' lines",
                path=p, line=n0,
            ) from None  # fmt: skip
        if _looks_like_a_row(header):  # (before: the row three times and PROJ's internals)
            raise FileFormatError(
                f"the first line must be the CRS (e.g. 'EPSG:32611' or a PROJ string such as '+proj=utm "
                f"+zone=11 +datum=WGS84'), then the 'x y z px py image [name]' lines; this one is a data "
                f"row: {header!r}", path=p, line=n0, field="projection",
            ) from None  # fmt: skip
        raise FileFormatError(
            f"unrecognised projection {header!r}: {crs_refusal_reason(str(exc))} (expected e.g. "
            "'EPSG:32611', '+proj=utm +zone=11 +datum=WGS84' or 'WGS84 UTM 11N')",
            path=p, line=n0, field="projection",
        ) from None  # fmt: skip
    geographic = is_geographic(crs)
    has_height = not parse_crs(crs).is_geocentric
    if len(lines) == 1:
        raise FileFormatError(
            f"no GCP rows: only the projection line {header!r}; expected "
            "'geo_x geo_y geo_z px py image [name]' lines after it",
            path=p, line=n0,
        )  # fmt: skip
    names: list[str] = []
    index: dict[str, int] = {}
    xyz: list[list[float]] = []
    sig_h: list[float] = []
    sig_v: list[float] = []
    roles: list[PointRole] = []
    obs_point: list[int] = []
    obs_image: list[str] = []
    obs_uv: list[list[float]] = []
    obs_line: list[int] = []
    seen_obs: set[tuple[str, str]] = set()
    first_given: dict[tuple[str, str], tuple[int, str]] = {}
    for n, s in lines[1:]:
        tok = s.split()
        if len(tok) < 6:
            raise FileFormatError(
                f"expected 'geo_x geo_y geo_z px py image [name]', got {len(tok)} fields",
                path=p,
                line=n,
            )
        x, y, z = (
            _float(p, n, f, t) for f, t in zip(("geo_x", "geo_y", "geo_z"), tok[:3], strict=True)
        )
        if geographic:
            check_geographic(x, y, path=p, line=n, fields=("geo_x", "geo_y"),
                             hint=f"the projection line says {header!r}: x = lon, y = lat in degrees")  # fmt: skip
        if has_height:
            check_height(z, path=p, line=n, field="geo_z")
        u, v = _float(p, n, "px", tok[3]), _float(p, n, "py", tok[4])
        image = tok[5]
        rest = tok[6:]
        name = None
        if rest and "=" not in rest[0]:
            name, rest = rest[0], rest[1:]
        extra: dict[str, str] = {}
        for t in rest:
            if "=" not in t:
                continue  # ODM tolerates extra columns
            k, val = t.split("=", 1)
            if k not in _KEYS:
                raise FileFormatError(
                    f"unknown key {k!r}; expected one of {list(_KEYS)}{closest_key_hint(k, _KEYS)}",
                    path=p,
                    line=n,
                    field=k,
                )
            extra[k] = val
        sh = _float(p, n, "sigma_h_m", extra["sigma_h_m"]) if "sigma_h_m" in extra else np.nan
        sv = _float(p, n, "sigma_v_m", extra["sigma_v_m"]) if "sigma_v_m" in extra else np.nan
        for f, sigma in (("sigma_h_m", sh), ("sigma_v_m", sv)):
            if not (np.isnan(sigma) or sigma > 0):
                raise FileFormatError(
                    f"sigma must be positive, got {sigma}", path=p, line=n, field=f
                )
        role = PointRole.GCP
        if "role" in extra:
            try:
                role = PointRole.parse(extra["role"])
            except BlockgraphError as exc:
                raise FileFormatError(str(exc), path=p, line=n, field="role") from None
            if role is PointRole.TIE:
                raise FileFormatError("role must be gcp or check", path=p, line=n, field="role")
        if name is None:
            name = f"gcp@{x:.3f},{y:.3f},{z:.3f}"
        if name in index:
            j = index[name]
            diff = np.abs(np.array(xyz[j]) - [x, y, z])
            if diff.max() > 1e-6:
                q = int(np.argmax(diff > 1e-6))  # the first coordinate that differs
                raise FileFormatError(
                    f"point {name!r} has coordinates ({x:.3f}, {y:.3f}, {z:.3f}) here but "
                    f"({xyz[j][0]:.3f}, {xyz[j][1]:.3f}, {xyz[j][2]:.3f}) on an earlier line: a "
                    "GCP has one position on every line that marks it",
                    path=p,
                    line=n,
                    field=("geo_x", "geo_y", "geo_z")[q],
                )
            if not np.isnan(sh):
                sig_h[j] = sh
            if not np.isnan(sv):
                sig_v[j] = sv
            if "role" in extra:
                roles[j] = role
            _check_point_keys(p, n, name, extra, role, sh, sv, first_given)
        else:
            index[name] = len(names)
            names.append(name)
            xyz.append([x, y, z])
            sig_h.append(sh)
            sig_v.append(sv)
            roles.append(role)
            _check_point_keys(p, n, name, extra, role, sh, sv, first_given)
        if (name, image) in seen_obs:
            raise FileFormatError(
                f"point {name!r} observed twice in image {image!r}", path=p, line=n, field="image"
            )
        seen_obs.add((name, image))
        obs_point.append(index[name])
        obs_image.append(image)
        obs_uv.append([u, v])
        obs_line.append(n)
    xyz_a = np.array(xyz, float).reshape(-1, 3)
    bad = implausible_map_coordinates(xyz_a[:, 0], xyz_a[:, 1], crs)
    if bad is not None:  # (before: datum warnings and "its marks were rejected")
        q, why = bad
        n = obs_line[obs_point.index(q)]
        raise FileFormatError(
            f"x {xyz_a[q, 0]:.10g}, y {xyz_a[q, 1]:.10g} are not plausible in the CRS of line {n0} "
            f"({header!r}): {why}", path=p, line=n, field="geo_x",
        )  # fmt: skip
    return GcpList(
        crs,
        tuple(names),
        tuple(roles),
        np.array(xyz, float).reshape(-1, 3),
        np.array(sig_h),
        np.array(sig_v),
        np.array(obs_point, np.int64),
        tuple(obs_image),
        np.array(obs_uv, float).reshape(-1, 2),
        p,
        tuple(obs_line),
    )


def write_odm_gcp_list(gcps: GcpList, path: str | Path) -> None:
    """Write ``gcps`` in ODM format, with the key=value extension where sigmas/roles are set."""
    out = [gcps.crs]
    for m in range(len(gcps.obs_image)):
        j = int(gcps.obs_point[m])
        x, y, z = gcps.xyz_map[j]
        u, v = gcps.obs_uv_px[m]
        row = [
            repr(float(x)),
            repr(float(y)),
            repr(float(z)),
            repr(float(u)),
            repr(float(v)),
            gcps.obs_image[m],
            gcps.names[j],
        ]
        if np.isfinite(gcps.sigma_h_m[j]):
            row.append(f"sigma_h_m={float(gcps.sigma_h_m[j])!r}")
        if np.isfinite(gcps.sigma_v_m[j]):
            row.append(f"sigma_v_m={float(gcps.sigma_v_m[j])!r}")
        if gcps.roles[j] is PointRole.CHECK:
            row.append("role=check")
        out.append("\t".join(row))
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")

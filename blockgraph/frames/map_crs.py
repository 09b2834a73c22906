"""Map CRS ↔ local ENU, with explicit vertical datums (ellipsoidal vs geoid heights).

A block's graph lives in a :class:`~blockgraph.frames.geodesy.LocalFrame` (ENU, metres);
inputs and outputs are in any CRS pyproj knows: geodetic 3D (``EPSG:4979``, the default), UTM
(``EPSG:32633``), TWD97 / TM2 (``EPSG:3826``), ECEF (``EPSG:4978``), or compound CRSs with a
vertical datum (``EPSG:32633+5773`` = UTM + EGM96 heights).

Height rules (docs/conventions.md): a horizontal-only CRS carries **ellipsoidal** heights; a
compound CRS carries **geoid** heights. Converting geoid heights needs a geoid grid
(e.g. ``us_nga_egm96_15.tif``). pyproj silently falls back to a "ballpark" transformation that
leaves heights unchanged when the grid is missing (the offline default); this module detects
that and raises :class:`~blockgraph.errors.InvalidInputError` naming the missing grid — unless
the caller gives an explicit constant geoid undulation ``geoid_undulation_m`` (h = H + N).
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.crs import GEODETIC_3D, parse_crs, transform_points
from blockgraph.frames.geodesy import LocalFrame

__all__ = [
    "has_geoid_heights",
    "horizontal_crs",
    "geodetic_from_map",
    "map_from_geodetic",
    "enu_from_map",
    "map_from_enu",
    "map_axes_from_enu_rotation",
    "is_geographic",
]

F64 = NDArray[np.float64]


def has_geoid_heights(crs: str) -> bool:
    """True when ``crs`` is compound with a vertical (geoid / orthometric) component."""
    c = parse_crs(crs)
    return bool(c.is_compound and any(s.is_vertical for s in c.sub_crs_list))


def is_geographic(crs: str) -> bool:
    """True for a geographic (lon/lat degrees) CRS, 2D or 3D."""
    return bool(parse_crs(horizontal_crs(crs)).is_geographic)


def horizontal_crs(crs: str) -> str:
    """The horizontal part of a compound CRS (as WKT), or ``crs`` itself."""
    c = parse_crs(crs)
    if not c.is_compound:
        return crs
    return next(s for s in c.sub_crs_list if not s.is_vertical).to_wkt()


@lru_cache(maxsize=32)
def _offline_group(src: str, dst: str) -> Any:
    """PROJ's transformations src → dst (a ``TransformerGroup``, most accurate first), their grids
    judged from PROJ's local data only: with network access enabled (srtm4, which rpcm imports,
    switches it on globally) a remote grid counts as "available" and an offline transform then
    silently returns inf."""
    from pyproj import network
    from pyproj.transformer import TransformerGroup

    was_enabled = network.is_network_enabled()
    try:
        if was_enabled:
            network.set_network_enabled(active=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pyproj warns about the missing grid; we raise instead
            return TransformerGroup(parse_crs(src), parse_crs(dst), always_xy=True)
    finally:
        if was_enabled:
            network.set_network_enabled(active=True)


def _missing_grids(src: str, dst: str) -> tuple[str, ...]:
    """Grid names the best transformation src → dst needs but PROJ cannot find (empty if fine):
    every candidate operation's, sorted."""
    group = _offline_group(src, dst)
    if group.best_available:
        return ()
    names = []
    for op in group.unavailable_operations:
        names += [g.short_name for g in op.grids if not g.available]
    return tuple(sorted(set(names))) or ("(unknown grid)",)


def best_missing_grids(src: str, dst: str) -> tuple[str, ...]:
    """The grids the most accurate transformation src → dst needs and PROJ does not have offline
    (the first unavailable operation's; empty when the best is available) — for a message that
    names what to install (every candidate's would be 21 grids for EPSG:32611+5703)."""
    group = _offline_group(src, dst)
    if group.best_available:
        return ()
    for op in group.unavailable_operations:
        names = tuple(g.short_name for g in op.grids if not g.available)
        if names:
            return names
    return _missing_grids(src, dst)[:1]


def _require_grids(src: str, dst: str) -> None:
    missing = _missing_grids(src, dst)
    if missing:
        raise InvalidInputError(
            f"transforming {src} to {dst} needs the geoid grid(s) {list(missing)}, which PROJ cannot find "
            "offline; without them heights would silently stay uncorrected. Install the grid into PROJ's "
            "data directory (e.g. `projsync --file <name>`, or set PROJ_DATA), or pass an explicit geoid "
            "undulation (h_ellipsoidal = H_geoid + N)"
        )


def geodetic_from_map(
    points_map: ArrayLike, crs: str, geoid_undulation_m: float | None = None
) -> F64:
    """``lonlath (N, 3)`` (EPSG:4979, ellipsoidal heights) of ``points_map (N, 3)`` in ``crs``."""
    p = np.asarray(points_map, dtype=float).reshape(-1, 3)
    if has_geoid_heights(crs) and geoid_undulation_m is not None:
        out = transform_points(horizontal_crs(crs), GEODETIC_3D, p)
        out[:, 2] = p[:, 2] + float(geoid_undulation_m)
        return out
    _require_grids(crs, GEODETIC_3D)
    return transform_points(crs, GEODETIC_3D, p)


def map_from_geodetic(lonlath: ArrayLike, crs: str, geoid_undulation_m: float | None = None) -> F64:
    """Inverse of :func:`geodetic_from_map`."""
    p = np.asarray(lonlath, dtype=float).reshape(-1, 3)
    if has_geoid_heights(crs) and geoid_undulation_m is not None:
        out = transform_points(GEODETIC_3D, horizontal_crs(crs), p)
        out[:, 2] = p[:, 2] - float(geoid_undulation_m)
        return out
    _require_grids(GEODETIC_3D, crs)
    return transform_points(GEODETIC_3D, crs, p)


def enu_from_map(
    points_map: ArrayLike, crs: str, frame: LocalFrame, geoid_undulation_m: float | None = None
) -> F64:
    """``points_enu (N, 3)`` in ``frame`` of ``points_map (N, 3)`` given in ``crs``."""
    g = geodetic_from_map(points_map, crs, geoid_undulation_m)
    return frame.enu_from_geodetic(g[:, 0], g[:, 1], g[:, 2])


def map_from_enu(
    points_enu: ArrayLike, crs: str, frame: LocalFrame, geoid_undulation_m: float | None = None
) -> F64:
    """``points_map (N, 3)`` in ``crs`` of ``points_enu (N, 3)`` in ``frame``."""
    lon, lat, h = frame.geodetic_from_enu(np.asarray(points_enu, dtype=float).reshape(-1, 3))
    return map_from_geodetic(np.column_stack([lon, lat, h]), crs, geoid_undulation_m)


def map_axes_from_enu_rotation(
    at_enu: ArrayLike,
    crs: str,
    frame: LocalFrame,
    geoid_undulation_m: float | None = None,
    step_m: float = 1.0,
) -> F64:
    """The rotation ``(3, 3)`` closest to d(map)/d(enu) at ``at_enu (3,)`` (grid convergence, and
    for projected CRSs a near-identity; the scale factor is removed). Use it to express camera
    orientations in a map CRS: ``world_from_cam_map = R @ world_from_cam_enu``. For a geographic
    CRS (degrees) angles refer to the block's ENU axes: the identity is returned."""
    if is_geographic(crs):
        return np.eye(3)
    c = np.asarray(at_enu, dtype=float).reshape(3)
    pts = np.vstack([c, c + step_m * np.eye(3), c - step_m * np.eye(3)])
    m = map_from_enu(pts, crs, frame, geoid_undulation_m)
    jac = ((m[1:4] - m[4:7]) / (2 * step_m)).T  # column a = d(map)/d(enu_a)
    u, _, vt = np.linalg.svd(jac)
    r = u @ vt
    if np.linalg.det(r) < 0:
        raise InvalidInputError(
            f"CRS {crs!r} has a left-handed axis order; cannot express camera rotations in it"
        )
    return r

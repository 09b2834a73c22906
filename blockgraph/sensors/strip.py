"""Virtual strips: the known shifts that put adjacent scenes of one strip into one image frame.

Adjacent standard scenes cut from one pushbroom strip are, up to a shift, windows of the same
image: scene ``i+1`` starts some lines after scene ``i`` (and may be offset across track). The
shift ``(sx_i, sy_i)`` of every scene into the strip's coordinates (those of the first scene) is
derived from the scenes' own sensor models and a mean height (or a DEM), without tie points
(virtual-strip method for ZiYuan-3, equations 6–8 and 18 of the seed paper):

1. on a grid over the part of scene ``i+1`` that overlaps scene ``i``, localise through model
   ``i+1`` at the height surface and project into scene ``i``;
2. the mean of ``(col_i − col_{i+1}, row_i − row_{i+1})`` over the grid is the relative shift,
   its spread over the grid is the consistency of the two models (should be ≪ 1 px);
3. shifts are chained from the first scene: ``s_0 = (0, 0)``, ``s_{i+1} = s_i + mean``.

A point of scene ``i`` at ``(col, row)`` then lies at ``(col, row) + s_i`` in strip coordinates,
which is where the strip's shared bias is evaluated.

Heights where a DEM has no value (a void, or a node whose ground position falls outside the
DEM): adjacent scenes of one orbit see the ground from almost the same direction, so the shift
depends only weakly on the height, and a mean height is the method's own default. Such grid
nodes therefore take the strip's mean height, with a logged warning that names the strip and
the number of nodes (``PairShift.n_no_dem``). A DEM that gives a height at fewer than
:data:`STRIP_MIN_DEM_COVERAGE` of a strip's overlap nodes does not describe that strip (e.g. a
tile of another area) and is refused with :class:`~blockgraph.errors.InvalidInputError`.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import ConstantHeight, HeightSurface
from blockgraph.sensors.base import SensorModel

F64 = NDArray[np.float64]

logger = logging.getLogger(__name__)

__all__ = [
    "StripShifts",
    "PairShift",
    "derive_strip_shifts",
    "order_along_track",
    "STRIP_MAX_DEV_PX",
    "STRIP_MIN_DEM_COVERAGE",
]

#: largest deviation (px) of a scene pair's shift over its overlap from its mean: beyond it the two
#: scenes are not windows of one strip (adjacent scenes of one orbit agree to well below 1 px)
STRIP_MAX_DEV_PX = 5.0

#: smallest fraction of a strip's overlap grid nodes at which the DEM must give a height: below
#: it the DEM does not describe the strip (another area, a wrong tile) and is refused; above it
#: the nodes without a DEM height take the strip's mean height (see the module docstring)
STRIP_MIN_DEM_COVERAGE = 0.1


@dataclass(frozen=True)
class PairShift:
    """Relative shift of scene ``later`` into scene ``earlier`` measured on their overlap grid."""

    earlier: str
    later: str
    shift_px: tuple[float, float]
    std_px: tuple[float, float]
    max_dev_px: float
    n_grid: int
    #: of the ``n_grid`` overlap nodes, those where the surface had no height (the strip's mean
    #: height was used there)
    n_no_dem: int = 0


@dataclass(frozen=True)
class StripShifts:
    """Per-scene shifts into the strip frame (first scene = strip frame) and their consistency."""

    strip: str
    images: tuple[str, ...]
    shift_px: F64  # (n_images, 2): (sx, sy) per image, in `images` order
    pairs: tuple[PairShift, ...]

    def shift_of(self, image: str) -> tuple[float, float]:
        i = self.images.index(image)
        return float(self.shift_px[i, 0]), float(self.shift_px[i, 1])

    def as_dict(self) -> dict:
        return {
            "strip": self.strip,
            "images": {n: {"sx_px": float(s[0]), "sy_px": float(s[1])} for n, s in zip(self.images, self.shift_px, strict=True)},
            "pairs": [
                {
                    "earlier": p.earlier, "later": p.later,
                    "shift_px": list(p.shift_px), "std_px": list(p.std_px),
                    "max_deviation_px": p.max_dev_px, "n_grid": p.n_grid, "n_grid_no_dem": p.n_no_dem,
                }
                for p in self.pairs
            ],
        }  # fmt: skip


def _centre_line_ground(model: SensorModel, surface: HeightSurface) -> tuple[F64, F64]:
    """Ground positions (lon, lat) of the first and last line's centre."""
    e = model.extent()
    col = np.full(2, 0.5 * (e.col_min + e.col_max))
    row = np.array([e.row_min, e.row_max])
    h = np.full(2, 0.5 * (e.h_min_m + e.h_max_m))
    lon, lat = model.ground_from_image(col, row, h)
    return lon, lat


def order_along_track(
    models: Mapping[str, SensorModel], names: Sequence[str], surface: HeightSurface | None = None
) -> tuple[str, ...]:
    """Sort scenes of one strip by the position of their centres along the flight direction."""
    surface = surface or ConstantHeight(0.0)
    ends = {n: _centre_line_ground(models[n], surface) for n in names}
    lon0, lat0 = ends[names[0]]
    coslat = np.cos(np.radians(lat0[0]))
    direction = np.array([(lon0[1] - lon0[0]) * coslat, lat0[1] - lat0[0]])
    norm = np.linalg.norm(direction)
    if not np.isfinite(norm) or norm == 0:
        raise InvalidInputError(f"cannot determine the along-track direction of scene {names[0]!r}")
    direction /= norm

    def key(n: str) -> float:
        lo, la = ends[n]
        return float(np.dot([(lo.mean() - lon0[0]) * coslat, la.mean() - lat0[0]], direction))

    return tuple(sorted(names, key=key))


def _surface_height(
    surface: HeightSurface, lon: F64, lat: F64, fallback_h_m: float
) -> tuple[F64, NDArray[np.bool_]]:
    """Surface heights, ``fallback_h_m`` where the surface has none; and where that was."""
    h = np.asarray(surface.height_at(lon, lat), dtype=float)
    void = ~np.isfinite(h)
    return np.where(void, fallback_h_m, h), void


def _pair_shift(
    earlier: SensorModel,
    later: SensorModel,
    surface: HeightSurface,
    n_grid: int,
    names: tuple[str, str],
    fallback_h_m: float,
) -> PairShift:
    e_l = later.extent()
    e_e = earlier.extent()
    cc, rr = np.meshgrid(
        np.linspace(e_l.col_min, e_l.col_max, n_grid),
        np.linspace(e_l.row_min, e_l.row_max, 4 * n_grid),
    )
    col, row = cc.ravel(), rr.ravel()
    h, void = _surface_height(
        surface,
        *later.ground_from_image(col, row, np.full(col.size, 0.5 * (e_l.h_min_m + e_l.h_max_m))),
        fallback_h_m,
    )
    # Refine the localisation on the surface (a few fixed-point steps); nodes where the surface
    # has no height keep the strip's mean height.
    for _ in range(5):
        lon, lat = later.ground_from_image(col, row, h)
        h, void = _surface_height(surface, lon, lat, fallback_h_m)
    lon, lat = later.ground_from_image(col, row, h)
    ce, re = earlier.image_from_ground(lon, lat, h)
    inside = (
        np.isfinite(ce)
        & np.isfinite(re)
        & (ce >= e_e.col_min)
        & (ce <= e_e.col_max)
        & (re >= e_e.row_min)
        & (re <= e_e.row_max)
    )
    if inside.sum() < 6:
        raise InvalidInputError(
            f"scenes {names[0]!r} and {names[1]!r} do not overlap on the ground "
            f"({int(inside.sum())} of {col.size} grid points of {names[1]!r} fall in {names[0]!r}): not adjacent scenes of one strip?"
        )
    d = np.column_stack([ce[inside] - col[inside], re[inside] - row[inside]])
    mean = d.mean(axis=0)
    dev = float(np.max(np.hypot(*(d - mean).T)))
    if dev > STRIP_MAX_DEV_PX:
        raise InvalidInputError(
            f"scenes {names[0]!r} and {names[1]!r} are not adjacent scenes of one strip: the shift between "
            f"them varies by up to {dev:.1f} px over their overlap (std {d[:, 0].std():.1f} / {d[:, 1].std():.1f} px; "
            f"adjacent scenes of one orbit agree to well below 1 px, the limit is {STRIP_MAX_DEV_PX:g} px) — e.g. a "
            "stereo pair or scenes of different orbits. Put them in separate strips (strips.csv) or adjust per scene."
        )
    return PairShift(
        earlier=names[0], later=names[1],
        shift_px=(float(mean[0]), float(mean[1])), std_px=(float(d[:, 0].std()), float(d[:, 1].std())),
        max_dev_px=dev, n_grid=int(inside.sum()), n_no_dem=int((void & inside).sum()),
    )  # fmt: skip


def _surface_label(surface: HeightSurface) -> str:
    name = getattr(surface, "name", None)
    return (
        f"DEM {name!r}"
        if isinstance(name, str) and name
        else f"height surface {type(surface).__name__}"
    )


def _check_dem_coverage(
    strip: str,
    models: Mapping[str, SensorModel],
    order: Sequence[str],
    surface: HeightSurface,
    pairs: Sequence[PairShift],
    mean_height_m: float,
) -> None:
    """Warn about overlap nodes without a DEM height; refuse a DEM that hardly covers the strip."""
    n_total = sum(p.n_grid for p in pairs)
    n_void = sum(p.n_no_dem for p in pairs)
    if n_void == 0 or n_total == 0:
        return
    covered = (n_total - n_void) / n_total
    label = _surface_label(surface)
    if covered < STRIP_MIN_DEM_COVERAGE:
        corners = []
        for n in order:
            e = models[n].extent()
            corners.append(
                models[n].ground_from_image(
                    np.array([e.col_min, e.col_max, e.col_min, e.col_max]),
                    np.array([e.row_min, e.row_min, e.row_max, e.row_max]),
                    np.full(4, mean_height_m),
                )
            )
        lon = np.concatenate([c[0] for c in corners])
        lat = np.concatenate([c[1] for c in corners])
        where = f"the strip spans lon {np.nanmin(lon):.3f}–{np.nanmax(lon):.3f}°, lat {np.nanmin(lat):.3f}–{np.nanmax(lat):.3f}°"
        bounds = getattr(surface, "bounds", None)
        if callable(bounds):
            b = bounds()
            where += f", the DEM lon {b[0]:.3f}–{b[1]:.3f}°, lat {b[2]:.3f}–{b[3]:.3f}°"
        raise InvalidInputError(
            f"strip {strip!r}: the {label} gives a height at only {n_total - n_void} of the {n_total} grid "
            f"nodes on the overlaps of its scenes ({covered:.0%}; at least {STRIP_MIN_DEM_COVERAGE:.0%} needed): "
            f"it does not cover this strip ({where}). Give a DEM that covers the strip (e.g. its tiles "
            f"merged into one), or no DEM: the strip's mean height ({mean_height_m:.1f} m) is then used."
        )
    logger.warning(
        "strip %r: the %s has no height at %d of the %d grid nodes on the overlaps of its scenes "
        "(void or outside it; %.0f%% covered): the strip's mean height %.1f m is used there",
        strip, label, n_void, n_total, 100 * covered, mean_height_m,
    )  # fmt: skip


def derive_strip_shifts(
    strip: str,
    models: Mapping[str, SensorModel],
    images: Sequence[str],
    *,
    surface: HeightSurface | None = None,
    mean_height_m: float | None = None,
    n_grid: int = 15,
    ordered: bool = False,
) -> StripShifts:
    """Shifts of ``images`` (one strip) into the strip frame, from their models and a height surface.

    Give either a ``surface`` (e.g. a :class:`~blockgraph.frames.dem.GridDem`) or a
    ``mean_height_m`` (default: the mean of the models' height ranges). With a surface,
    ``mean_height_m`` (same default) is the height of the grid nodes where the surface has none,
    logged as a warning; a surface that gives a height at fewer than
    :data:`STRIP_MIN_DEM_COVERAGE` of the nodes raises :class:`~blockgraph.errors.InvalidInputError`.
    Scenes are ordered along track unless ``ordered`` is True.
    """
    names = list(images)
    if not names:
        raise InvalidInputError(f"strip {strip!r} has no images")
    missing = [n for n in names if n not in models]
    if missing:
        raise InvalidInputError(f"strip {strip!r}: no sensor model for images {missing}")
    if mean_height_m is None:
        mean_height_m = float(
            np.mean(
                [0.5 * (models[n].extent().h_min_m + models[n].extent().h_max_m) for n in names]
            )
        )
    if not np.isfinite(mean_height_m):
        raise InvalidInputError(
            f"strip {strip!r}: the mean height must be finite, got {mean_height_m}"
        )
    if surface is None:
        surface = ConstantHeight(mean_height_m)
    order = (
        tuple(names) if ordered or len(names) == 1 else order_along_track(models, names, surface)
    )
    shifts = np.zeros((len(order), 2))
    pairs = []
    for i in range(1, len(order)):
        p = _pair_shift(
            models[order[i - 1]],
            models[order[i]],
            surface,
            n_grid,
            (order[i - 1], order[i]),
            mean_height_m,
        )
        pairs.append(p)
        shifts[i] = shifts[i - 1] + np.asarray(p.shift_px)
    _check_dem_coverage(strip, models, order, surface, pairs, mean_height_m)
    return StripShifts(strip=strip, images=order, shift_px=shifts, pairs=tuple(pairs))

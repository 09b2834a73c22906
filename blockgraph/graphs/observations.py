"""Ground points and image observations of a block: pure, validated, vectorised data.

Index letters: ``i`` images, ``j`` ground points, ``k`` observations. An observation is
identified by its ``(image, point)`` pair; image coordinates are in the internal convention
(0-based, pixel centre, (col, row)).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, closest_key_hint

__all__ = [
    "PointRole",
    "GroundPoints",
    "ImageObservations",
    "OBSERVATION_TOLERANCE_PX",
    "MIN_SIGMA_PX",
    "MIN_SIGMA_M",
    "sigma_problem",
    "check_sigmas",
]

F64 = NDArray[np.float64]

#: How far (px) an image observation may lie outside its image ``[-0.5, n - 0.5]`` (0-based pixel
#: centres) before it is refused — one rule for satellite, pushbroom and frame marks.
OBSERVATION_TOLERANCE_PX = 1.0

#: The smallest sigma accepted for an image measurement (px) and for a surveyed or prior
#: coordinate (m): one rule for every observation and prior a block is built from (files, the
#: command line, the API and the sessions). The best image measurements (least-squares matching
#: of signalised targets) reach about 0.01 px and the best surveys (static GNSS, levelling) about
#: 1 mm: each bound is a hundred times tighter than that, so no real measurement is refused. Below
#: them a sigma is a typo or a "hold this fixed" hack, and its weight 1/sigma² wrecks the solve:
#: 1e-300 overflows to inf (the point blocks' eigen-decomposition then fails, or the cost turns
#: NaN), and far smaller but finite sigmas weight one observation so many orders of magnitude
#: above the others that float64 cannot resolve the rest (ratios beyond ~1e10: points "not
#: determined" although they have priors). Bias priors are in image pixels (``px``).
MIN_SIGMA_PX = 1e-4
MIN_SIGMA_M = 1e-5
_MIN_SIGMA = {"px": MIN_SIGMA_PX, "m": MIN_SIGMA_M}
_BEST = {"px": "the best image measurements reach about 0.01 px", "m": "the best surveys reach about 1 mm"}  # fmt: skip


def sigma_problem(value: object, unit: str) -> str | None:
    """What is wrong with ``value`` as a sigma in ``unit`` (``"px"`` or ``"m"``), or None when it
    is a usable one: ``"must be ..., got ..."``, to follow the name of the sigma in a message."""
    low = _MIN_SIGMA[unit]
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return f"must be a positive number ({unit}), got {value!r}"
    if not (math.isfinite(v) and v > 0):
        return f"must be positive and finite ({unit}), got {v}"
    if v < low:
        return (
            f"must be at least {low:g} {unit}, got {v:g}: {_BEST[unit]}, and a smaller sigma "
            "weights its observation so far above the others that the adjustment cannot be solved "
            "in float64"
        )
    return None


def check_sigmas(values: ArrayLike, unit: str, name: Callable[[int], str] | str) -> None:
    """Raise :class:`~blockgraph.errors.InvalidInputError` for the first of ``values`` (a scalar or
    an array; NaN entries must be masked out by the caller) that is not a usable sigma in ``unit``
    (:func:`sigma_problem`: positive, finite, at least :data:`MIN_SIGMA_PX` / :data:`MIN_SIGMA_M`).
    ``name``: the sigma's name in the message, or a function of the entry's index giving it."""
    a = np.asarray(values, dtype=float).reshape(-1)
    bad = ~(np.isfinite(a) & (a >= _MIN_SIGMA[unit]))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = name if isinstance(name, str) else name(k)
        raise InvalidInputError(f"{what} {sigma_problem(a[k], unit)}")


class PointRole(Enum):
    """What a ground point is used for. Check points are never used in the solve."""

    GCP = "gcp"
    CHECK = "check"
    TIE = "tie"

    @classmethod
    def parse(cls, text: str, where: str = "") -> PointRole:
        try:
            return cls(text.strip().lower())
        except ValueError:
            valid = [r.value for r in cls]
            raise InvalidInputError(
                f"{where}unknown point role {text!r}; expected one of {valid}{closest_key_hint(text.strip().lower(), valid)}"
            ) from None


@dataclass(frozen=True)
class GroundPoints:
    """N ground points: ids, roles, geodetic coordinates (NaN when unknown) and prior sigmas.

    ``lon_deg, lat_deg, h_m``: ``(N,)``, WGS84, ellipsoidal heights; NaN for tie points without
    coordinates. ``sigma_xy_m, sigma_h_m``: ``(N,)`` horizontal/vertical prior sigmas of surveyed
    coordinates (NaN where not given: the adjustment's defaults apply).
    """

    ids: tuple[str, ...]
    roles: tuple[PointRole, ...]
    lon_deg: F64
    lat_deg: F64
    h_m: F64
    sigma_xy_m: F64
    sigma_h_m: F64
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.ids)
        if len(self.roles) != n:
            raise InvalidInputError(f"GroundPoints: {len(self.roles)} roles for {n} ids")
        for name in ("lon_deg", "lat_deg", "h_m", "sigma_xy_m", "sigma_h_m"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise InvalidInputError(
                    f"GroundPoints.{name}: expected shape ({n},), got {arr.shape}"
                )
            object.__setattr__(self, name, arr)
        dup = [k for k, c in Counter(self.ids).items() if c > 1]
        if dup:
            raise InvalidInputError(f"GroundPoints: duplicate point ids {dup[:5]}")
        has = self.has_coordinates
        partial = (
            np.isfinite(self.lon_deg) | np.isfinite(self.lat_deg) | np.isfinite(self.h_m)
        ) & ~has
        if partial.any():
            j = int(np.flatnonzero(partial)[0])
            raise InvalidInputError(
                f"point {self.ids[j]!r}: coordinates must be all given or all empty"
            )
        for j, role in enumerate(self.roles):
            if role is not PointRole.TIE and not has[j]:
                raise InvalidInputError(
                    f"point {self.ids[j]!r} has role {role.value} but no coordinates"
                )
        bad_lat = has & (np.abs(self.lat_deg) > 90)
        if bad_lat.any():
            j = int(np.flatnonzero(bad_lat)[0])
            raise InvalidInputError(
                f"point {self.ids[j]!r}: latitude {self.lat_deg[j]} outside [-90, 90]"
            )
        for name in ("sigma_xy_m", "sigma_h_m"):
            s = getattr(self, name)
            for j in np.flatnonzero(~np.isnan(s)).tolist():  # (NaN: not given, defaults apply)
                why = sigma_problem(s[j], "m")
                if why is not None:
                    raise InvalidInputError(f"point {self.ids[j]!r}: {name} {why}")
        object.__setattr__(self, "_index", {pid: j for j, pid in enumerate(self.ids)})

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def has_coordinates(self) -> NDArray[np.bool_]:
        return np.isfinite(self.lon_deg) & np.isfinite(self.lat_deg) & np.isfinite(self.h_m)

    def role_mask(self, role: PointRole) -> NDArray[np.bool_]:
        return np.array([r is role for r in self.roles], dtype=bool)

    def index_of(self, point_ids: list[str] | tuple[str, ...]) -> NDArray[np.int64]:
        """Indices ``j`` of the given ids; unknown ids raise with the closest id named."""
        out = np.empty(len(point_ids), dtype=np.int64)
        for k, pid in enumerate(point_ids):
            j = self._index.get(pid)
            if j is None:
                raise InvalidInputError(
                    f"unknown point id {pid!r}{closest_key_hint(pid, self.ids)}"
                )
            out[k] = j
        return out

    def with_gcp_subset(self, gcp_ids: Sequence[str] | None) -> GroundPoints:
        """The points of a run that uses only ``gcp_ids`` as control: those become GCPs (they need
        coordinates), every other GCP becomes a check point, tie and check points stay. ``None``:
        unchanged."""
        if gcp_ids is None:
            return self
        wanted = set(gcp_ids)
        unknown = [p for p in gcp_ids if p not in self._index]
        if unknown:
            raise InvalidInputError(
                f"the GCP subset (--gcps) names unknown point id {unknown[0]!r}"
                f"{closest_key_hint(unknown[0], self.ids)}"
                + (f" and {len(unknown) - 1} more" if len(unknown) > 1 else "")
            )
        for pid in wanted:
            j = int(self.index_of([pid])[0])
            if not self.has_coordinates[j]:
                raise InvalidInputError(f"point {pid!r} has no coordinates and cannot be a GCP")
        return GroundPoints(
            self.ids,
            tuple(
                PointRole.GCP if pid in wanted else (PointRole.CHECK if r is PointRole.GCP else r)
                for pid, r in zip(self.ids, self.roles, strict=True)
            ),
            self.lon_deg, self.lat_deg, self.h_m, self.sigma_xy_m, self.sigma_h_m,
        )  # fmt: skip

    def role_of(self) -> dict[str, PointRole]:
        """``{point id: role}``."""
        return dict(zip(self.ids, self.roles, strict=True))

    def with_roles(self, roles: dict[str, PointRole]) -> GroundPoints:
        """A copy with some points' roles changed (e.g. a GCP subset turned into check points)."""
        new = list(self.roles)
        for pid, role in roles.items():
            new[int(self.index_of([pid])[0])] = role
        return GroundPoints(
            self.ids,
            tuple(new),
            self.lon_deg,
            self.lat_deg,
            self.h_m,
            self.sigma_xy_m,
            self.sigma_h_m,
        )


@dataclass(frozen=True)
class ImageObservations:
    """K image observations: ``image[k]`` sees ``point[k]`` at ``(col[k], row[k])`` ± ``sigma_px[k]``."""

    image: tuple[str, ...]
    point: tuple[str, ...]
    col: F64
    row: F64
    sigma_px: F64
    #: where the rows came from, for messages: the file and each row's line in it (the readers
    #: set them; see :meth:`where`)
    source: str | None = field(default=None, compare=False, repr=False)
    lines: tuple[int, ...] | None = field(default=None, compare=False, repr=False)
    #: per row, its file, when the rows come from several (:meth:`concatenate`; then ``source``
    #: is None and a line of 0 means "not from a file")
    sources: tuple[str | None, ...] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.image)
        if self.lines is not None and len(self.lines) != n:
            raise InvalidInputError(
                f"ImageObservations: {len(self.lines)} source lines for {n} rows"
            )
        if self.sources is not None and len(self.sources) != n:
            raise InvalidInputError(f"ImageObservations: {len(self.sources)} sources for {n} rows")
        if len(self.point) != n:
            raise InvalidInputError(
                f"ImageObservations: {len(self.point)} point ids for {n} images"
            )
        for name in ("col", "row", "sigma_px"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise InvalidInputError(
                    f"ImageObservations.{name}: expected shape ({n},), got {arr.shape}"
                )
            object.__setattr__(self, name, arr)
        bad = ~(np.isfinite(self.col) & np.isfinite(self.row))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InvalidInputError(f"{self.where(k)}: col/row must be finite")
        check_sigmas(self.sigma_px, "px", lambda k: f"{self.where(k)}: sigma_px")
        dup = [k for k, c in Counter(zip(self.image, self.point, strict=True)).items() if c > 1]
        if dup:
            rows = [
                k for k, ip in enumerate(zip(self.image, self.point, strict=True)) if ip == dup[0]
            ]
            raise InvalidInputError(
                f"duplicate observations (image, point): {dup[:5]}"
                + ("" if self.lines is None else f"; the first: {self.where(rows[0])} and {self.where(rows[1])}")
            )  # fmt: skip

    def __len__(self) -> int:
        return len(self.image)

    def where(self, k: int) -> str:
        """Row ``k`` for a message: ``observation (image, point)`` and, when known, its file and line."""
        what = f"observation ({self.image[k]!r}, {self.point[k]!r})"
        src = self.sources[k] if self.sources is not None else self.source
        if self.lines is not None and self.lines[k] > 0:
            return f"{src or 'observations'}, line {self.lines[k]}: {what}"
        if src:  # a file without line numbers (a GeoJSON's features): at least the file
            return f"{src}: {what}"
        return what

    @property
    def image_names(self) -> tuple[str, ...]:
        """Distinct image names in order of first appearance."""
        return tuple(dict.fromkeys(self.image))

    def select(self, mask: NDArray[np.bool_]) -> ImageObservations:
        idx = np.flatnonzero(mask)
        return ImageObservations(
            tuple(self.image[k] for k in idx), tuple(self.point[k] for k in idx),
            self.col[idx], self.row[idx], self.sigma_px[idx], self.source,
            None if self.lines is None else tuple(self.lines[k] for k in idx),
            None if self.sources is None else tuple(self.sources[k] for k in idx),
        )  # fmt: skip

    @staticmethod
    def concatenate(parts: list[ImageObservations]) -> ImageObservations:
        """The rows of ``parts`` in order, each keeping its file and line (for messages)."""
        lines = sources = None
        if any(p.lines is not None for p in parts):
            lines = tuple(q for p in parts for q in (p.lines if p.lines is not None else (0,) * len(p)))  # fmt: skip
            sources = tuple(
                s for p in parts
                for s in (p.sources if p.sources is not None else (p.source,) * len(p))
            )  # fmt: skip
        return ImageObservations(
            tuple(x for p in parts for x in p.image), tuple(x for p in parts for x in p.point),
            np.concatenate([p.col for p in parts]) if parts else np.zeros(0),
            np.concatenate([p.row for p in parts]) if parts else np.zeros(0),
            np.concatenate([p.sigma_px for p in parts]) if parts else np.zeros(0),
            None, lines, sources,
        )  # fmt: skip

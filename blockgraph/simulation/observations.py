"""Ground points with known truth and their simulated image observations.

Index letters as everywhere in blockgraph: ``i`` images, ``j`` ground points, ``k`` observations.
An observation ``k`` is image ``image_index[k]`` seeing point ``point_index[k]`` at the measured
``(col_px[k], row_px[k])`` = true projection + Gaussian noise (``sigma_px``) + blunder (if any).

These are the *truth* containers of the simulator (index based, with the true values beside the
delivered ones); :meth:`SimulatedPoints.delivered` and :meth:`SimulatedObservations.delivered`
turn them into the name-based :class:`blockgraph.graphs.observations.GroundPoints` /
:class:`~blockgraph.graphs.observations.ImageObservations` that an adjustment reads.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import HeightSurface
from blockgraph.frames.geodesy import DEG, WGS84
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.base import SensorModel

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]

__all__ = [
    "SimulatedPoints",
    "SimulatedObservations",
    "ImageFootprint",
    "footprint",
    "sample_on_terrain",
    "observe_points",
    "predicted_visibility",
    "add_blunders",
    "concatenate_points",
    "concatenate_observations",
]


def _vec(name: str, a: object, n: int | None, dtype: type = float) -> NDArray:
    arr: NDArray[Any] = np.asarray(a, dtype=dtype)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        raise InvalidInputError(
            f"{name}: expected shape ({n if n is not None else 'N'},), got {arr.shape}"
        )
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SimulatedPoints:
    """J ground points with their truth and their surveyed (delivered) coordinates.

    ``ids (J,)`` str; ``roles (J,)`` :class:`PointRole` values as str (``"gcp"``, ...);
    ``lon_deg, lat_deg, h_m (J,)`` the TRUE geodetic coordinates (ellipsoidal height);
    ``surveyed_lon_deg, surveyed_lat_deg, surveyed_h_m (J,)`` what a survey delivers: truth plus
    Gaussian noise at ``sigma_xy_m`` (per horizontal axis) and ``sigma_h_m`` (NaN for tie points,
    which have no survey); ``sigma_xy_m, sigma_h_m (J,)`` the declared survey sigmas (NaN for ties).
    """

    ids: NDArray[np.str_]
    roles: NDArray[np.str_]
    lon_deg: F64
    lat_deg: F64
    h_m: F64
    surveyed_lon_deg: F64
    surveyed_lat_deg: F64
    surveyed_h_m: F64
    sigma_xy_m: F64
    sigma_h_m: F64

    def __post_init__(self) -> None:
        n = np.asarray(self.ids).shape[0]
        object.__setattr__(self, "ids", _vec("SimulatedPoints.ids", self.ids, n, str))
        object.__setattr__(self, "roles", _vec("SimulatedPoints.roles", self.roles, n, str))
        for f in (
            "lon_deg",
            "lat_deg",
            "h_m",
            "surveyed_lon_deg",
            "surveyed_lat_deg",
            "surveyed_h_m",
            "sigma_xy_m",
            "sigma_h_m",
        ):
            object.__setattr__(self, f, _vec(f"SimulatedPoints.{f}", getattr(self, f), n))
        if len(set(self.ids.tolist())) != n:
            raise InvalidInputError("SimulatedPoints.ids must be unique")
        valid_roles = {r.value for r in PointRole}
        bad = set(self.roles.tolist()) - valid_roles
        if bad:
            raise InvalidInputError(
                f"SimulatedPoints.roles: unknown roles {sorted(bad)}, expected one of {sorted(valid_roles)}"
            )
        if not (
            np.isfinite(self.lon_deg).all()
            and np.isfinite(self.lat_deg).all()
            and np.isfinite(self.h_m).all()
        ):
            raise InvalidInputError("SimulatedPoints: true coordinates must be finite")
        surveyed = self.roles != PointRole.TIE.value
        for f in (
            "surveyed_lon_deg",
            "surveyed_lat_deg",
            "surveyed_h_m",
            "sigma_xy_m",
            "sigma_h_m",
        ):
            v = getattr(self, f)
            if not np.isfinite(v[surveyed]).all():
                raise InvalidInputError(f"SimulatedPoints.{f} must be finite for gcp/check points")
        if (self.sigma_xy_m[surveyed] <= 0).any() or (self.sigma_h_m[surveyed] <= 0).any():
            raise InvalidInputError("SimulatedPoints sigmas of gcp/check points must be > 0")

    @property
    def size(self) -> int:
        return int(self.ids.shape[0])

    def mask(self, role: PointRole) -> B:
        return self.roles == role.value

    def delivered(self) -> GroundPoints:
        """The points as a survey delivers them: surveyed coordinates for gcp/check, none for ties."""
        return GroundPoints(
            tuple(self.ids.tolist()), tuple(PointRole(r) for r in self.roles.tolist()),
            self.surveyed_lon_deg, self.surveyed_lat_deg, self.surveyed_h_m, self.sigma_xy_m, self.sigma_h_m,
        )  # fmt: skip

    @classmethod
    def create(
        cls,
        ids: Sequence[str],
        role: PointRole,
        lon_deg: F64,
        lat_deg: F64,
        h_m: F64,
        *,
        sigma_xy_m: float = float("nan"),
        sigma_h_m: float = float("nan"),
        rng: np.random.Generator | None = None,
    ) -> SimulatedPoints:
        """Points of one role; gcp/check points get survey noise at the sigmas (drawn from ``rng``)."""
        n = len(ids)
        lon, lat, h = (np.asarray(a, dtype=float) for a in (lon_deg, lat_deg, h_m))
        if role is PointRole.TIE:
            nan = np.full(n, np.nan)
            return cls(
                np.asarray(ids), np.full(n, role.value), lon, lat, h, nan, nan, nan, nan, nan
            )
        if rng is None:
            raise InvalidInputError(
                "SimulatedPoints.create: gcp/check points need an rng for the survey noise"
            )
        if not (np.isfinite(sigma_xy_m) and np.isfinite(sigma_h_m)):
            raise InvalidInputError(
                "SimulatedPoints.create: gcp/check points need finite sigma_xy_m and sigma_h_m"
            )
        de, dn, dh = rng.standard_normal((3, n)) * np.array(
            [[sigma_xy_m], [sigma_xy_m], [sigma_h_m]]
        )
        lat_r = lat * DEG
        dlon = de / (WGS84.prime_vertical_radius(lat_r) * np.cos(lat_r) * DEG)
        dlat = dn / (WGS84.meridian_radius(lat_r) * DEG)
        return cls(
            np.asarray(ids), np.full(n, role.value), lon, lat, h, lon + dlon, lat + dlat, h + dh,
            np.full(n, float(sigma_xy_m)), np.full(n, float(sigma_h_m)),
        )  # fmt: skip


def concatenate_points(*parts: SimulatedPoints) -> SimulatedPoints:
    """Join point sets (ids must stay unique)."""
    fields = (
        "ids",
        "roles",
        "lon_deg",
        "lat_deg",
        "h_m",
        "surveyed_lon_deg",
        "surveyed_lat_deg",
        "surveyed_h_m",
        "sigma_xy_m",
        "sigma_h_m",
    )
    return SimulatedPoints(*[np.concatenate([getattr(p, f) for p in parts]) for f in fields])


@dataclass(frozen=True)
class SimulatedObservations:
    """K image observations.

    ``image_index, point_index (K,)`` int; ``col_px, row_px (K,)`` measured (internal pixel
    convention); ``col_true_px, row_true_px (K,)`` the exact projection through the TRUE model;
    ``sigma_px (K,)`` the noise sigma used (and declared); ``blunder_col_px, blunder_row_px (K,)``
    the blunder added (0 where none); ``is_blunder (K,)`` bool. Sorted by image, then point.
    """

    image_index: I64
    point_index: I64
    col_px: F64
    row_px: F64
    col_true_px: F64
    row_true_px: F64
    sigma_px: F64
    blunder_col_px: F64
    blunder_row_px: F64

    def __post_init__(self) -> None:
        n = np.asarray(self.image_index).shape[0]
        object.__setattr__(self, "image_index", _vec("image_index", self.image_index, n, np.int64))
        object.__setattr__(self, "point_index", _vec("point_index", self.point_index, n, np.int64))
        for f in (
            "col_px",
            "row_px",
            "col_true_px",
            "row_true_px",
            "sigma_px",
            "blunder_col_px",
            "blunder_row_px",
        ):
            v = _vec(f"SimulatedObservations.{f}", getattr(self, f), n)
            if not np.isfinite(v).all():
                raise InvalidInputError(f"SimulatedObservations.{f} must be finite")
            object.__setattr__(self, f, v)
        if (self.sigma_px <= 0).any():
            raise InvalidInputError("SimulatedObservations.sigma_px must be > 0")
        if n and (self.image_index.min() < 0 or self.point_index.min() < 0):
            raise InvalidInputError("SimulatedObservations indices must be >= 0")
        key = self.image_index * (int(self.point_index.max(initial=0)) + 1) + self.point_index
        if np.unique(key).size != n:
            raise InvalidInputError("SimulatedObservations: an (image, point) pair occurs twice")

    @property
    def size(self) -> int:
        return int(self.image_index.shape[0])

    @property
    def is_blunder(self) -> B:
        return (self.blunder_col_px != 0) | (self.blunder_row_px != 0)

    @property
    def blunder_index(self) -> I64:
        """Indices ``k`` of the observations that carry a blunder."""
        return np.flatnonzero(self.is_blunder)

    @property
    def noise_col_px(self) -> F64:
        return self.col_px - self.col_true_px - self.blunder_col_px

    @property
    def noise_row_px(self) -> F64:
        return self.row_px - self.row_true_px - self.blunder_row_px

    def delivered(self, image_names: Sequence[str], point_ids: Sequence[str]) -> ImageObservations:
        """The measured observations, named by image and point id."""
        names = np.asarray(image_names, dtype=object)[self.image_index]
        pids = np.asarray(point_ids, dtype=object)[self.point_index]
        return ImageObservations(
            tuple(names.tolist()), tuple(pids.tolist()), self.col_px, self.row_px, self.sigma_px
        )

    def views_per_point(self, n_points: int) -> I64:
        return np.bincount(self.point_index, minlength=n_points)

    def with_point_index(self, point_index: I64) -> SimulatedObservations:
        """The same observations referring to points by new indices ``point_index (K,)``."""
        return dataclasses.replace(self, point_index=np.asarray(point_index, dtype=np.int64))

    def select(self, keep: B | NDArray[np.integer[Any]]) -> SimulatedObservations:
        """The observations where ``keep (K,)`` is True, or at the indices ``keep`` (in that order)."""
        fields = (
            "image_index",
            "point_index",
            "col_px",
            "row_px",
            "col_true_px",
            "row_true_px",
            "sigma_px",
            "blunder_col_px",
            "blunder_row_px",
        )
        return SimulatedObservations(*[getattr(self, f)[keep] for f in fields])


@dataclass(frozen=True)
class ImageFootprint:
    """Conservative lon/lat bounding box of an image over its height range (degrees)."""

    lon_min_deg: float
    lon_max_deg: float
    lat_min_deg: float
    lat_max_deg: float

    def __post_init__(self) -> None:
        if not np.isfinite(
            [self.lon_min_deg, self.lon_max_deg, self.lat_min_deg, self.lat_max_deg]
        ).all():
            raise InvalidInputError(f"ImageFootprint must be finite, got {self}")

    def contains(self, lon_deg: F64, lat_deg: F64) -> B:
        return (
            (lon_deg >= self.lon_min_deg)
            & (lon_deg <= self.lon_max_deg)
            & (lat_deg >= self.lat_min_deg)
            & (lat_deg <= self.lat_max_deg)
        )


def footprint(
    model: SensorModel,
    *,
    h_min_m: float | None = None,
    h_max_m: float | None = None,
    n_edge: int = 9,
    margin: float = 0.02,
) -> ImageFootprint:
    """Bounding box of the image border localised at both ends of the height range, grown by ``margin`` (relative)."""
    e = model.extent()
    h0 = e.h_min_m if h_min_m is None else h_min_m
    h1 = e.h_max_m if h_max_m is None else h_max_m
    t = np.linspace(0.0, 1.0, n_edge)
    cols = np.concatenate(
        [
            e.col_min + t * e.width_px,
            np.full(n_edge, e.col_max),
            e.col_max - t * e.width_px,
            np.full(n_edge, e.col_min),
        ]
    )
    rows = np.concatenate(
        [
            np.full(n_edge, e.row_min),
            e.row_min + t * e.height_px,
            np.full(n_edge, e.row_max),
            e.row_max - t * e.height_px,
        ]
    )
    lon, lat = model.ground_from_image(
        np.tile(cols, 2), np.tile(rows, 2), np.repeat([h0, h1], cols.size)
    )
    ok = np.isfinite(lon) & np.isfinite(lat)
    if ok.sum() < 3:
        raise InvalidInputError(
            f"footprint of {getattr(model, 'name', '')!r}: the image border cannot be localised"
        )
    lon, lat = lon[ok], lat[ok]
    dlon, dlat = np.ptp(lon) * margin, np.ptp(lat) * margin
    return ImageFootprint(lon.min() - dlon, lon.max() + dlon, lat.min() - dlat, lat.max() + dlat)


def sample_on_terrain(
    terrain: HeightSurface, n: int, box: ImageFootprint, rng: np.random.Generator
) -> tuple[F64, F64, F64]:
    """``n`` uniform random points in ``box`` on the terrain: ``(lon_deg, lat_deg, h_m)``, each ``(n,)``."""
    lon = rng.uniform(box.lon_min_deg, box.lon_max_deg, n)
    lat = rng.uniform(box.lat_min_deg, box.lat_max_deg, n)
    h = np.asarray(terrain.height_at(lon, lat), dtype=float)
    ok = np.isfinite(h)
    return lon[ok], lat[ok], h[ok]


def observe_points(
    models: Sequence[SensorModel],
    lon_deg: F64,
    lat_deg: F64,
    h_m: F64,
    *,
    sigma_px: float,
    rng: np.random.Generator,
    footprints: Sequence[ImageFootprint] | None = None,
    candidates: Sequence[B] | None = None,
    margin_px: float = 0.0,
    point_offset: int = 0,
) -> SimulatedObservations:
    """Project points ``(J,)`` through every (TRUE) model and keep those inside the image.

    A point is visible in image ``i`` when its projection lies inside the extent shrunk by
    ``margin_px``. Noise is ``N(0, sigma_px²)`` per axis. ``footprints`` and ``candidates``
    (one per model; masks ``(J,)``, e.g. from :func:`predicted_visibility`) restrict the
    projection to candidate points — for speed only: visibility is always decided by ``models``.
    ``point_offset`` is added to the point indices (to observe a subset of a larger table).
    """
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        raise InvalidInputError(f"sigma_px must be positive, got {sigma_px}")
    lon, lat, h = (np.asarray(a, dtype=float) for a in (lon_deg, lat_deg, h_m))
    img, pt, cols, rows = [], [], [], []
    for i, model in enumerate(models):
        cand = np.arange(lon.size)
        if footprints is not None:
            cand = cand[footprints[i].contains(lon[cand], lat[cand])]
        if candidates is not None:
            cand = cand[candidates[i][cand]]
        if cand.size == 0:
            continue
        c, r = model.image_from_ground(lon[cand], lat[cand], h[cand])
        e = model.extent()
        with np.errstate(invalid="ignore"):
            inside = (
                (c >= e.col_min + margin_px)
                & (c <= e.col_max - margin_px)
                & (r >= e.row_min + margin_px)
                & (r <= e.row_max - margin_px)
            )
        img.append(np.full(int(inside.sum()), i))
        pt.append(cand[inside])
        cols.append(c[inside])
        rows.append(r[inside])
    if not img:
        empty = np.zeros(0)
        return SimulatedObservations(
            np.zeros(0, int), np.zeros(0, int), empty, empty, empty, empty, empty, empty, empty
        )
    image_index = np.concatenate(img)
    point_index = np.concatenate(pt) + point_offset
    col_true = np.concatenate(cols)
    row_true = np.concatenate(rows)
    k = image_index.size
    noise = rng.standard_normal((2, k)) * sigma_px
    zero = np.zeros(k)
    return SimulatedObservations(
        image_index,
        point_index,
        col_true + noise[0],
        row_true + noise[1],
        col_true,
        row_true,
        np.full(k, float(sigma_px)),
        zero,
        zero,
    )


def predicted_visibility(
    models: Sequence[SensorModel],
    lon_deg: F64,
    lat_deg: F64,
    h_m: F64,
    *,
    margin_px: float,
    footprints: Sequence[ImageFootprint] | None = None,
) -> list[B]:
    """Per model, the mask ``(J,)`` of points projecting inside its extent grown by ``margin_px``.

    Meant for fast approximate models (e.g. a scene's delivered RPC instead of its rigorous
    model) to pick the candidates :func:`observe_points` should try; ``margin_px`` must exceed
    the approximation's error (the RPC bias) so that no visible point is missed.
    """
    lon, lat, h = (np.asarray(a, dtype=float) for a in (lon_deg, lat_deg, h_m))
    out = []
    for i, model in enumerate(models):
        mask = np.zeros(lon.size, dtype=bool)
        cand = (
            np.arange(lon.size)
            if footprints is None
            else np.flatnonzero(footprints[i].contains(lon, lat))
        )
        if cand.size:
            c, r = model.image_from_ground(lon[cand], lat[cand], h[cand])
            e = model.extent()
            with np.errstate(invalid="ignore"):
                mask[cand] = (
                    (c >= e.col_min - margin_px)
                    & (c <= e.col_max + margin_px)
                    & (r >= e.row_min - margin_px)
                    & (r <= e.row_max + margin_px)
                )
        out.append(mask)
    return out


def add_blunders(
    obs: SimulatedObservations,
    point_indices: I64,
    *,
    magnitude_px: tuple[float, float],
    rng: np.random.Generator,
) -> SimulatedObservations:
    """Add one blunder to a random observation of each point in ``point_indices``.

    The blunder has a uniform random direction and a magnitude uniform in ``magnitude_px``;
    it is recorded in ``blunder_col_px / blunder_row_px`` (so ``is_blunder`` flags it).
    """
    lo, hi = magnitude_px
    if not (0 < lo <= hi):
        raise InvalidInputError(f"magnitude_px must satisfy 0 < low <= high, got {magnitude_px}")
    pts = np.asarray(point_indices, dtype=np.int64)
    if pts.size == 0:
        return obs
    order = np.argsort(obs.point_index, kind="stable")
    sorted_pts = obs.point_index[order]
    start = np.searchsorted(sorted_pts, pts, side="left")
    count = np.searchsorted(sorted_pts, pts, side="right") - start
    if (count == 0).any():
        raise InvalidInputError(
            f"add_blunders: point {int(pts[np.flatnonzero(count == 0)[0]])} has no observation"
        )
    k = order[start + (rng.random(pts.size) * count).astype(np.int64)]
    mag = rng.uniform(lo, hi, pts.size)
    ang = rng.uniform(0.0, 2 * np.pi, pts.size)
    bc, br = obs.blunder_col_px.copy(), obs.blunder_row_px.copy()
    bc[k] += mag * np.cos(ang)
    br[k] += mag * np.sin(ang)
    return SimulatedObservations(
        obs.image_index, obs.point_index, obs.col_px + (bc - obs.blunder_col_px), obs.row_px + (br - obs.blunder_row_px),
        obs.col_true_px, obs.row_true_px, obs.sigma_px, bc, br,
    )  # fmt: skip


def concatenate_observations(*parts: SimulatedObservations) -> SimulatedObservations:
    """Join observation sets and sort by (image, point)."""
    fields = (
        "image_index",
        "point_index",
        "col_px",
        "row_px",
        "col_true_px",
        "row_true_px",
        "sigma_px",
        "blunder_col_px",
        "blunder_row_px",
    )
    cat = [np.concatenate([getattr(p, f) for p in parts]) for f in fields]
    order = np.lexsort((cat[1], cat[0]))
    return SimulatedObservations(*[a[order] for a in cat])

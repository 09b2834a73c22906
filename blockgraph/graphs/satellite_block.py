"""A satellite RPC block: images, ground points and observations → an adjustment problem.

:class:`SatelliteBlock` is pure, validated data (STYLE: the Block holds no readers and no metrics).
:meth:`SatelliteBlock.problem` turns it into a :class:`~blockgraph.graphs.problem.RpcBlockProblem`
for a chosen bias model and scope, so one block serves many runs (other GCP subsets, bias
models, scopes) without re-reading or re-intersecting anything:

* GCPs: ground priors (per-point sigmas, defaults where the file gives none) plus their image
  observations; check points are never used in the solve; tie points start at the multi-ray
  forward intersection of their observations (through the unadjusted RPCs);
* scope :attr:`BiasScope.SCENE`: one bias group per image; :attr:`BiasScope.VIRTUAL_STRIP`: the
  scenes of one strip (``strips``) share one bias group, each with its known shift into the strip
  frame derived from the RPCs (:func:`blockgraph.sensors.strip.derive_strip_shifts`);
* tie points seen in fewer than two images and points never observed are left out (listed in
  :attr:`ProblemInfo.dropped_points`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from os import PathLike
from typing import cast

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, closest_key_hint
from blockgraph.factors.bias import BiasFrame, BiasGroup, BiasModel
from blockgraph.factors.rpc_reprojection import RpcImage, RpcReprojection
from blockgraph.frames.dem import HeightSurface
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.block_images import NamedImages, index_block_images
from blockgraph.graphs.observations import GroundPoints, ImageObservations, check_sigmas
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.graphs.solve_points import select_solve_points
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.intersection import IntersectionResult, intersect
from blockgraph.sensors.rpc.model import RpcModel
from blockgraph.sensors.strip import StripShifts, derive_strip_shifts

F64 = NDArray[np.float64]

__all__ = [
    "BiasScope",
    "SatelliteBlock",
    "ProblemInfo",
    "DEFAULT_GCP_SIGMA_XY_M",
    "DEFAULT_GCP_SIGMA_H_M",
]

DEFAULT_GCP_SIGMA_XY_M = 0.5
DEFAULT_GCP_SIGMA_H_M = 1.0


class BiasScope(Enum):
    """Which images share one bias parameter vector."""

    SCENE = "scene"  #: one bias per image (a standard scene, or a whole strip product)
    VIRTUAL_STRIP = (
        "virtual-strip"  #: adjacent scenes of one strip share one bias, with known shifts
    )

    @classmethod
    def parse(cls, text: str) -> BiasScope:
        key = text.strip().lower().replace("_", "-")
        for s in cls:
            if s.value == key:
                return s
        raise InvalidInputError(
            f"unknown bias scope {text!r}; expected one of {[s.value for s in cls]}{closest_key_hint(key, [s.value for s in cls])}"
        )


@dataclass(frozen=True)
class ProblemInfo:
    """What :meth:`SatelliteBlock.problem` did: groups, strip shifts, dropped points, index maps."""

    groups: tuple[BiasGroup, ...]
    image_group: tuple[int, ...]
    strip_shifts: tuple[StripShifts, ...]
    dropped_points: tuple[str, ...]
    gcp_ids: tuple[str, ...]
    obs_index: NDArray[np.int64]  # (K_solve,) rows of block.observations used in the solve


@dataclass(frozen=True)
class SatelliteBlock(NamedImages[RpcModel]):
    """RPC images, ground points and their image observations (see the module docstring)."""

    models: tuple[RpcModel, ...]
    points: GroundPoints
    observations: ImageObservations
    strips: Mapping[str, str] | None = None
    surface: HeightSurface | None = None
    image_extents: Mapping[str, ImageExtent] | None = None
    _image_index: dict[str, int] = field(init=False, repr=False, compare=False)
    #: memo of results derived from the (immutable) block, shared by every run on it
    memo: dict[object, object] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index = index_block_images(self.models, self.points, self.observations, self.strips,
                                   table_name="strips", stems="RPC", block="SatelliteBlock",
                                   model_type=RpcModel, reader="blockgraph.read_rpc")  # fmt: skip
        object.__setattr__(self, "models", tuple(self.models))
        if self.surface is not None and not callable(getattr(self.surface, "height_at", None)):
            how = ": read it with blockgraph.read_dem(path)" if isinstance(self.surface, (str, PathLike)) else ""  # fmt: skip
            raise InvalidInputError(
                f"SatelliteBlock(surface=...): expected a height surface (a DEM from "
                f"blockgraph.read_dem) or None, got {type(self.surface).__name__}{how}"
            )
        if self.image_extents is not None and not isinstance(self.image_extents, Mapping):
            raise InvalidInputError(
                "SatelliteBlock(image_extents=...): expected a mapping image -> ImageExtent or "
                f"None, got {type(self.image_extents).__name__}"
            )
        self._check_domain()
        self._check_image_coordinates()
        object.__setattr__(self, "_image_index", index)

    def _check_image_coordinates(self) -> None:
        """Observations must lie in their image: inside ``image_extents`` (1 px of slack) when
        given, else within twice the RPC's image box (``off ± 2 scale``) for an image whose
        observations mostly lie in that box (a crop RPC, whose offsets describe the full scene,
        is left alone) — a mistyped coordinate would otherwise become a bias or an image domain."""
        o = self.observations
        for model in self.models:
            k = np.flatnonzero(np.array([i == model.name for i in o.image], dtype=bool))
            if not k.size:
                continue
            c, r = o.col[k], o.row[k]
            ext = None if self.image_extents is None else self.image_extents.get(model.name)
            if ext is not None:
                bad = (c < ext.col_min - 1) | (c > ext.col_max + 1) | (r < ext.row_min - 1) | (r > ext.row_max + 1)  # fmt: skip
                where = f"its extent: cols {ext.col_min:.1f}..{ext.col_max:.1f}, rows {ext.row_min:.1f}..{ext.row_max:.1f}"  # fmt: skip
            else:
                if not model.box_describes(c, r):
                    continue  # a crop RPC (or an image seen mostly outside its box): no box to test
                bad = model.far_outside_box(c, r)
                where = f"its RPC describes {model.box_text()}"
            if bad.any():
                q = int(k[np.flatnonzero(bad)[0]])
                raise InvalidInputError(
                    f"{o.where(q)}: col {o.col[q]:.1f}, row {o.row[q]:.1f} lies outside image {model.name!r} "
                    f"({where}; {int(bad.sum())} such observation(s)): a mistyped coordinate, col/row swapped or the wrong image"
                )  # fmt: skip

    def _check_domain(self) -> None:
        """Surveyed points observed in an image must lie in that RPC's ground domain."""
        has = self.points.has_coordinates
        for model in self.models:
            sel = np.array([i == model.name for i in self.observations.image], dtype=bool)
            if not sel.any():
                continue
            j = self.points.index_of(
                [p for p, s in zip(self.observations.point, sel, strict=True) if s]
            )
            j = j[has[j]]
            if j.size == 0:
                continue
            ok = model.valid_ground(
                self.points.lon_deg[j], self.points.lat_deg[j], self.points.h_m[j]
            )
            if not ok.all():
                bad = int(j[np.flatnonzero(~ok)[0]])
                p = self.points
                raise InvalidInputError(
                    f"point {p.ids[bad]!r} (lon {p.lon_deg[bad]:.6f}, lat {p.lat_deg[bad]:.6f}, h {p.h_m[bad]:.1f} m) "
                    f"lies outside the ground domain of image {model.name!r} ({model.domain_text()}): check "
                    "lon/lat order and that heights are ellipsoidal (WGS84)"
                )

    # ------------------------------------------------------------------ derived data
    def extent_of(self, name: str) -> ImageExtent:
        """The image's pixel domain: ``image_extents[name]`` if given, else the RPC's validity box
        unless most of the image's observations fall outside it (crop RPCs, whose offsets and
        scales describe the full scene), then the observations' bounding box grown by 5 %."""
        if self.image_extents is not None and name in self.image_extents:
            return self.image_extents[name]
        m = self.model(name)
        e = m.extent()
        sel = np.array([i == name for i in self.observations.image], dtype=bool)
        if not sel.any():
            return e
        c, r = self.observations.col[sel], self.observations.row[sel]
        inside = (c >= e.col_min) & (c <= e.col_max) & (r >= e.row_min) & (r <= e.row_max)
        if inside.mean() >= 0.9:
            return e
        gc, gr = 0.05 * max(np.ptp(c), 1.0), 0.05 * max(np.ptp(r), 1.0)
        return ImageExtent(
            c.min() - gc, c.max() + gc, r.min() - gr, r.max() + gr, e.h_min_m, e.h_max_m
        )

    @cached_property
    def frame(self) -> LocalFrame:
        """Local ENU frame at the block centre (mean of the RPC ground domains' centres)."""
        lon = float(np.mean([m.lon_off for m in self.models]))
        lat = float(np.mean([m.lat_off for m in self.models]))
        h = float(np.mean([m.h_off for m in self.models]))
        return LocalFrame(lon, lat, h)

    @cached_property
    def intersection(self) -> IntersectionResult:
        """Forward intersection of every observed point through the unadjusted RPCs."""
        o = self.observations
        models = {m.name: m for m in self.models}
        return intersect(
            models, o.image, o.point, o.col, o.row, sigma_px=o.sigma_px, frame=self.frame
        )

    def strip_shifts(self, mean_height_m: float | None = None) -> tuple[StripShifts, ...]:
        """Derived shifts of every strip (see :mod:`blockgraph.sensors.strip`)."""
        if self.strips is None:
            raise InvalidInputError("virtual strips need a strips table (image,strip)")
        return self._strip_shifts(mean_height_m)

    def _strip_shifts(self, mean_height_m: float | None) -> tuple[StripShifts, ...]:
        key = ("strip_shifts", mean_height_m)
        cache = self.memo
        if key not in cache:
            assert self.strips is not None
            by_strip: dict[str, list[str]] = {}
            for img in self.image_names:
                by_strip.setdefault(self.strips[img], []).append(img)
            models = {m.name: m for m in self.models}
            if mean_height_m is None and self.points.has_coordinates.any():
                mean_height_m = float(np.mean(self.points.h_m[self.points.has_coordinates]))
            cache[key] = tuple(
                derive_strip_shifts(
                    s, models, imgs, surface=self.surface, mean_height_m=mean_height_m
                )
                for s, imgs in by_strip.items()
            )
        # memo holds under this key exactly the tuple stored above
        return cast(tuple[StripShifts, ...], cache[key])

    # ------------------------------------------------------------------ problem
    def problem(
        self,
        bias: BiasModel = BiasModel.AFFINE,
        scope: BiasScope = BiasScope.SCENE,
        *,
        gcp_ids: Sequence[str] | None = None,
        default_sigma_xy_m: float = DEFAULT_GCP_SIGMA_XY_M,
        default_sigma_h_m: float = DEFAULT_GCP_SIGMA_H_M,
    ) -> tuple[RpcBlockProblem, ProblemInfo]:
        """The adjustment problem; ``gcp_ids`` restricts control to a subset (others become checks)."""
        check_sigmas(default_sigma_xy_m, "m", "SatelliteBlock.problem: default_sigma_xy_m (the GCPs' horizontal sigma where points give none)")  # fmt: skip
        check_sigmas(default_sigma_h_m, "m", "SatelliteBlock.problem: default_sigma_h_m (the GCPs' vertical sigma where points give none)")  # fmt: skip
        sp = select_solve_points(
            self.points, self.observations, self._image_index, self.frame, lambda: self.intersection,
            gcp_ids=gcp_ids, default_sigma_xy_m=default_sigma_xy_m, default_sigma_h_m=default_sigma_h_m,
        )  # fmt: skip
        groups, images, shifts = self._groups(bias, scope)
        obs = self.observations
        reproj = RpcReprojection(
            self.frame, images, groups, sp.image_index, sp.point_index,
            np.column_stack([obs.col[sp.obs_index], obs.row[sp.obs_index]]), obs.sigma_px[sp.obs_index],
        )  # fmt: skip
        prob = RpcBlockProblem(
            reproj,
            sp.point_names,
            sp.points_enu0,
            tuple(np.zeros(g.n_params) for g in groups),
            sp.gcp,
            None,
        )
        info = ProblemInfo(
            groups=groups,
            image_group=tuple(im.group for im in images),
            strip_shifts=shifts,
            dropped_points=sp.dropped,
            gcp_ids=sp.gcp_ids,
            obs_index=sp.obs_index,
        )
        return prob, info

    def _groups(
        self, bias: BiasModel, scope: BiasScope
    ) -> tuple[tuple[BiasGroup, ...], tuple[RpcImage, ...], tuple[StripShifts, ...]]:
        if scope is BiasScope.SCENE:
            groups = []
            for m in self.models:
                e = self.extent_of(m.name)
                groups.append(
                    BiasGroup(
                        m.name,
                        bias,
                        BiasFrame.for_extent(e.col_min, e.col_max, e.row_min, e.row_max),
                    )
                )
            return tuple(groups), tuple(RpcImage(m, i) for i, m in enumerate(self.models)), ()
        shifts = self.strip_shifts(None)  # (refuses a block without strips, by name)
        groups = []
        image_of: dict[str, RpcImage] = {}
        for g, s in enumerate(shifts):
            ext = []
            for name, sh in zip(s.images, s.shift_px, strict=True):
                m = self.model(name)
                e = self.extent_of(m.name)
                ext.append(
                    (e.col_min + sh[0], e.col_max + sh[0], e.row_min + sh[1], e.row_max + sh[1])
                )
                image_of[name] = RpcImage(m, g, (float(sh[0]), float(sh[1])))
            a = np.array(ext)
            groups.append(
                BiasGroup(
                    s.strip,
                    bias,
                    BiasFrame.for_extent(
                        a[:, 0].min(), a[:, 1].max(), a[:, 2].min(), a[:, 3].max()
                    ),
                )
            )
        return tuple(groups), tuple(image_of[m.name] for m in self.models), shifts

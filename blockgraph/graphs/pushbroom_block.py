"""A rigorous pushbroom block: images, ground points and observations → an adjustment problem.

:class:`PushbroomBlock` is pure, validated data; :meth:`PushbroomBlock.problem` turns it into a
:class:`PushbroomBlockProblem` for a chosen :class:`~blockgraph.factors.pushbroom_reprojection.CorrectionSet`
(attitude polynomial order, position bias, look-angle scale), so one block serves many runs
(GCP subsets, orders) without re-intersecting anything:

* correction groups: by default one per image; ``groups`` (image → group name) lets the scenes
  of one strip share one correction, whose time polynomials are normalised over the union of the
  scenes' time spans (``tau`` in [-1, 1] over the group). Each model's times count from its own
  epoch (``epoch_utc``: a DIMAP START, a DigitalGlobe FIRSTLINETIME): the group's time frame is
  in seconds after the epoch of its first image, and each image's correction frame is shifted by
  its epoch's offset from it. A group whose epochs span more than :data:`MAX_GROUP_SPAN_S` (not
  one pass), or whose models' epochs cannot be compared, is refused;
* GCPs: ground priors (per-point sigmas, defaults where the table gives none) plus their image
  observations; check points are never used in the solve; tie points start at the multi-ray
  forward intersection through the unadjusted models; ties seen in fewer than two images are
  dropped (listed in :attr:`PushbroomProblemInfo.dropped_points`).

Construction validates the inputs against the images (before any solve, where one bad row
would otherwise stall every LM step): every observation lies in its image
(``[-0.5, n - 0.5]`` ± :data:`OBSERVATION_TOLERANCE_PX`), and every surveyed point observed in
an image projects through the unadjusted model into that image grown by
``max(DOMAIN_MARGIN_FRACTION · size, DOMAIN_MARGIN_MIN_PX)`` (unadjusted attitude errors are
tens to hundreds of pixels); otherwise :class:`~blockgraph.errors.InvalidInputError` names
the point, the image and what to check.

:class:`PushbroomBlockProblem` has the interface the solvers consume (``families``,
``block_dims``, ``n_points``, ``point_names``, ``param_names``, ``gcp``), like
:class:`~blockgraph.graphs.problem.RpcBlockProblem`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import BlockgraphError, InvalidInputError
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.pushbroom_reprojection import (
    CorrectionPrior,
    CorrectionSet,
    PushbroomImage,
    PushbroomReprojection,
)
from blockgraph.frames.geodesy import WGS84, LocalFrame, geodetic_from_ecef
from blockgraph.graphs.block_images import NamedImages, index_block_images
from blockgraph.graphs.observations import OBSERVATION_TOLERANCE_PX, GroundPoints, ImageObservations
from blockgraph.graphs.problem import check_problem_layout
from blockgraph.graphs.solve_points import select_solve_points
from blockgraph.sensors.base import SensorModel
from blockgraph.sensors.intersection import IntersectionResult, intersect
from blockgraph.sensors.pushbroom import PushbroomCorrection, PushbroomModel
from blockgraph.sensors.rpc.fit import fit_rpc

F64 = NDArray[np.float64]

__all__ = [
    "PushbroomBlock",
    "PushbroomBlockProblem",
    "PushbroomProblemInfo",
    "DEFAULT_GCP_SIGMA_XY_M",
    "DEFAULT_GCP_SIGMA_H_M",
    "OBSERVATION_TOLERANCE_PX",
    "DOMAIN_MARGIN_FRACTION",
    "DOMAIN_MARGIN_MIN_PX",
]

DEFAULT_GCP_SIGMA_XY_M = 0.5
DEFAULT_GCP_SIGMA_H_M = 1.0
#: A surveyed point must project within the image grown by ``max(fraction · size, min px)``.
DOMAIN_MARGIN_FRACTION = 0.10
DOMAIN_MARGIN_MIN_PX = 500.0


@dataclass(frozen=True)
class PushbroomBlockProblem:
    """Everything one pushbroom adjustment needs: observations, initial points and parameters,
    GCP priors and optional correction priors (theta units)."""

    observations: PushbroomReprojection
    group_names: tuple[str, ...]
    point_names: tuple[str, ...]
    points_enu0: F64
    thetas0: tuple[F64, ...]
    gcp: GroundPrior | None = None
    prior: CorrectionPrior | None = None

    def __post_init__(self) -> None:
        obs = self.observations
        pts = check_problem_layout(self.point_names, self.points_enu0, obs.image_index, obs.point_index, self.gcp)  # fmt: skip
        if len(self.group_names) != obs.n_groups or len(self.thetas0) != obs.n_groups:
            raise InvalidInputError(
                f"{obs.n_groups} correction groups but {len(self.group_names)} names and {len(self.thetas0)} thetas"
            )
        p = obs.corrections.n_params
        th = tuple(np.asarray(t, dtype=float).reshape(p) for t in self.thetas0)
        object.__setattr__(self, "points_enu0", pts)
        object.__setattr__(self, "thetas0", th)
        object.__setattr__(self, "point_names", tuple(self.point_names))

    def replace(self, **changes: object) -> PushbroomBlockProblem:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]  # fields vary

    @property
    def frame(self) -> LocalFrame:
        return self.observations.frame

    @property
    def corrections(self) -> CorrectionSet:
        return self.observations.corrections

    @property
    def n_points(self) -> int:
        return len(self.point_names)

    @property
    def block_dims(self) -> tuple[int, ...]:
        return (self.corrections.n_params,) * self.observations.n_groups

    @property
    def param_names(self) -> tuple[str, ...]:
        """Qualified names ``group.param`` of all correction parameters in solver order."""
        return tuple(f"{g}.{n}" for g in self.group_names for n in self.corrections.param_names)

    @property
    def has_control(self) -> bool:
        return (self.gcp is not None and self.gcp.size > 0) or (
            self.prior is not None and self.prior.size > 0
        )

    def families(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> list[LinearizedFamily]:
        """All factor families at ``(points_enu, thetas)``: pushbroom, then GCP, then priors."""
        fams = self.observations.linearize(points_enu, thetas, jacobians=jacobians)
        if self.gcp is not None and self.gcp.size:
            fams.append(self.gcp.linearize(points_enu, jacobians=jacobians))
        if self.prior is not None and self.prior.size:
            fams.append(self.prior.linearize(thetas, jacobians=jacobians))
        return fams


@dataclass(frozen=True)
class PushbroomProblemInfo:
    """What :meth:`PushbroomBlock.problem` did: groups, their time frames, dropped points, index maps."""

    group_names: tuple[str, ...]
    image_group: tuple[int, ...]
    group_time_frame_s: tuple[tuple[float, float], ...]  # (time_ref_s, time_scale_s) per group
    dropped_points: tuple[str, ...]
    gcp_ids: tuple[str, ...]
    obs_index: NDArray[np.int64]  # (K_solve,) rows of block.observations used in the solve


#: The longest time a correction group (one strip, one orbital pass) may span (s): adjacent
#: scenes of a pass are seconds apart, one orbit takes ~100 min.
MAX_GROUP_SPAN_S = 1800.0


def epoch_seconds(epoch: str) -> tuple[str, float] | None:
    """``(time scale, seconds)`` of a model's ``epoch_utc``, or None when it is not given: ISO-8601
    UTC (``2018-12-26T10:48:55.449Z``; seconds after 1970 with their fraction), or usgscsm's
    ``ET <s> s past J2000 (TDB)``. Only epochs of one time scale are compared."""
    import datetime as dt
    import re

    e = epoch.strip()
    if not e:
        return None
    m = re.fullmatch(r"ET\s+([-+0-9.eE]+)\s+s past J2000.*", e)
    if m:
        return ("ET", float(m.group(1)))
    m = re.fullmatch(
        r"(\d{4}-\d{2}-\d{2})[T ](\d{2}):(\d{2}):(\d{2}(?:\.\d+)?)\s*(Z|[+-]\d{2}:?\d{2})?", e
    )
    if not m:
        return None
    day = dt.datetime.strptime(m.group(1), "%Y-%m-%d").replace(tzinfo=dt.timezone.utc)
    secs = day.timestamp() + 3600.0 * int(m.group(2)) + 60.0 * int(m.group(3)) + float(m.group(4))
    tz = m.group(5)
    if tz and tz != "Z":
        sign = 1.0 if tz[0] == "+" else -1.0
        hh, mm = int(tz[1:3]), int(tz[-2:])
        secs -= sign * (3600.0 * hh + 60.0 * mm)
    return ("UTC", secs)


def _base_correction(
    model: PushbroomModel, cs: CorrectionSet, time_ref_s: float, time_scale_s: float
) -> PushbroomCorrection:
    """The correction the adjustment starts from: the model's own, padded to the set's orders."""
    c = model.correction
    if c.is_identity:
        return cs.base_correction(time_ref_s, time_scale_s)
    if abs(c.time_ref_s - time_ref_s) > 1e-9 or abs(c.time_scale_s - time_scale_s) > 1e-9:
        raise InvalidInputError(
            f"image {model.name!r}: its correction uses the time frame (ref {c.time_ref_s}, scale {c.time_scale_s}) s, "
            f"not its correction group's ({time_ref_s}, {time_scale_s}) s; express it in the group's frame or start from the identity"
        )
    att = c.attitude_coeffs_rad
    if att.shape[1] < cs.attitude_order + 1:
        att = np.hstack([att, np.zeros((3, cs.attitude_order + 1 - att.shape[1]))])
    return dataclasses.replace(c, attitude_coeffs_rad=att)


@dataclass(frozen=True)
class PushbroomBlock(NamedImages[PushbroomModel]):
    """Pushbroom images, ground points and their observations (see the module docstring)."""

    models: tuple[PushbroomModel, ...]
    points: GroundPoints
    observations: ImageObservations
    groups: Mapping[str, str] | None = None
    _image_index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index = index_block_images(self.models, self.points, self.observations, self.groups,
                                   table_name="groups", stems="model")  # fmt: skip
        ell = {m.ellipsoid for m in self.models}
        if len(ell) != 1:
            raise InvalidInputError(
                f"all images of a block must share one body ellipsoid, got {sorted(e.name for e in ell)}"
            )
        object.__setattr__(self, "_image_index", index)
        self._check_observations_in_image()
        self._check_domain()

    def _observed_in(self, name: str) -> NDArray[np.int64]:
        """Indices of the observations in image ``name``."""
        return np.flatnonzero(np.array([i == name for i in self.observations.image], dtype=bool))

    def _check_observations_in_image(self) -> None:
        """Observations must lie in their image (± :data:`OBSERVATION_TOLERANCE_PX`)."""
        o, tol = self.observations, OBSERVATION_TOLERANCE_PX
        for m in self.models:
            ks = self._observed_in(m.name)
            c, r = o.col[ks], o.row[ks]
            out = ~((c >= -0.5 - tol) & (c <= m.n_cols - 0.5 + tol) & (r >= -0.5 - tol) & (r <= m.n_rows - 0.5 + tol))  # fmt: skip
            if out.any():
                k = int(ks[np.flatnonzero(out)[0]])
                raise InvalidInputError(
                    f"observation of point {o.point[k]!r} in image {m.name!r} at col {o.col[k]:.3f}, row {o.row[k]:.3f} "
                    f"lies outside the image ({m.n_cols} x {m.n_rows} px: col and row in [-0.5, n - 0.5], 0-based pixel centres); "
                    f"{int(out.sum())} of the image's {ks.size} observations are outside: check the column/row order, "
                    "the pixel convention (DIMAP pixels are 1-based) and that the observation belongs to this image"
                )

    def _check_domain(self) -> None:
        """Surveyed points observed in an image must project into it through the unadjusted model.

        A point that does not project (NaN) would make every solver step invalid; one far outside
        the image is a coordinate blunder (swapped lon/lat, geoid heights, the wrong image).
        """
        p, o, has = self.points, self.observations, self.points.has_coordinates
        for m in self.models:
            j = p.index_of([o.point[k] for k in self._observed_in(m.name)])
            j = np.unique(j[has[j]])
            if j.size == 0:
                continue
            col, row = m.image_from_ground(p.lon_deg[j], p.lat_deg[j], p.h_m[j])
            mc = max(DOMAIN_MARGIN_FRACTION * m.n_cols, DOMAIN_MARGIN_MIN_PX)
            mr = max(DOMAIN_MARGIN_FRACTION * m.n_rows, DOMAIN_MARGIN_MIN_PX)
            with np.errstate(invalid="ignore"):
                ok = (np.abs(col - 0.5 * (m.n_cols - 1)) <= 0.5 * m.n_cols + mc) & (
                    np.abs(row - 0.5 * (m.n_rows - 1)) <= 0.5 * m.n_rows + mr
                )
            if ok.all():
                continue
            q = int(np.flatnonzero(~ok)[0])
            b = int(j[q])
            where = (
                f"projects through the unadjusted model to col {col[q]:.1f}, row {row[q]:.1f}, "
                f"more than {mc:.0f} px (col) / {mr:.0f} px (row) outside the image"
                if np.isfinite(col[q]) and np.isfinite(row[q])
                else "does not project into it through the unadjusted model (no image line sees it)"
            )
            more = f" ({int((~ok).sum())} such points in this image)" if (~ok).sum() > 1 else ""
            raise InvalidInputError(
                f"point {p.ids[b]!r} ({p.roles[b].value}, lon {p.lon_deg[b]:.6f}, lat {p.lat_deg[b]:.6f}, h {p.h_m[b]:.1f} m) "
                f"is observed in image {m.name!r} ({m.n_cols} x {m.n_rows} px) but {where}{more}: "
                "check the lon/lat order (lon first), that heights are ellipsoidal, the point's coordinates "
                "and that the observation belongs to this image"
            )

    @cached_property
    def frame(self) -> LocalFrame:
        """Local ENU frame (the models' ellipsoid) at the mean of the image centres' ground points.

        The height is the mean surveyed height when there are surveyed points, else 0.
        """
        has = self.points.has_coordinates
        h0 = float(np.mean(self.points.h_m[has])) if has.any() else 0.0
        cen = np.array(
            [
                m.ground_from_image_ecef([0.5 * (m.n_cols - 1)], [0.5 * (m.n_rows - 1)], [h0])[0]
                for m in self.models
            ]
        )
        ell = self.models[0].ellipsoid
        lon, lat, _ = geodetic_from_ecef(cen.mean(axis=0, keepdims=True), ell)
        return LocalFrame(float(lon[0]), float(lat[0]), h0, ell)

    @cached_property
    def intersection(self) -> IntersectionResult:
        """Forward intersection of every observed point through the unadjusted models.

        On Earth the rays are intersected through RPC00B fitted to each model (analytic
        Jacobians; fit error ~1e-3 px, irrelevant for a starting point, and much faster than the
        finite-difference intersection through the rigorous models); elsewhere through the models.
        """
        o = self.observations
        models: dict[str, SensorModel] = {m.name: m for m in self.models}
        if self.models[0].ellipsoid == WGS84:
            try:
                models = {m.name: fit_rpc(m, n_xy=11, n_h=5, check=False).rpc for m in self.models}
            except BlockgraphError:  # a model an RPC cannot follow: intersect rigorously
                models = {m.name: m for m in self.models}
        return intersect(models, o.image, o.point, o.col, o.row, sigma_px=o.sigma_px, frame=self.frame)  # fmt: skip

    def group_layout(
        self,
    ) -> tuple[tuple[str, ...], tuple[int, ...], tuple[tuple[float, float], ...]]:
        """Group names, the group of each image and each group's ``(time_ref_s, time_scale_s)``."""
        return self._layout[:3]

    @cached_property
    def _layout(
        self,
    ) -> tuple[
        tuple[str, ...], tuple[int, ...], tuple[tuple[float, float], ...], tuple[float, ...]
    ]:
        """:meth:`group_layout` and each image's :meth:`epoch_offsets_s` (the epochs parsed once)."""
        if self.groups is None:
            gnames = self.image_names
            image_group = tuple(range(len(self.models)))
        else:
            gnames = tuple(dict.fromkeys(self.groups[n] for n in self.image_names))
            image_group = tuple(gnames.index(self.groups[n]) for n in self.image_names)
        offsets = self.epoch_offsets_s(gnames, image_group)
        frames = []
        for g in range(len(gnames)):
            spans = np.array(
                [
                    np.asarray(m.image_time_span_s) + off
                    for m, q, off in zip(self.models, image_group, offsets, strict=True)
                    if q == g
                ]
            )
            t0, t1 = float(spans.min()), float(spans.max())
            frames.append((0.5 * (t0 + t1), 0.5 * (t1 - t0)))
        return gnames, image_group, tuple(frames), offsets

    def epoch_offsets_s(
        self, gnames: Sequence[str], image_group: Sequence[int]
    ) -> tuple[float, ...]:
        """Per image: its epoch minus the epoch of its group's first image (s; 0 for one-image
        groups). Raises :class:`InvalidInputError` for a group whose images' epochs cannot be
        compared (missing, unreadable or of another time scale, and not all equal) or span more
        than :data:`MAX_GROUP_SPAN_S` (scenes of different passes)."""
        offsets = [0.0] * len(self.models)
        for g, gname in enumerate(gnames):
            idx = [i for i, q in enumerate(image_group) if q == g]
            if len(idx) < 2:
                continue
            epochs = [self.models[i].epoch_utc for i in idx]
            if len(set(epochs)) == 1:
                continue  # one epoch (e.g. scenes cut from one acquisition): one time base
            parsed = [epoch_seconds(e) for e in epochs]
            if any(p is None for p in parsed) or len({p[0] for p in parsed if p is not None}) > 1:
                listed = ", ".join(
                    f"{self.models[i].name} {e!r}" for i, e in zip(idx, epochs, strict=True)
                )
                raise InvalidInputError(
                    f"correction group {gname!r}: the epochs of its images' times cannot be compared "
                    f"({listed}), so one correction polynomial in time cannot be shared; give each image "
                    "its own group (no --groups entry)"
                )
            secs = [p[1] for p in parsed if p is not None]
            t_ref = secs[0]
            span = [
                (self.models[i].image_time_span_s, t - t_ref)
                for i, t in zip(idx, secs, strict=True)
            ]
            lo = min(a[0] + off for a, off in span)
            hi = max(a[1] + off for a, off in span)
            if hi - lo > MAX_GROUP_SPAN_S:
                first, last = min(zip(secs, idx, strict=True)), max(zip(secs, idx, strict=True))
                raise InvalidInputError(
                    f"correction group {gname!r}: its images were acquired {_duration(hi - lo)} apart "
                    f"({self.models[first[1]].name} at {epochs[idx.index(first[1])]}, {self.models[last[1]].name} "
                    f"at {epochs[idx.index(last[1])]}): a group is the scenes of one strip (one orbital pass, "
                    f"at most {MAX_GROUP_SPAN_S / 60:g} min); give them separate groups in the --groups table"
                )
            for i, t in zip(idx, secs, strict=True):
                offsets[i] = t - t_ref
        return tuple(offsets)

    def problem(
        self,
        corrections: CorrectionSet | None = None,
        *,
        gcp_ids: Sequence[str] | None = None,
        default_sigma_xy_m: float = DEFAULT_GCP_SIGMA_XY_M,
        default_sigma_h_m: float = DEFAULT_GCP_SIGMA_H_M,
        prior_sigmas: Mapping[str, float] | None = None,
    ) -> tuple[PushbroomBlockProblem, PushbroomProblemInfo]:
        """The adjustment problem; ``gcp_ids`` restricts control to a subset (others become checks).

        ``prior_sigmas``: zero-mean priors (theta units) by parameter name, e.g.
        ``{"along_m": 10.0, "look_scale_ppm": 50.0}``; the key ``"attitude"`` puts one on every
        attitude coefficient (µrad).
        """
        cs = corrections or CorrectionSet()
        sp = select_solve_points(
            self.points, self.observations, self._image_index, self.frame, lambda: self.intersection,
            gcp_ids=gcp_ids, default_sigma_xy_m=default_sigma_xy_m, default_sigma_h_m=default_sigma_h_m,
        )  # fmt: skip
        gnames, image_group, tframes, offsets = self._layout
        # each image's correction frame in its own time base: the group's reference shifted by
        # the image's epoch offset (so tau is the same at the same instant in every scene)
        images = tuple(
            PushbroomImage(m, g, _base_correction(m, cs, tframes[g][0] - off, tframes[g][1]))
            for m, g, off in zip(self.models, image_group, offsets, strict=True)
        )
        obs = self.observations
        reproj = PushbroomReprojection(
            self.frame, images, len(gnames), cs, sp.image_index, sp.point_index,
            np.column_stack([obs.col[sp.obs_index], obs.row[sp.obs_index]]), obs.sigma_px[sp.obs_index],
        )  # fmt: skip
        prior = CorrectionPrior.on(len(gnames), cs, dict(prior_sigmas)) if prior_sigmas else None
        prob = PushbroomBlockProblem(
            reproj,
            gnames,
            sp.point_names,
            sp.points_enu0,
            tuple(np.zeros(cs.n_params) for _ in gnames),
            sp.gcp,
            prior,
        )
        info = PushbroomProblemInfo(
            group_names=gnames,
            image_group=image_group,
            group_time_frame_s=tframes,
            dropped_points=sp.dropped,
            gcp_ids=sp.gcp_ids,
            obs_index=sp.obs_index,
        )
        return prob, info


def _duration(s: float) -> str:
    """A readable duration: seconds, minutes, hours or days."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= 2 * size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"

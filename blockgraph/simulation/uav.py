"""UAV block generator: frame cameras on a flight plan, GPS with noise and jumps, GCPs, tie points.

The block lives in a local ENU frame (:class:`~blockgraph.frames.geodesy.LocalFrame`) at the
block centre on the terrain's mean height. Cameras fly serpentine strips at a constant height
above that mean (a real autopilot flies at a constant barometric altitude), looking down with
small random roll/pitch/yaw. Everything random comes from ``np.random.default_rng(seed)``.

Truth recorded in :class:`UavBlock`: the true cameras, the true GPS-free camera centres, the GPS
noise and jumps (outlier indices), the true ground points and the noise/blunder of every image
observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import DEG, WGS84, LocalFrame
from blockgraph.graphs.observations import PointRole
from blockgraph.sensors.frame import (
    BrownDistortion,
    FrameCamera,
    FrameIntrinsics,
    world_from_cam_nadir,
)
from blockgraph.simulation.observations import (
    ImageFootprint,
    SimulatedObservations,
    SimulatedPoints,
    add_blunders,
    concatenate_observations,
    concatenate_points,
    footprint,
    observe_points,
    sample_on_terrain,
)
from blockgraph.simulation.terrain import SyntheticTerrain, TerrainSpec, make_terrain

F64 = NDArray[np.float64]

__all__ = ["FlightPlan", "UavSpec", "UavBlock", "simulate_uav_block", "flight_plan_poses"]


@dataclass(frozen=True)
class FlightPlan:
    """A serpentine survey over a ``width_m × length_m`` rectangle centred on ``(lon0_deg, lat0_deg)``.

    Strips run along ``heading_deg`` (clockwise from north) and are stacked to its right. The image
    width (cols) lies across track. ``gsd_m`` at ``altitude_agl_m`` over the mean terrain fixes the
    focal length: ``focal_px = altitude_agl_m / gsd_m``. ``forward_overlap, side_overlap`` in [0, 1).
    Random attitude: roll/pitch ``N(0, attitude_sigma_deg²)``, yaw ``N(0, yaw_sigma_deg²)``.
    """

    lon0_deg: float = 8.55
    lat0_deg: float = 47.37
    width_m: float = 300.0
    length_m: float = 400.0
    altitude_agl_m: float = 100.0
    gsd_m: float = 0.03
    image_width_px: int = 4000
    image_height_px: int = 3000
    forward_overlap: float = 0.8
    side_overlap: float = 0.6
    heading_deg: float = 0.0
    attitude_sigma_deg: float = 2.0
    yaw_sigma_deg: float = 3.0
    distortion: BrownDistortion = field(
        default_factory=lambda: BrownDistortion(k1=-0.05, k2=0.01, p1=2e-4, p2=-1e-4)
    )

    def __post_init__(self) -> None:
        vals = [
            self.lon0_deg,
            self.lat0_deg,
            self.width_m,
            self.length_m,
            self.altitude_agl_m,
            self.gsd_m,
            self.heading_deg,
            self.attitude_sigma_deg,
            self.yaw_sigma_deg,
        ]
        if not np.isfinite(vals).all():
            raise InvalidInputError(f"FlightPlan values must be finite, got {vals}")
        if min(self.width_m, self.length_m, self.altitude_agl_m, self.gsd_m) <= 0:
            raise InvalidInputError(
                "FlightPlan width_m, length_m, altitude_agl_m and gsd_m must be positive"
            )
        if not (0 <= self.forward_overlap < 1 and 0 <= self.side_overlap < 1):
            raise InvalidInputError(
                f"FlightPlan overlaps must be in [0, 1), got {self.forward_overlap}, {self.side_overlap}"
            )
        if abs(self.lat0_deg) > 85:
            raise InvalidInputError("FlightPlan lat0_deg must be within ±85°")

    @property
    def focal_px(self) -> float:
        return self.altitude_agl_m / self.gsd_m

    @property
    def footprint_across_m(self) -> float:
        return self.image_width_px * self.gsd_m

    @property
    def footprint_along_m(self) -> float:
        return self.image_height_px * self.gsd_m


@dataclass(frozen=True)
class UavSpec:
    """Everything that defines a simulated UAV block (besides the seed).

    GPS: camera centres + ``N(0, gps_sigma_h_m²)`` per horizontal axis and ``N(0, gps_sigma_v_m²)``
    vertically; a fraction ``gps_jump_fraction`` of images gets an extra jump of ``gps_jump_m``
    in a random 3-D direction. Points: ``n_gcp`` GCP targets and ``n_check`` check points with
    survey sigmas ``gcp_sigma_xy_m, gcp_sigma_h_m`` (survey noise drawn at those sigmas), and
    ``n_tie`` tie points seen by at least ``min_tie_views`` images. Image noise ``sigma_px``;
    ``tie_blunder_fraction`` of tie points get one blunder observation of ``blunder_px`` magnitude,
    ``gcp_blunder_count`` GCPs get one blunder observation.
    """

    plan: FlightPlan = field(default_factory=FlightPlan)
    relief_m: float = 20.0
    roughness_m: float = 1.0
    terrain_spacing_m: float = 1.0
    gps_sigma_h_m: float = 1.0
    gps_sigma_v_m: float = 2.0
    gps_jump_fraction: float = 0.0
    gps_jump_m: float = 10.0
    n_gcp: int = 6
    n_check: int = 8
    gcp_sigma_xy_m: float = 0.02
    gcp_sigma_h_m: float = 0.05
    n_tie: int = 2000
    min_tie_views: int = 2
    sigma_px: float = 0.5
    tie_blunder_fraction: float = 0.0
    gcp_blunder_count: int = 0
    blunder_px: tuple[float, float] = (10.0, 50.0)
    image_margin_px: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.plan, FlightPlan):
            raise InvalidInputError("UavSpec.plan must be a FlightPlan")
        for name in (
            "gps_sigma_h_m",
            "gps_sigma_v_m",
            "gps_jump_m",
            "gcp_sigma_xy_m",
            "gcp_sigma_h_m",
            "relief_m",
            "roughness_m",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"UavSpec.{name} must be finite and >= 0, got {v}")
        if not (self.sigma_px > 0 and self.terrain_spacing_m > 0):
            raise InvalidInputError("UavSpec.sigma_px and terrain_spacing_m must be > 0")
        for name in ("gps_jump_fraction", "tie_blunder_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise InvalidInputError(f"UavSpec.{name} must be in [0, 1]")
        if (
            min(self.n_gcp, self.n_check, self.n_tie, self.gcp_blunder_count) < 0
            or self.min_tie_views < 2
        ):
            raise InvalidInputError("UavSpec counts must be >= 0 and min_tie_views >= 2")
        if self.gcp_blunder_count > self.n_gcp:
            raise InvalidInputError("UavSpec.gcp_blunder_count exceeds n_gcp")


@dataclass(frozen=True)
class UavBlock:
    """A simulated UAV block with its truth.

    ``cameras (I,)`` TRUE posed cameras (shared ``intrinsics``) named ``image_names``;
    ``gps_enu (I, 3)`` the GPS camera centres delivered (metres in ``frame``);
    ``gps_jump_enu (I, 3)`` the jump added (zero rows for normal fixes), ``gps_outlier (I,)``;
    ``points`` the ground points (ids ``gcp_###``, ``chk_###``, ``tie_#####``) and
    ``observations`` their image observations (truth, noise, blunders).
    """

    spec: UavSpec
    seed: int
    frame: LocalFrame
    terrain: SyntheticTerrain
    intrinsics: FrameIntrinsics
    cameras: tuple[FrameCamera, ...]
    gps_enu: F64
    gps_jump_enu: F64
    points: SimulatedPoints
    observations: SimulatedObservations

    def __post_init__(self) -> None:
        n = len(self.cameras)
        for name in ("gps_enu", "gps_jump_enu"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n, 3) or not np.isfinite(a).all():
                raise InvalidInputError(
                    f"UavBlock.{name} must be finite with shape ({n}, 3), got {a.shape}"
                )
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if len({c.name for c in self.cameras}) != n:
            raise InvalidInputError("UavBlock camera names must be unique")
        if self.observations.size and (
            self.observations.image_index.max() >= n
            or self.observations.point_index.max() >= self.points.size
        ):
            raise InvalidInputError("UavBlock observations index unknown images or points")

    @property
    def image_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    @property
    def centres_enu(self) -> F64:
        """TRUE camera centres ``(I, 3)`` in ``frame``."""
        return np.array([c.centre_enu for c in self.cameras])

    @property
    def gps_outlier(self) -> NDArray[np.bool_]:
        return np.any(self.gps_jump_enu != 0, axis=1)

    @property
    def points_enu(self) -> F64:
        """TRUE ground points ``(J, 3)`` in ``frame``."""
        return self.frame.enu_from_geodetic(
            self.points.lon_deg, self.points.lat_deg, self.points.h_m
        )


def flight_plan_poses(plan: FlightPlan) -> tuple[F64, F64]:
    """Nominal camera centres ``(I, 2)`` (east, north; m relative to the block centre) and headings ``(I,)`` deg.

    Strips cover the rectangle plus one extra image at each end and half a footprint of margin
    across track; odd strips fly the opposite way (serpentine).
    """
    base = plan.footprint_along_m * (1.0 - plan.forward_overlap)
    spacing = plan.footprint_across_m * (1.0 - plan.side_overlap)
    n_strips = int(np.ceil(plan.width_m / spacing)) + 1
    n_per = int(np.ceil(plan.length_m / base)) + 3
    across = (np.arange(n_strips) - 0.5 * (n_strips - 1)) * spacing
    along = (np.arange(n_per) - 0.5 * (n_per - 1)) * base
    hd = plan.heading_deg * DEG
    fwd = np.array([np.sin(hd), np.cos(hd)])
    right = np.array([np.cos(hd), -np.sin(hd)])
    xy, heading = [], []
    for s in range(n_strips):
        a = along if s % 2 == 0 else along[::-1]
        xy.append(across[s] * right[None, :] + a[:, None] * fwd[None, :])
        heading.append(np.full(n_per, plan.heading_deg + (0.0 if s % 2 == 0 else 180.0)))
    return np.concatenate(xy), np.concatenate(heading)


def _area_box(plan: FlightPlan, grow_m: float) -> ImageFootprint:
    lat = plan.lat0_deg * DEG
    m_lon = WGS84.prime_vertical_radius(lat) * np.cos(lat) * DEG
    m_lat = WGS84.meridian_radius(lat) * DEG
    half = 0.5 * np.hypot(plan.width_m, plan.length_m) + grow_m
    return ImageFootprint(
        plan.lon0_deg - half / m_lon,
        plan.lon0_deg + half / m_lon,
        plan.lat0_deg - half / m_lat,
        plan.lat0_deg + half / m_lat,
    )


def _sample_in_survey(
    plan: FlightPlan,
    frame: LocalFrame,
    terrain: SyntheticTerrain,
    n: int,
    rng: np.random.Generator,
    shrink: float = 1.0,
) -> tuple[F64, F64, F64]:
    hd = plan.heading_deg * DEG
    u = rng.uniform(-0.5, 0.5, n) * plan.width_m * shrink
    v = rng.uniform(-0.5, 0.5, n) * plan.length_m * shrink
    east = u * np.cos(hd) + v * np.sin(hd)
    north = -u * np.sin(hd) + v * np.cos(hd)
    lon, lat, _ = frame.geodetic_from_enu(np.column_stack([east, north, np.zeros(n)]))
    h = terrain.height_at(lon, lat)
    return lon, lat, h


def simulate_uav_block(spec: UavSpec | None = None, seed: int = 0) -> UavBlock:
    """Generate a UAV block from ``spec`` with ``np.random.default_rng(seed)``."""
    spec = UavSpec() if spec is None else spec
    plan = spec.plan
    rng = np.random.default_rng(seed)
    box = _area_box(plan, grow_m=plan.footprint_across_m + plan.footprint_along_m)
    tspec = TerrainSpec(box.lon_min_deg, box.lon_max_deg, box.lat_min_deg, box.lat_max_deg, base_h_m=400.0,
                        relief_m=spec.relief_m, roughness_m=spec.roughness_m, spacing_m=spec.terrain_spacing_m, n_hills=6)  # fmt: skip
    terrain = make_terrain(tspec, seed=int(rng.integers(2**31)))
    h_mean = float(np.nanmean(terrain.dem.heights_m))
    frame = LocalFrame(plan.lon0_deg, plan.lat0_deg, h_mean)
    h_lo, h_hi = terrain.height_range_m

    intr = FrameIntrinsics.ideal(
        plan.image_width_px, plan.image_height_px, plan.focal_px, plan.distortion
    )
    xy, heading = flight_plan_poses(plan)
    n_img = xy.shape[0]
    att = rng.standard_normal((n_img, 3)) * np.array(
        [plan.attitude_sigma_deg, plan.attitude_sigma_deg, plan.yaw_sigma_deg]
    )
    cameras = []
    for i in range(n_img):
        rot = world_from_cam_nadir(heading[i] + att[i, 2], roll_deg=att[i, 0], pitch_deg=att[i, 1])
        centre = np.array([xy[i, 0], xy[i, 1], plan.altitude_agl_m])
        cameras.append(
            FrameCamera(
                f"IMG_{i:04d}.JPG",
                intr,
                frame,
                rot,
                centre,
                h_min_m=h_lo - 10.0,
                h_max_m=h_hi + 10.0,
            )
        )
    centres = np.array([c.centre_enu for c in cameras])

    gps_noise = rng.standard_normal((n_img, 3)) * np.array(
        [spec.gps_sigma_h_m, spec.gps_sigma_h_m, spec.gps_sigma_v_m]
    )
    n_jump = int(round(spec.gps_jump_fraction * n_img))
    jump = np.zeros((n_img, 3))
    if n_jump:
        idx = rng.choice(n_img, n_jump, replace=False)
        d = rng.standard_normal((n_jump, 3))
        jump[idx] = spec.gps_jump_m * d / np.linalg.norm(d, axis=1, keepdims=True)
    gps_enu = centres + gps_noise + jump

    # Ground points. GCPs/checks inside the surveyed rectangle (shrunk by 10 % so they are seen
    # by several images); ties anywhere in the imaged area, kept when seen >= min_tie_views times.
    fps = [footprint(c, h_min_m=h_lo, h_max_m=h_hi) for c in cameras]
    margin = spec.image_margin_px
    gl, gb, gh = _sample_in_survey(plan, frame, terrain, spec.n_gcp + spec.n_check, rng, shrink=0.9)
    gcps = SimulatedPoints.create([f"gcp_{j:03d}" for j in range(spec.n_gcp)], PointRole.GCP, gl[: spec.n_gcp], gb[: spec.n_gcp], gh[: spec.n_gcp],
                               sigma_xy_m=spec.gcp_sigma_xy_m, sigma_h_m=spec.gcp_sigma_h_m, rng=rng)  # fmt: skip
    checks = SimulatedPoints.create([f"chk_{j:03d}" for j in range(spec.n_check)], PointRole.CHECK, gl[spec.n_gcp :], gb[spec.n_gcp :], gh[spec.n_gcp :],
                                 sigma_xy_m=spec.gcp_sigma_xy_m, sigma_h_m=spec.gcp_sigma_h_m, rng=rng)  # fmt: skip
    n_ctrl = spec.n_gcp + spec.n_check
    obs_ctrl = observe_points(
        cameras, gl, gb, gh, sigma_px=spec.sigma_px, rng=rng, footprints=fps, margin_px=margin
    )
    union = ImageFootprint(
        min(f.lon_min_deg for f in fps),
        max(f.lon_max_deg for f in fps),
        min(f.lat_min_deg for f in fps),
        max(f.lat_max_deg for f in fps),
    )
    tl, tb, th = sample_on_terrain(terrain, int(spec.n_tie * 1.6) + 100, union, rng)
    obs_tie = observe_points(
        cameras, tl, tb, th, sigma_px=spec.sigma_px, rng=rng, footprints=fps, margin_px=margin
    )
    views = obs_tie.views_per_point(tl.size)
    keep_pts = np.flatnonzero(views >= spec.min_tie_views)[: spec.n_tie]
    if keep_pts.size < spec.n_tie:
        raise InvalidInputError(
            f"UAV block: only {keep_pts.size} of {spec.n_tie} tie points are seen {spec.min_tie_views} times; enlarge the overlap"
        )
    remap = np.full(tl.size, -1)
    remap[keep_pts] = np.arange(keep_pts.size) + n_ctrl
    obs_tie = obs_tie.select(remap[obs_tie.point_index] >= 0)
    obs_tie = obs_tie.with_point_index(remap[obs_tie.point_index])
    ties = SimulatedPoints.create(
        [f"tie_{j:05d}" for j in range(keep_pts.size)],
        PointRole.TIE,
        tl[keep_pts],
        tb[keep_pts],
        th[keep_pts],
    )
    obs = concatenate_observations(obs_ctrl, obs_tie)
    n_bl = int(round(spec.tie_blunder_fraction * keep_pts.size))
    blunder_pts = (
        rng.choice(keep_pts.size, n_bl, replace=False) + n_ctrl if n_bl else np.zeros(0, int)
    )
    seen_gcps = np.unique(obs_ctrl.point_index[obs_ctrl.point_index < spec.n_gcp])
    if spec.gcp_blunder_count > seen_gcps.size:
        raise InvalidInputError(
            f"UAV block: gcp_blunder_count {spec.gcp_blunder_count} exceeds the {seen_gcps.size} GCPs seen"
        )
    if spec.gcp_blunder_count:
        blunder_pts = np.concatenate(
            [rng.choice(seen_gcps, spec.gcp_blunder_count, replace=False), blunder_pts]
        )
    obs = add_blunders(obs, blunder_pts, magnitude_px=spec.blunder_px, rng=rng)
    return UavBlock(
        spec=spec, seed=seed, frame=frame, terrain=terrain, intrinsics=intr, cameras=tuple(cameras),
        gps_enu=gps_enu, gps_jump_enu=jump, points=concatenate_points(gcps, checks, ties), observations=obs,
    )  # fmt: skip

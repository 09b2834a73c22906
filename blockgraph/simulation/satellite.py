"""Satellite blocks with known truth: ZiYuan-3-like strips of standard scenes and a Kompsat-3A-like scene.

Truth and delivery
------------------
* The TRUE geometry of every scene is a rigorous :class:`~blockgraph.sensors.pushbroom.PushbroomModel`
  on a circular orbit (:mod:`blockgraph.sensors.pushbroom.synthetic`). Image observations are
  projections of true ground points through it, plus noise.
* The DELIVERED RPC of a scene is :func:`~blockgraph.sensors.rpc.fit.fit_rpc` of a *perturbed*
  model: the true model with a :class:`~blockgraph.sensors.pushbroom.PushbroomCorrection`
  (attitude offsets and drifts, ephemeris offsets and drifts) as a vendor's navigation errors
  would give. The perturbation is continuous along a pass: each pass (orbit) has one ephemeris
  error and one attitude drift; each camera (view) has its own boresight offset; the correction
  time frame is the pass's nadir strip (``tau = ±1`` at its ends). So scenes of one strip share
  one smooth bias (the virtual-strip assumption holds), and the bias of a scene is shift + drift
  + skew (yaw), a few to ~30 px.
* The RPC bias recorded per observation is ``rpc_bias = true − rpc`` (px), i.e. the image-space
  correction an adjustment must add to the delivered RPC's projection (``measured ≈ RPC + bias``).
  Per scene, :class:`SceneTruth` also holds the least-squares affine of that field in the
  normalisation of :class:`blockgraph.factors.bias.BiasFrame` (``u = (col − col0)/scale``,
  ``v = (row − row0)/scale``, centre of the image, half its larger side) evaluated at the RPC
  projection: ``bias_col ≈ a0 + a1 u + a2 v`` and ``bias_row ≈ b0 + b1 u + b2 v``.

This module holds the block specs and the builders; the truth containers
(:class:`SatelliteBlock`, :class:`SceneTruth`, :class:`ObservationSpec`, :class:`SatelliteView`)
live in :mod:`blockgraph.simulation.satellite_block` and are re-exported here.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import PointRole
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.pushbroom import PushbroomCorrection, PushbroomModel
from blockgraph.sensors.pushbroom.synthetic import (
    AttitudeJitter,
    CircularOrbit,
    split_strip,
    synthetic_pushbroom,
)
from blockgraph.sensors.rpc.fit import fit_rpc
from blockgraph.simulation.observations import (
    ImageFootprint,
    SimulatedObservations,
    SimulatedPoints,
    add_blunders,
    concatenate_observations,
    concatenate_points,
    footprint,
    observe_points,
    predicted_visibility,
    sample_on_terrain,
)
from blockgraph.simulation.perturbation import (
    PerturbationSpec,
    affine_bias_truth,
    draw_pass_errors,
    draw_view_offset,
)
from blockgraph.simulation.satellite_block import (
    ObservationSpec,
    SatelliteBlock,
    SatelliteView,
    SceneTruth,
    rpc_bias_at_observations,
)
from blockgraph.simulation.terrain import SyntheticTerrain, TerrainSpec, make_terrain

F64 = NDArray[np.float64]

__all__ = [
    "SatelliteView",
    "PerturbationSpec",
    "ObservationSpec",
    "Zy3BlockSpec",
    "Kompsat3aSpec",
    "SceneTruth",
    "SatelliteBlock",
    "simulate_zy3_block",
    "simulate_kompsat3a_block",
    "affine_bias_truth",
]

logger = logging.getLogger(__name__)

#: Margin (px) around a scene within which its delivered RPC proposes candidate points; larger
#: than any RPC bias the perturbation specs produce (a few tens of px), so no point is missed.
_PREDICT_MARGIN_PX = 200.0


@dataclass(frozen=True)
class Zy3BlockSpec:
    """ZiYuan-3-like strips: ``scenes_per_pass`` scenes on each of ``len(scenes_per_pass)`` adjacent passes.

    505 km, 97.4° sun-synchronous descending orbits; nadir camera ``nadir_cols`` × ``nadir_gsd_m``;
    forward/backward cameras at ``±view_angle_deg`` with ``oblique_cols`` × ``oblique_gsd_m``.
    Nadir scenes have ``scene_rows`` lines and overlap by ``overlap_rows`` (oblique scenes cover the
    same ground: rows scaled by the GSD ratio). Pass k's centre line is ``k * pass_separation_m``
    east (across track) of the first; all passes start at the same along-track position.
    ``centre_lon_deg, centre_lat_deg``: centre of the first pass's strip. ``strip_products``:
    also fit one RPC per whole strip (see :meth:`SatelliteBlock.as_strip_products`).
    ``jitter_urad``: amplitude of random sinusoidal attitude jitter (0.1–2 Hz) of each pass's
    TRUE geometry, which a cubic RPC cannot follow (0 = none; 1 µrad ≈ 0.5 m ≈ 0.24 px).
    """

    centre_lon_deg: float = 110.0
    centre_lat_deg: float = 35.0
    scenes_per_pass: tuple[int, ...] = (7, 12)
    views: tuple[SatelliteView, ...] = (
        SatelliteView.FORWARD,
        SatelliteView.NADIR,
        SatelliteView.BACKWARD,
    )
    nadir_cols: int = 24000
    nadir_gsd_m: float = 2.1
    oblique_cols: int = 16384
    oblique_gsd_m: float = 3.5
    view_angle_deg: float = 22.0
    scene_rows: int = 12000
    overlap_rows: int = 400
    pass_separation_m: float = 45000.0
    altitude_m: float = 505e3
    base_h_m: float = 800.0
    relief_m: float = 1200.0
    roughness_m: float = 20.0
    terrain_spacing_m: float = 90.0
    perturbation: PerturbationSpec = field(default_factory=PerturbationSpec)
    observations: ObservationSpec = field(default_factory=lambda: ObservationSpec(n_tie=10000))
    fit_n_xy: int = 11
    fit_n_h: int = 5
    strip_products: bool = True
    jitter_urad: float = 0.0

    def __post_init__(self) -> None:
        if not self.scenes_per_pass or min(self.scenes_per_pass) < 1:
            raise InvalidInputError(
                f"Zy3BlockSpec.scenes_per_pass must hold positive counts, got {self.scenes_per_pass}"
            )
        if (
            not self.views
            or any(not isinstance(v, SatelliteView) for v in self.views)
            or len(set(self.views)) != len(self.views)
        ):
            raise InvalidInputError(
                f"Zy3BlockSpec.views must be distinct SatelliteView values, got {self.views}"
            )
        if not (0 <= self.overlap_rows < self.scene_rows):
            raise InvalidInputError(
                f"Zy3BlockSpec: need 0 <= overlap_rows < scene_rows, got {self.overlap_rows}, {self.scene_rows}"
            )
        if (
            min(self.nadir_cols, self.oblique_cols) < 2
            or min(self.nadir_gsd_m, self.oblique_gsd_m, self.altitude_m) <= 0
        ):
            raise InvalidInputError("Zy3BlockSpec camera sizes, GSDs and altitude must be positive")
        if not (np.isfinite(self.jitter_urad) and self.jitter_urad >= 0):
            raise InvalidInputError(
                f"Zy3BlockSpec.jitter_urad must be >= 0, got {self.jitter_urad}"
            )


@dataclass(frozen=True)
class Kompsat3aSpec:
    """A Kompsat-3A-like single scene: 528 km orbit, 0.55 m GSD, ``n_cols × n_rows`` pixels.

    The default perturbation gives biases of ~5–30 px (as the Kompsat-3A GCP study reports);
    ``jitter_urad`` as in :class:`Zy3BlockSpec`.
    """

    centre_lon_deg: float = 127.0
    centre_lat_deg: float = 37.5
    n_cols: int = 24000
    n_rows: int = 24000
    view_roll_deg: float = 5.0
    view_pitch_deg: float = 3.0
    base_h_m: float = 200.0
    relief_m: float = 600.0
    roughness_m: float = 10.0
    terrain_spacing_m: float = 30.0
    perturbation: PerturbationSpec = field(
        default_factory=lambda: PerturbationSpec(
            attitude_offset_urad=(8.0, 25.0),
            yaw_offset_urad=(30.0, 150.0),
            attitude_drift_urad=(1.0, 6.0),
            position_offset_m=(0.5, 4.0),
            position_drift_m=(0.2, 2.0),
        )  # fmt: skip
    )
    observations: ObservationSpec = field(
        default_factory=lambda: ObservationSpec(n_gcp=90, n_check=45, n_tie=0)
    )
    fit_n_xy: int = 11
    fit_n_h: int = 5
    jitter_urad: float = 0.0

    def __post_init__(self) -> None:
        if min(self.n_cols, self.n_rows) < 2:
            raise InvalidInputError("Kompsat3aSpec image size must be >= 2")
        if not (np.isfinite(self.jitter_urad) and self.jitter_urad >= 0):
            raise InvalidInputError(
                f"Kompsat3aSpec.jitter_urad must be >= 0, got {self.jitter_urad}"
            )


def _make_scene(name: str, strip: str, pass_index: int, view: SatelliteView, first_row: int, true_model: PushbroomModel,
                correction: PushbroomCorrection, fit_extent_h: tuple[float, float], h_mean: float, n_xy: int | tuple[int, int], n_h: int) -> SceneTruth:  # fmt: skip
    perturbed = true_model.with_correction(correction)
    e = true_model.extent()
    ext = ImageExtent(e.col_min, e.col_max, e.row_min, e.row_max, fit_extent_h[0], fit_extent_h[1])
    fit = fit_rpc(perturbed, extent=ext, n_xy=n_xy, n_h=n_h, name=name)
    logger.debug(
        "scene %s: RPC fit check RMS %.2e px, max %.2e px", name, fit.check_rms_px, fit.check_max_px
    )
    a, b, res, mean = affine_bias_truth(true_model, fit.rpc, h_mean)
    return SceneTruth(
        name,
        strip,
        pass_index,
        view,
        first_row,
        true_model,
        perturbed,
        fit.rpc,
        fit,
        a,
        b,
        res,
        mean,
    )


def _assemble(spec: Zy3BlockSpec | Kompsat3aSpec, seed: int, rng: np.random.Generator, terrain: SyntheticTerrain,
              scenes: list[SceneTruth], corrections: dict[str, PushbroomCorrection]) -> SatelliteBlock:  # fmt: skip
    o = spec.observations
    models = [s.true_model for s in scenes]
    rpcs = [s.rpc for s in scenes]
    h_lo, h_hi = terrain.height_range_m
    fps = [footprint(m, h_min_m=h_lo, h_max_m=h_hi) for m in models]
    union = ImageFootprint(
        min(f.lon_min_deg for f in fps),
        max(f.lon_max_deg for f in fps),
        min(f.lat_min_deg for f in fps),
        max(f.lat_max_deg for f in fps),
    )
    margin = o.image_margin_px

    def visible(
        n_want: int, min_views: int, oversample: float
    ) -> tuple[F64, F64, F64, SimulatedObservations]:
        """``n_want`` random terrain points seen by >= ``min_views`` images, and their observations."""
        n_try = int(n_want * oversample) + 50
        for _ in range(6):  # grow the sample until enough points are visible
            lon, lat, h = sample_on_terrain(terrain, n_try, union, rng)
            # Candidates from the delivered RPCs (fast); the TRUE models decide visibility.
            pred = predicted_visibility(
                rpcs, lon, lat, h, margin_px=_PREDICT_MARGIN_PX, footprints=fps
            )
            likely = np.sum(pred, axis=0) >= min_views
            lon, lat, h = lon[likely], lat[likely], h[likely]
            pred = [m[likely] for m in pred]
            obs = observe_points(
                models,
                lon,
                lat,
                h,
                sigma_px=o.sigma_px,
                rng=rng,
                footprints=fps,
                candidates=pred,
                margin_px=margin,
            )
            keep = np.flatnonzero(obs.views_per_point(lon.size) >= min_views)
            if keep.size >= n_want:
                break
            n_try = int(n_try * 1.3 * n_want / max(keep.size, 1)) + 50
        else:
            raise InvalidInputError(
                f"satellite block: only {keep.size} of {n_want} points are seen by {min_views} image(s); increase overlap or lower the count"
            )
        keep = keep[:n_want]
        remap = np.full(lon.size, -1)
        remap[keep] = np.arange(keep.size)
        obs = obs.select(remap[obs.point_index] >= 0)
        obs = obs.with_point_index(remap[obs.point_index])
        return lon[keep], lat[keep], h[keep], obs

    n_ctrl = o.n_gcp + o.n_check
    parts_pts, parts_obs = [], []
    if n_ctrl:
        lon, lat, h, obs_c = visible(n_ctrl, 1, 1.5 if len(scenes) > 1 else 1.1)
        parts_pts.append(SimulatedPoints.create([f"gcp_{j:04d}" for j in range(o.n_gcp)], PointRole.GCP, lon[: o.n_gcp], lat[: o.n_gcp], h[: o.n_gcp],
                                                sigma_xy_m=o.gcp_sigma_xy_m, sigma_h_m=o.gcp_sigma_h_m, rng=rng))  # fmt: skip
        parts_pts.append(SimulatedPoints.create([f"chk_{j:04d}" for j in range(o.n_check)], PointRole.CHECK, lon[o.n_gcp :], lat[o.n_gcp :], h[o.n_gcp :],
                                                sigma_xy_m=o.gcp_sigma_xy_m, sigma_h_m=o.gcp_sigma_h_m, rng=rng))  # fmt: skip
        parts_obs.append(obs_c)
    if o.n_tie:
        if len(scenes) < 2:
            raise InvalidInputError("satellite block: tie points need at least two images")
        lon, lat, h, obs_t = visible(o.n_tie, o.min_tie_views, 4.0)
        parts_pts.append(
            SimulatedPoints.create(
                [f"tie_{j:05d}" for j in range(o.n_tie)], PointRole.TIE, lon, lat, h
            )
        )
        parts_obs.append(obs_t.with_point_index(obs_t.point_index + n_ctrl))
    if not parts_pts:
        raise InvalidInputError("satellite block: no points requested")
    points = concatenate_points(*parts_pts)
    obs = concatenate_observations(*parts_obs)
    n_bl = int(round(o.tie_blunder_fraction * o.n_tie))
    blunder_pts = rng.choice(o.n_tie, n_bl, replace=False) + n_ctrl if n_bl else np.zeros(0, int)
    if o.gcp_blunder_count:
        blunder_pts = np.concatenate(
            [rng.choice(o.n_gcp, o.gcp_blunder_count, replace=False), blunder_pts]
        )
    obs = add_blunders(obs, blunder_pts, magnitude_px=o.blunder_px, rng=rng)
    bias_c, bias_r = rpc_bias_at_observations(scenes, points, obs)
    return SatelliteBlock(
        spec, seed, terrain, tuple(scenes), points, obs, bias_c, bias_r, corrections
    )


def _terrain_for(
    rng: np.random.Generator,
    box: ImageFootprint,
    base_h_m: float,
    relief_m: float,
    roughness_m: float,
    spacing_m: float,
) -> SyntheticTerrain:
    spec = TerrainSpec(
        box.lon_min_deg,
        box.lon_max_deg,
        box.lat_min_deg,
        box.lat_max_deg,
        base_h_m=base_h_m,
        relief_m=relief_m,
        roughness_m=roughness_m,
        spacing_m=spacing_m,
    )
    return make_terrain(spec, seed=int(rng.integers(2**31)))


def _union_box(models: list[PushbroomModel], h_m: float, grow: float = 0.05) -> ImageFootprint:
    fps = [footprint(m, h_min_m=h_m - 1500.0, h_max_m=h_m + 2500.0, margin=grow) for m in models]
    return ImageFootprint(
        min(f.lon_min_deg for f in fps),
        max(f.lon_max_deg for f in fps),
        min(f.lat_min_deg for f in fps),
        max(f.lat_max_deg for f in fps),
    )


def simulate_zy3_block(spec: Zy3BlockSpec | None = None, seed: int = 0) -> SatelliteBlock:
    """Generate ZiYuan-3-like strips of standard scenes (default: passes of 7 and 12 triplet scenes).

    Scene names ``zy3_p{pass}_{view}_s{k:02d}``; strips ``zy3_p{pass}_{view}``.
    """
    spec = Zy3BlockSpec() if spec is None else spec
    rng = np.random.default_rng(seed)
    step = spec.scene_rows - spec.overlap_rows
    # Along-track direction from a short provisional nadir strip at the block centre.
    orbit0 = CircularOrbit.over(
        spec.centre_lon_deg, spec.centre_lat_deg, spec.altitude_m, 97.4, True
    )
    probe = synthetic_pushbroom(
        orbit0,
        lon_deg=spec.centre_lon_deg,
        lat_deg=spec.centre_lat_deg,
        h_m=spec.base_h_m,
        n_cols=spec.nadir_cols,
        n_rows=1001,
        gsd_m=spec.nadir_gsd_m,
        name="probe",
    )
    frame = LocalFrame(spec.centre_lon_deg, spec.centre_lat_deg, spec.base_h_m)
    lon_a, lat_a = probe.ground_from_image(
        [0.5 * (spec.nadir_cols - 1)] * 2, [0.0, 1000.0], spec.base_h_m
    )
    p = frame.enu_from_geodetic(lon_a, lat_a, spec.base_h_m)
    along = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    across = np.array([along[1], -along[0], 0.0])  # to the right of the flight direction
    if across[0] < 0:
        across = -across  # passes stack eastwards
    first_len_m = (spec.scenes_per_pass[0] * step + spec.overlap_rows) * spec.nadir_gsd_m
    scenes: list[SceneTruth] = []
    corrections: dict[str, PushbroomCorrection] = {}
    strip_models: list[tuple[int, SatelliteView, PushbroomModel, int]] = []
    for k, n_sc in enumerate(spec.scenes_per_pass):
        n_rows_nad = n_sc * step + spec.overlap_rows
        # All passes start level with the first: shift the centre along track by the length difference.
        shift_m = 0.5 * (n_rows_nad * spec.nadir_gsd_m - first_len_m)
        centre = k * spec.pass_separation_m * across + shift_m * along
        clon, clat, _ = frame.geodetic_from_enu(centre[None, :])
        clon_deg, clat_deg = float(clon[0]), float(clat[0])
        orbit = CircularOrbit.over(clon_deg, clat_deg, spec.altitude_m, 97.4, True)
        jitter = (
            AttitudeJitter.random(rng, amplitude_rad=spec.jitter_urad * 1e-6)
            if spec.jitter_urad > 0
            else None
        )
        for view in spec.views:
            oblique = view is not SatelliteView.NADIR
            gsd = spec.oblique_gsd_m if oblique else spec.nadir_gsd_m
            ratio = spec.nadir_gsd_m / gsd
            pitch = {
                SatelliteView.FORWARD: spec.view_angle_deg,
                SatelliteView.NADIR: 0.0,
                SatelliteView.BACKWARD: -spec.view_angle_deg,
            }[view]
            sc_rows, ov_rows = (
                int(round(spec.scene_rows * ratio)),
                int(round(spec.overlap_rows * ratio)),
            )
            n_rows = n_sc * (sc_rows - ov_rows) + ov_rows
            strip = synthetic_pushbroom(orbit, lon_deg=clon_deg, lat_deg=clat_deg, h_m=spec.base_h_m, n_cols=spec.oblique_cols if oblique else spec.nadir_cols,
                                        n_rows=n_rows, gsd_m=gsd, view_pitch_deg=pitch, jitter=jitter, name=f"zy3_p{k}_{view.value}")  # fmt: skip
            strip_models.append((k, view, strip, sc_rows - ov_rows))
    box = _union_box([m for _, _, m, _ in strip_models], spec.base_h_m)
    terrain = _terrain_for(
        rng, box, spec.base_h_m, spec.relief_m, spec.roughness_m, spec.terrain_spacing_m
    )
    h_lo, h_hi = terrain.height_range_m
    fit_h = (h_lo - 200.0, h_hi + 200.0)
    h_mean = float(np.nanmean(terrain.dem.heights_m))
    pass_terms: dict[int, tuple[F64, F64, float, float]] = {}
    for k, view, strip, step_rows in strip_models:
        if k not in pass_terms:
            nadir = (
                next(m for kk, v, m, _ in strip_models if kk == k and v is SatelliteView.NADIR)
                if SatelliteView.NADIR in spec.views
                else strip
            )
            t0, t1 = nadir.image_time_span_s
            att, pos = draw_pass_errors(rng, spec.perturbation, 0.5 * (t0 + t1), 0.5 * (t1 - t0))
            pass_terms[k] = (att, pos, 0.5 * (t0 + t1), 0.5 * (t1 - t0))
        att, pos, t_ref, t_scale = pass_terms[k]
        att = att.copy()
        att[:, 0] += draw_view_offset(rng, spec.perturbation)
        corr = PushbroomCorrection(att, pos, 0.0, t_ref, t_scale)
        corrections[strip.name] = corr
        sc_rows = strip.n_rows - (spec.scenes_per_pass[k] - 1) * step_rows
        for idx, scene in enumerate(split_strip(strip, sc_rows, sc_rows - step_rows)):
            scenes.append(
                _make_scene(
                    scene.name,
                    strip.name,
                    k,
                    view,
                    idx * step_rows,
                    scene,
                    corr,
                    fit_h,
                    h_mean,
                    spec.fit_n_xy,
                    spec.fit_n_h,
                )
            )
    block = _assemble(spec, seed, rng, terrain, scenes, corrections)
    if not spec.strip_products:
        return block
    products = []
    for k, view, strip, _ in strip_models:
        n_row_nodes = max(spec.fit_n_xy, int(np.ceil(spec.fit_n_xy * strip.n_rows / strip.n_cols)))
        products.append(
            _make_scene(
                strip.name,
                strip.name,
                k,
                view,
                0,
                strip,
                corrections[strip.name],
                fit_h,
                h_mean,
                (spec.fit_n_xy, n_row_nodes),
                spec.fit_n_h,
            )
        )
    return dataclasses.replace(block, strip_products=tuple(products))


def simulate_kompsat3a_block(spec: Kompsat3aSpec | None = None, seed: int = 0) -> SatelliteBlock:
    """Generate a Kompsat-3A-like single scene with dense GCPs and check points (name ``k3a``)."""
    spec = Kompsat3aSpec() if spec is None else spec
    rng = np.random.default_rng(seed)
    orbit = CircularOrbit.over(spec.centre_lon_deg, spec.centre_lat_deg, 528e3, 97.5, True)
    jitter = (
        AttitudeJitter.random(rng, amplitude_rad=spec.jitter_urad * 1e-6)
        if spec.jitter_urad > 0
        else None
    )
    model = synthetic_pushbroom(orbit, lon_deg=spec.centre_lon_deg, lat_deg=spec.centre_lat_deg, h_m=spec.base_h_m, n_cols=spec.n_cols, n_rows=spec.n_rows,
                                gsd_m=0.55, detector_pitch_m=8.75e-6, view_pitch_deg=spec.view_pitch_deg, view_roll_deg=spec.view_roll_deg, jitter=jitter, name="k3a")  # fmt: skip
    terrain = _terrain_for(
        rng,
        _union_box([model], spec.base_h_m),
        spec.base_h_m,
        spec.relief_m,
        spec.roughness_m,
        spec.terrain_spacing_m,
    )
    h_lo, h_hi = terrain.height_range_m
    t0, t1 = model.image_time_span_s
    att, pos = draw_pass_errors(rng, spec.perturbation, 0.5 * (t0 + t1), 0.5 * (t1 - t0))
    att[:, 0] += draw_view_offset(rng, spec.perturbation)
    corr = PushbroomCorrection(att, pos, 0.0, 0.5 * (t0 + t1), 0.5 * (t1 - t0))
    scene = _make_scene(
        "k3a",
        "k3a",
        0,
        SatelliteView.NADIR,
        0,
        model,
        corr,
        (h_lo - 200.0, h_hi + 200.0),
        float(np.nanmean(terrain.dem.heights_m)),
        spec.fit_n_xy,
        spec.fit_n_h,
    )
    return _assemble(spec, seed, rng, terrain, [scene], {"k3a": corr})

"""Simulated pushbroom blocks with known truth (shared by tests/pushbroom and benchmarks/pushbroom_*).

The *nominal* models are what the adjustment is given; the *truth* models (nominal with a known
correction, or with drifting/jittering attitude) generate the observations. Ground points are
localised through the truth on a smooth terrain, projected into every image through the truth,
and perturbed by image noise; surveyed coordinates of GCPs and check points get survey noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from blockgraph.frames.geodesy import geodetic_from_ecef
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.pushbroom_block import PushbroomBlock
from blockgraph.sensors.pushbroom import OrbitalAttitude, PushbroomModel
from blockgraph.sensors.pushbroom.synthetic import (
    AttitudeJitter,
    CircularOrbit,
    synthetic_pushbroom,
    zy3_like_triplet,
)

F64 = NDArray[np.float64]


def terrain_h(lon: F64, lat: F64, lon0: float, lat0: float, relief_m: float) -> F64:
    """A smooth hilly terrain (m) around ``(lon0, lat0)``."""
    x, y = (lon - lon0) * 200.0, (lat - lat0) * 200.0
    return relief_m * (0.5 + 0.3 * np.sin(x) * np.cos(0.7 * y) + 0.2 * np.cos(1.3 * x + 0.4 * y))


@dataclass(frozen=True)
class SimBlock:
    block: PushbroomBlock
    truth: dict[str, PushbroomModel]
    survey_sigma_xy_m: float
    survey_sigma_h_m: float
    true_lonlath: F64  # (N, 3) true coordinates of block.points (before survey noise)


def localise(
    model: PushbroomModel, col: F64, row: F64, lon0: float, lat0: float, relief_m: float
) -> tuple[F64, F64, F64]:
    """Localise image points on the terrain (fixed-point iterations on the height)."""
    h = np.full(col.shape, 0.5 * relief_m)
    for _ in range(30):
        lon, lat = model.ground_from_image(col, row, h)
        h_new = terrain_h(lon, lat, lon0, lat0, relief_m)
        if np.max(np.abs(h_new - h)) < 1e-4:
            break
        h = h_new
    return lon, lat, h


def grid_uv(model: PushbroomModel, n_col: int, n_row: int, margin: float = 0.04) -> tuple[F64, F64]:
    c = np.linspace(margin, 1 - margin, n_col) * (model.n_cols - 1)
    r = np.linspace(margin, 1 - margin, n_row) * (model.n_rows - 1)
    cc, rr = np.meshgrid(c, r)
    return cc.ravel(), rr.ravel()


def simulate(
    nominal: Sequence[PushbroomModel],
    truth: Sequence[PushbroomModel],
    rng: np.random.Generator,
    *,
    gcp_uv: tuple[F64, F64] | None = None,
    check_uv: tuple[F64, F64] | None = None,
    n_ties: int = 0,
    reference: int = 0,
    image_sigma_px: float = 0.3,
    survey_sigma_xy_m: float = 0.2,
    survey_sigma_h_m: float = 0.3,
    relief_m: float = 800.0,
    groups: dict[str, str] | None = None,
    reference_model: PushbroomModel | None = None,
    tie_uv: tuple[F64, F64] | None = None,
) -> SimBlock:
    """A block: GCPs and check points at image points ``(col, row)`` of ``truth[reference]`` (or
    of ``reference_model``, e.g. the whole strip of the scenes), ``n_ties`` random tie points and
    ties at ``tie_uv``; every point projected into every image that sees it."""
    ref = truth[reference] if reference_model is None else reference_model
    cen = ref.ground_from_image_ecef([0.5 * (ref.n_cols - 1)], [0.5 * (ref.n_rows - 1)], [0.0])
    lon0, lat0, _ = geodetic_from_ecef(cen, ref.ellipsoid)
    ids, roles, lon_l, lat_l, h_l = [], [], [], [], []

    def add(uv: tuple[F64, F64] | None, role: PointRole, prefix: str) -> None:
        if uv is None or len(uv[0]) == 0:
            return
        lon, lat, h = localise(
            ref,
            np.asarray(uv[0], float),
            np.asarray(uv[1], float),
            float(lon0[0]),
            float(lat0[0]),
            relief_m,
        )
        for k in range(lon.size):
            ids.append(f"{prefix}{k}")
            roles.append(role)
        lon_l.append(lon), lat_l.append(lat), h_l.append(h)

    add(gcp_uv, PointRole.GCP, "g")
    add(check_uv, PointRole.CHECK, "c")
    if n_ties:
        add(
            (rng.uniform(0, ref.n_cols - 1, n_ties), rng.uniform(0, ref.n_rows - 1, n_ties)),
            PointRole.TIE,
            "t",
        )
    add(tie_uv, PointRole.TIE, "u")
    lon, lat, h = np.concatenate(lon_l), np.concatenate(lat_l), np.concatenate(h_l)
    img, pt, cols, rows = [], [], [], []
    for m in truth:
        c, r = m.image_from_ground(lon, lat, h)
        inside = np.isfinite(c) & (c > 0) & (c < m.n_cols - 1) & (r > 0) & (r < m.n_rows - 1)
        for j in np.flatnonzero(inside):
            img.append(m.name)
            pt.append(ids[j])
        cols.append(c[inside] + rng.normal(0, image_sigma_px, inside.sum()))
        rows.append(r[inside] + rng.normal(0, image_sigma_px, inside.sum()))
    obs = ImageObservations(
        tuple(img),
        tuple(pt),
        np.concatenate(cols),
        np.concatenate(rows),
        np.full(len(img), image_sigma_px),
    )
    surveyed = np.array([r is not PointRole.TIE for r in roles])
    # survey noise in metres: east/north via the local radius
    rad = 6378137.0 if ref.ellipsoid.a_m > 6e6 else ref.ellipsoid.a_m
    n = lon.size
    de = rng.normal(0, survey_sigma_xy_m, n)
    dn = rng.normal(0, survey_sigma_xy_m, n)
    dh = rng.normal(0, survey_sigma_h_m, n)
    lon_s = lon + np.degrees(de / (rad * np.cos(np.radians(lat))))
    lat_s = lat + np.degrees(dn / rad)
    h_s = h + dh
    nan = np.full(n, np.nan)
    pts = GroundPoints(
        tuple(ids),
        tuple(roles),
        np.where(surveyed, lon_s, nan),
        np.where(surveyed, lat_s, nan),
        np.where(surveyed, h_s, nan),
        np.where(surveyed, survey_sigma_xy_m, nan),
        np.where(surveyed, survey_sigma_h_m, nan),
    )
    block = PushbroomBlock(tuple(nominal), pts, obs, groups)
    return SimBlock(
        block,
        {m.name: m for m in truth},
        survey_sigma_xy_m,
        survey_sigma_h_m,
        np.column_stack([lon, lat, h]),
    )


def small_triplet(
    n_rows: int = 6000, n_cols: int = 4000, jitter: AttitudeJitter | None = None
) -> dict[str, PushbroomModel]:
    """A ZY-3-like triplet, smaller (fast tests)."""
    return zy3_like_triplet(110.0, 35.0, n_rows=n_rows, n_cols=n_cols, jitter=jitter)


def with_true_attitude(
    model: PushbroomModel, drift_rad: F64, jitter: AttitudeJitter | None = None
) -> PushbroomModel:
    """The same model whose orbital attitude gains polynomial terms ``drift_rad (3, K)`` (in the
    image's normalised time: ``tau`` over its half duration) and jitter."""
    att = model.attitude
    if not isinstance(att, OrbitalAttitude):
        raise TypeError("with_true_attitude needs an OrbitalAttitude model")
    t0, t1 = model.image_time_span_s
    tref, tscale = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
    # re-express the nominal polynomial in the image's time frame, then add the drift
    k = max(att.rpy_coeffs_rad.shape[1], drift_rad.shape[1])
    tau_grid = np.linspace(-1, 1, 2 * k + 3)
    t_grid = tref + tscale * tau_grid
    nominal = (
        att.rpy_at(t_grid)
        if att.jitter_frequency_hz.size == 0
        else replace(
            att,
            jitter_amplitude_rad=np.zeros((0, 3)),
            jitter_frequency_hz=np.zeros(0),
            jitter_phase_rad=np.zeros((0, 3)),
        ).rpy_at(t_grid)
    )
    v = np.vander(tau_grid, k, increasing=True)
    coeffs = np.linalg.lstsq(v, nominal.T, rcond=None)[0].T
    coeffs[:, : drift_rad.shape[1]] += drift_rad
    if jitter is None:
        return replace(model, attitude=OrbitalAttitude(coeffs, tref, tscale))
    return replace(
        model,
        attitude=OrbitalAttitude(
            coeffs,
            tref,
            tscale,
            jitter.amplitude_rad,
            jitter.frequency_hz,
            jitter.phase_rad + 2 * np.pi * jitter.frequency_hz[:, None] * (tref - att.time_ref_s),
        ),
    )


def truth_error_px(models: dict, sim: SimBlock, ids: set[str]) -> float:
    """RMS over check observations of |adjusted(true point) - truth(true point)| (px)."""
    pts = sim.block.points
    o = sim.block.observations
    sq = []
    for name, m in models.items():
        ks = [k for k in range(len(o)) if o.image[k] == name and o.point[k] in ids]
        j = pts.index_of([o.point[k] for k in ks])
        ll = sim.true_lonlath[j]
        c, r = m.image_from_ground(ll[:, 0], ll[:, 1], ll[:, 2])
        ct, rt = sim.truth[name].image_from_ground(ll[:, 0], ll[:, 1], ll[:, 2])
        sq.append((c - ct) ** 2 + (r - rt) ** 2)
    return float(np.sqrt(np.mean(np.concatenate(sq))))


def long_strip() -> PushbroomModel:
    """A 5000 × 20000 px synthetic strip, 2.1 m GSD, 505 km sun-synchronous orbit, at 20°E 45°N."""
    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    return synthetic_pushbroom(
        orbit, lon_deg=20.0, lat_deg=45.0, n_cols=5000, n_rows=20000, gsd_m=2.1, name="strip"
    )


def offset_block(strip: PushbroomModel, seed: int = 21) -> SimBlock:
    """``strip`` with true roll/pitch/yaw offsets 20/-10/30 µrad: 24 GCPs on a 4 × 6 grid, 9 check
    points on a 3 × 3 grid."""
    rng = np.random.default_rng(seed)
    base = strip.identity_correction(0, 0)
    v = base.to_vector()
    v[:3] = [20e-6, -10e-6, 30e-6]
    truth = strip.with_correction(base.with_vector(v))
    return simulate([strip], [truth], rng, gcp_uv=grid_uv(strip, 4, 6), check_uv=grid_uv(strip, 3, 3, 0.2))  # fmt: skip

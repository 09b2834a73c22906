"""Realistic synthetic pushbroom models from orbit parameters (the simulator's ground truth).

A :class:`CircularOrbit` is a Keplerian circular orbit in an inertial frame that coincides with
ECEF at ``t = 0`` (Greenwich sidereal angle ``omega_earth * t``), so its ECEF states include the
Earth's rotation. :func:`synthetic_pushbroom` builds a :class:`PushbroomModel` on such an orbit:
a straight CCD line (:class:`LinearArrayDetector`, focal length from the nadir GSD), attitude as
roll/pitch/yaw in the orbital frame (:class:`OrbitalAttitude`, pitch > 0 looks forward) with
optional drift polynomials and sinusoidal jitter, Hermite-interpolated ephemeris sampled every
``ephemeris_step_s``; the line-time window is centred on the time at which the centre detector
sees the target, and the roll is trimmed (by a few hundredths of a degree: the ground track
curves under the Earth's rotation) so that the target lies exactly at the image centre.

Strips: all views of one pass share the orbit. :func:`synthetic_pushbroom` with many rows makes
a long strip; :func:`split_strip` cuts it into consecutive overlapping scenes (same orbit, same
attitude law, consecutive line-time windows) — the ZiYuan-3 product layout.

Example::

    from blockgraph.sensors.pushbroom.synthetic import (
        CircularOrbit, kompsat3a_like_scene, split_strip, synthetic_pushbroom, zy3_like_triplet)

    orbit = CircularOrbit.over(lon_deg=110.0, lat_deg=35.0, altitude_m=505e3, inclination_deg=97.4)
    views = {
        name: synthetic_pushbroom(orbit, lon_deg=110.0, lat_deg=35.0, n_cols=8000, n_rows=40000,
                                  gsd_m=2.1, view_pitch_deg=pitch, name=f"zy3_{name}")
        for name, pitch in (("fwd", 22.0), ("nad", 0.0), ("bwd", -22.0))
    }
    scenes = split_strip(views["nad"], scene_rows=12000, overlap_rows=500)   # 3 scenes
    col, row = scenes[1].image_from_ground([110.0], [35.0], [800.0])
    lon, lat = scenes[1].ground_from_image(col, row, [800.0])

    k3a = kompsat3a_like_scene(lon_deg=127.0, lat_deg=37.5)                  # 24000 x 24000, 0.55 m
    triplet = zy3_like_triplet(lon_deg=110.0, lat_deg=35.0)                  # {"fwd", "nad", "bwd"}

Perturbed models for simulation: ``model.with_correction(PushbroomCorrection(...))`` (see
:mod:`blockgraph.sensors.pushbroom.correction`); the truth is the uncorrected model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import WGS84, Ellipsoid, ecef_from_geodetic
from blockgraph.sensors.pushbroom.attitude import OrbitalAttitude
from blockgraph.sensors.pushbroom.detector import LinearArrayDetector
from blockgraph.sensors.pushbroom.ephemeris import Ephemeris, EphemerisInterpolation
from blockgraph.sensors.pushbroom.model import PushbroomModel
from blockgraph.sensors.pushbroom.time import LinearLineTime

F64 = NDArray[np.float64]
DEG = np.pi / 180.0

__all__ = [
    "EARTH_GM_M3_S2",
    "EARTH_ROTATION_RAD_S",
    "CircularOrbit",
    "AttitudeJitter",
    "synthetic_pushbroom",
    "split_strip",
    "zy3_like_triplet",
    "kompsat3a_like_scene",
]

EARTH_GM_M3_S2 = 3.986004418e14
EARTH_ROTATION_RAD_S = 7.2921150e-5


@dataclass(frozen=True)
class CircularOrbit:
    """A circular orbit: radius, inclination, right ascension of the node, argument of latitude at t=0.

    ``radius_m`` from the body centre; angles in degrees; ``gm_m3_s2`` and ``rotation_rad_s``
    of the central body (Earth by default).
    """

    radius_m: float
    inclination_deg: float
    raan_deg: float
    arg_lat0_deg: float
    gm_m3_s2: float = EARTH_GM_M3_S2
    rotation_rad_s: float = EARTH_ROTATION_RAD_S

    def __post_init__(self) -> None:
        vals = [
            self.radius_m,
            self.inclination_deg,
            self.raan_deg,
            self.arg_lat0_deg,
            self.gm_m3_s2,
            self.rotation_rad_s,
        ]
        if not np.isfinite(vals).all() or self.radius_m <= 0 or self.gm_m3_s2 <= 0:
            raise InvalidInputError(
                f"CircularOrbit: parameters must be finite with positive radius and GM, got {vals}"
            )

    @classmethod
    def over(
        cls,
        lon_deg: float,
        lat_deg: float,
        altitude_m: float = 505e3,
        inclination_deg: float = 97.4,
        descending: bool = True,
        ellipsoid: Ellipsoid = WGS84,
    ) -> CircularOrbit:
        """The orbit whose sub-satellite point at ``t = 0`` is ``(lon, lat)``, ``altitude_m`` above it."""
        p = ecef_from_geodetic(lon_deg, lat_deg, 0.0, ellipsoid)
        r_ground = float(np.linalg.norm(p))
        lat_c = np.arcsin(p[2] / r_ground)
        inc = inclination_deg * DEG
        s = np.sin(lat_c) / np.sin(inc)
        if abs(s) > 1:
            raise InvalidInputError(
                f"CircularOrbit.over: latitude {lat_deg} is not reached by an orbit of inclination {inclination_deg} deg"
            )
        u0 = np.arcsin(s)
        if descending:
            u0 = np.pi - u0
        lon = np.arctan2(p[1], p[0])
        raan = lon - np.arctan2(np.cos(inc) * np.sin(u0), np.cos(u0))
        return cls(
            r_ground + altitude_m, float(inclination_deg), float(raan / DEG), float(u0 / DEG)
        )

    @property
    def mean_motion_rad_s(self) -> float:
        return float(np.sqrt(self.gm_m3_s2 / self.radius_m**3))

    def state_ecef(self, time_s: ArrayLike) -> tuple[F64, F64]:
        """ECEF positions ``(N,3)`` m and velocities ``(N,3)`` m/s at times ``(N,)``."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        n = self.mean_motion_rad_s
        u = self.arg_lat0_deg * DEG + n * t
        om, inc, r = self.raan_deg * DEG, self.inclination_deg * DEG, self.radius_m
        co, so, ci, si = np.cos(om), np.sin(om), np.cos(inc), np.sin(inc)
        cu, su = np.cos(u), np.sin(u)
        p_eci = r * np.stack([co * cu - so * su * ci, so * cu + co * su * ci, su * si], axis=-1)
        v_eci = (
            r * n * np.stack([-co * su - so * cu * ci, -so * su + co * cu * ci, cu * si], axis=-1)
        )
        th = self.rotation_rad_s * t
        ct, st = np.cos(th), np.sin(th)
        # ECEF = Rz(-theta) ECI
        p = np.stack(
            [
                ct * p_eci[:, 0] + st * p_eci[:, 1],
                -st * p_eci[:, 0] + ct * p_eci[:, 1],
                p_eci[:, 2],
            ],
            axis=-1,
        )
        v_rot = np.stack(
            [
                ct * v_eci[:, 0] + st * v_eci[:, 1],
                -st * v_eci[:, 0] + ct * v_eci[:, 1],
                v_eci[:, 2],
            ],
            axis=-1,
        )
        w = np.array([0.0, 0.0, self.rotation_rad_s])
        v = v_rot - np.cross(w, p)
        return p, v

    def ephemeris(self, t_start_s: float, t_end_s: float, step_s: float = 1.0) -> Ephemeris:
        """Hermite ephemeris sampled every ``step_s`` over ``[t_start_s, t_end_s]`` (end included)."""
        k = int(np.ceil((t_end_s - t_start_s) / step_s)) + 1
        t = np.asarray(t_start_s + step_s * np.arange(max(k, 2)), dtype=float)
        p, v = self.state_ecef(t)
        return Ephemeris(t, p, v, EphemerisInterpolation.HERMITE)


@dataclass(frozen=True)
class AttitudeJitter:
    """Sinusoidal attitude jitter: ``amplitude_rad (J,3)`` (roll, pitch, yaw), ``frequency_hz (J,)``, ``phase_rad (J,3)``."""

    amplitude_rad: F64
    frequency_hz: F64
    phase_rad: F64

    def __post_init__(self) -> None:
        a = np.asarray(self.amplitude_rad, dtype=float).reshape(-1, 3)
        f = np.asarray(self.frequency_hz, dtype=float).reshape(-1)
        ph = np.asarray(self.phase_rad, dtype=float).reshape(-1, 3)
        if not (a.shape[0] == f.size == ph.shape[0]) or not (
            np.isfinite(a).all() and np.isfinite(f).all() and np.isfinite(ph).all()
        ):
            raise InvalidInputError(
                f"AttitudeJitter: need finite arrays of shapes (J,3), (J,), (J,3); got {a.shape}, {f.shape}, {ph.shape}"
            )
        object.__setattr__(self, "amplitude_rad", a)
        object.__setattr__(self, "frequency_hz", f)
        object.__setattr__(self, "phase_rad", ph)

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        n_harmonics: int = 3,
        amplitude_rad: float = 1e-6,
        f_min_hz: float = 0.1,
        f_max_hz: float = 2.0,
    ) -> AttitudeJitter:
        """Random harmonics with amplitudes up to ``amplitude_rad`` (1 µrad ~ 0.5 m from 505 km)."""
        return cls(
            rng.uniform(0.2, 1.0, (n_harmonics, 3)) * amplitude_rad,
            rng.uniform(f_min_hz, f_max_hz, n_harmonics),
            rng.uniform(0.0, 2 * np.pi, (n_harmonics, 3)),
        )


def synthetic_pushbroom(
    orbit: CircularOrbit,
    *,
    lon_deg: float,
    lat_deg: float,
    h_m: float = 0.0,
    n_cols: int = 8192,
    n_rows: int = 8192,
    gsd_m: float = 2.1,
    detector_pitch_m: float = 7e-6,
    view_pitch_deg: float = 0.0,
    view_roll_deg: float = 0.0,
    line_period_s: float | None = None,
    attitude_drift_rad_s: ArrayLike = (0.0, 0.0, 0.0),
    jitter: AttitudeJitter | None = None,
    ephemeris_step_s: float = 1.0,
    centre_target: bool = True,
    ellipsoid: Ellipsoid = WGS84,
    name: str = "synthetic",
) -> PushbroomModel:
    """A pushbroom model on ``orbit`` whose centre pixel sees ``(lon_deg, lat_deg, h_m)``.

    ``gsd_m`` is the nadir GSD at the orbit's altitude above the target (it sets the focal length
    ``f = detector_pitch_m * altitude / gsd_m``); ``line_period_s`` defaults to ``gsd_m`` over the
    sub-satellite ground speed (square pixels at nadir). ``view_pitch_deg`` > 0 looks forward
    (along-track), ``view_roll_deg`` > 0 tilts towards ``-y_orb``. ``attitude_drift_rad_s``
    (roll, pitch, yaw) adds linear drifts from the scene centre time; ``jitter`` sinusoids.
    With ``centre_target`` the roll is trimmed (by ~0.01 deg: the ground track curves under the
    Earth's rotation) so that the target lies exactly at the image centre ``((n_cols-1)/2,
    (n_rows-1)/2)``; otherwise only the row is centred.
    """
    if gsd_m <= 0 or n_cols < 2 or n_rows < 2:
        raise InvalidInputError(
            f"synthetic_pushbroom: need gsd_m > 0, n_cols >= 2, n_rows >= 2; got {gsd_m}, {n_cols}, {n_rows}"
        )
    target = ecef_from_geodetic(lon_deg, lat_deg, h_m, ellipsoid)
    altitude = orbit.radius_m - float(np.linalg.norm(target))
    if altitude <= 0:
        raise InvalidInputError(
            f"synthetic_pushbroom: the orbit (radius {orbit.radius_m} m) is below the target"
        )
    focal = detector_pitch_m * altitude / gsd_m
    detector = LinearArrayDetector(focal, detector_pitch_m, n_cols)
    if line_period_s is None:
        _, v0 = orbit.state_ecef(0.0)
        ground_speed = float(np.linalg.norm(v0)) * (orbit.radius_m - altitude) / orbit.radius_m
        line_period_s = gsd_m / ground_speed
    drift = np.asarray(attitude_drift_rad_s, dtype=float).reshape(3)

    roll_trim = 0.0

    def attitude(t_ref: float) -> OrbitalAttitude:
        coeffs = np.stack(
            [[view_roll_deg * DEG + roll_trim, view_pitch_deg * DEG, 0.0], drift], axis=1
        )
        if jitter is None:
            return OrbitalAttitude(coeffs, time_ref_s=t_ref)
        return OrbitalAttitude(
            coeffs, t_ref, 1.0, jitter.amplitude_rad, jitter.frequency_hz, jitter.phase_rad
        )

    # Find the time at which the centre detector sees the target: a provisional long window.
    half = 120.0
    n_prov = int(2 * half / line_period_s)
    prov = PushbroomModel(
        LinearLineTime(-half, line_period_s),
        orbit.ephemeris(-half - 10, half + 10, 2.0),
        attitude(0.0),
        detector,
        n_cols,
        n_prov,
        ellipsoid=ellipsoid,
        name=name,
    )
    t_c = 0.0
    col_centre = 0.5 * (n_cols - 1)
    for _ in range(8):  # drift/jitter are referred to t_c, and the roll trim moves t_c: iterate
        prov = replace(prov, attitude=attitude(t_c))
        col_c, row_c = prov.image_from_ecef(target[None, :])
        if not np.isfinite(row_c[0]):
            raise InvalidInputError(
                f"synthetic_pushbroom: the view (pitch {view_pitch_deg}, roll {view_roll_deg} deg) never sees the target within +-{half} s"
            )
        t_new = float(prov.line_time.time_from_row(row_c[0]))
        dcol = float(col_c[0]) - col_centre if centre_target else 0.0
        if abs(t_new - t_c) < 1e-9 and abs(dcol) < 1e-6:
            break
        t_c = t_new
        # A roll d tilts the boresight towards -y: the target moves by +d f / pitch columns.
        roll_trim -= dcol * detector_pitch_m / focal
    t_start = t_c - 0.5 * (n_rows - 1) * line_period_s
    t_end = t_start + (n_rows - 1) * line_period_s
    margin = 4 * ephemeris_step_s
    return PushbroomModel(
        LinearLineTime(t_start, line_period_s),
        orbit.ephemeris(t_start - margin, t_end + margin, ephemeris_step_s),
        attitude(t_c),
        detector,
        n_cols,
        n_rows,
        ellipsoid=ellipsoid,
        h_min_m=-500.0,
        h_max_m=9000.0,
        name=name,
    )


def split_strip(
    strip: PushbroomModel,
    scene_rows: int,
    overlap_rows: int,
    name_format: str = "{name}_s{index:02d}",
) -> list[PushbroomModel]:
    """Cut a strip into consecutive scenes of ``scene_rows`` rows overlapping by ``overlap_rows``.

    Scene k starts at strip row ``k * (scene_rows - overlap_rows)``; only full scenes are kept.
    Scenes share the strip's ephemeris, attitude, detector and correction; scene row ``r`` is
    strip row ``r + start``. Raises if not even one scene fits.
    """
    if not (0 <= overlap_rows < scene_rows):
        raise InvalidInputError(
            f"split_strip: need 0 <= overlap_rows < scene_rows, got {overlap_rows}, {scene_rows}"
        )
    if scene_rows > strip.n_rows:
        raise InvalidInputError(
            f"split_strip: scene_rows {scene_rows} exceeds the strip's {strip.n_rows} rows"
        )
    step = scene_rows - overlap_rows
    starts = range(0, strip.n_rows - scene_rows + 1, step)
    return [
        replace(
            strip,
            line_time=strip.line_time.shifted(float(s)),
            n_rows=scene_rows,
            name=name_format.format(name=strip.name, index=k),
        )
        for k, s in enumerate(starts)
    ]


def zy3_like_triplet(
    lon_deg: float,
    lat_deg: float,
    h_m: float = 0.0,
    n_rows: int = 24000,
    n_cols: int = 8192,
    view_angle_deg: float = 22.0,
    descending: bool = True,
    jitter: AttitudeJitter | None = None,
) -> dict[str, PushbroomModel]:
    """ZiYuan-3-like forward/nadir/backward views (``"fwd"``, ``"nad"``, ``"bwd"``) of one pass.

    505 km, 97.4 deg sun-synchronous orbit; nadir GSD 2.1 m, forward/backward cameras at
    ``±view_angle_deg`` with 3.5 m GSD, 7 µm detectors. Real ZY-3 arrays are wider (24k nadir,
    16k fwd/bwd): pass ``n_cols`` to change; the three views share ``n_rows`` line window length
    in time (forward/backward use a longer line period for their coarser GSD).
    """
    orbit = CircularOrbit.over(lon_deg, lat_deg, 505e3, 97.4, descending)
    nadir = synthetic_pushbroom(
        orbit,
        lon_deg=lon_deg,
        lat_deg=lat_deg,
        h_m=h_m,
        n_cols=n_cols,
        n_rows=n_rows,
        gsd_m=2.1,
        jitter=jitter,
        name="zy3_nad",
    )
    out = {"nad": nadir}
    for key, sign in (("fwd", 1.0), ("bwd", -1.0)):
        out[key] = synthetic_pushbroom(
            orbit,
            lon_deg=lon_deg,
            lat_deg=lat_deg,
            h_m=h_m,
            n_cols=n_cols,
            n_rows=int(n_rows * 2.1 / 3.5),
            gsd_m=3.5,
            view_pitch_deg=sign * view_angle_deg,
            jitter=jitter,
            name=f"zy3_{key}",
        )
    return out


def kompsat3a_like_scene(
    lon_deg: float,
    lat_deg: float,
    h_m: float = 0.0,
    n_cols: int = 24000,
    n_rows: int = 24000,
    view_pitch_deg: float = 0.0,
    view_roll_deg: float = 0.0,
    jitter: AttitudeJitter | None = None,
) -> PushbroomModel:
    """A Kompsat-3A-like scene: 528 km, 97.5 deg orbit, 0.55 m nadir GSD, 24000 x 24000 px."""
    orbit = CircularOrbit.over(lon_deg, lat_deg, 528e3, 97.5, True)
    return synthetic_pushbroom(
        orbit,
        lon_deg=lon_deg,
        lat_deg=lat_deg,
        h_m=h_m,
        n_cols=n_cols,
        n_rows=n_rows,
        gsd_m=0.55,
        detector_pitch_m=8.75e-6,
        view_pitch_deg=view_pitch_deg,
        view_roll_deg=view_roll_deg,
        jitter=jitter,
        name="k3a",
    )

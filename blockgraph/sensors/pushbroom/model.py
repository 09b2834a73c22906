"""The rigorous pushbroom (line-scanner) sensor model.

Geometry of image point ``(col, row)`` (internal convention: 0-based, pixel centre)::

    t           = line_time.time_from_row(row)                          (s from the model epoch)
    S(t)        = ephemeris position (+ correction position offset)     (body-fixed m, e.g. ECEF)
    look_camera = normalise([s tan_along(col), s tan_across(col), 1]), s = 1 + look_angle_scale
    look_ecef   = ecef_from_body(t) @ body_from_camera @ look_camera    (attitude corrected in the orbital frame)
    ground      = S(t) + s * look_ecef, s > 0 such that the geodetic height of ground is h

``ground_from_image`` intersects the ray with the ellipsoid raised by ``h`` (axes ``a+h, b+h``,
closed form), then refines the range by Newton steps on the exact geodetic height, so the result
lies at height ``h`` to well below a millimetre. ``image_from_ground`` solves for the line time
(see :mod:`blockgraph.sensors.pushbroom.projection`); both are vectorised over N points.
Optional light-path corrections (velocity aberration, Earth atmospheric refraction) sit between
the detector direction and the geometric ray (:mod:`blockgraph.sensors.pushbroom.lightpath`);
light time is not modelled separately. Conventions and validation: docs/pushbroom.md.

Example::

    from blockgraph.sensors.pushbroom.synthetic import CircularOrbit, synthetic_pushbroom

    orbit = CircularOrbit.over(lon_deg=2.35, lat_deg=48.85, altitude_m=505e3, inclination_deg=97.4)
    model = synthetic_pushbroom(orbit, lon_deg=2.35, lat_deg=48.85, gsd_m=2.1, view_pitch_deg=22.0)
    col, row = model.image_from_ground([2.35], [48.85], [100.0])        # (N,), (N,)
    lon, lat = model.ground_from_image(col, row, [100.0])
    centres = model.camera_position_ecef(row)                           # (N, 3) m
    rays = model.look_vectors_ecef(col, row)                            # (N, 3) unit
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import HeightSurface
from blockgraph.frames.geodesy import (
    WGS84,
    Ellipsoid,
    ecef_from_geodetic,
    geodetic_from_ecef,
    jacobian_ecef_from_geodetic,
)
from blockgraph.sensors.base import ImageExtent, as_float_arrays
from blockgraph.sensors.pushbroom import projection
from blockgraph.sensors.pushbroom.attitude import (
    OrbitalAttitude,
    PolynomialQuaternionAttitude,
    QuaternionAttitude,
    orbital_frame_ecef,
    rotation_from_rpy,
)
from blockgraph.sensors.pushbroom.correction import PushbroomCorrection
from blockgraph.sensors.pushbroom.detector import (
    LinearArrayDetector,
    LookAnglePolynomialDetector,
    LookAngleTableDetector,
    non_monotonic_col,
)
from blockgraph.sensors.pushbroom.ephemeris import Ephemeris
from blockgraph.sensors.pushbroom.lightpath import (
    apparent_from_true,
    arrival_from_geometric,
    geometric_from_arrival,
    true_from_apparent,
)
from blockgraph.sensors.pushbroom.time import LinearLineTime, TabulatedLineTime

F64 = NDArray[np.float64]
DEG = np.pi / 180.0

__all__ = ["PushbroomModel", "CameraPose", "PushbroomProjection"]

_DETECTORS = (LinearArrayDetector, LookAnglePolynomialDetector, LookAngleTableDetector)


@dataclass(frozen=True)
class CameraPose:
    """Perspective centres ``position_ecef (N,3)`` m, rotations ``ecef_from_camera (N,3,3)`` and
    sensor velocities ``velocity_ecef (N,3)`` m/s (body-fixed frame)."""

    position_ecef: F64
    ecef_from_camera: F64
    velocity_ecef: F64


@dataclass(frozen=True)
class PushbroomProjection:
    """Result of :meth:`PushbroomModel.project` for N points: ``col``, ``row`` ``(N,)``, ``valid``
    ``(N,)`` and, if asked, ``jac_geodetic (N,2,3)`` (rows col,row; columns lon_deg, lat_deg, h_m)."""

    col: F64
    row: F64
    valid: NDArray[np.bool_]
    jac_geodetic: F64 | None = None


@dataclass(frozen=True)
class PushbroomModel:
    """A line-scanner: line times, ephemeris, attitude, detector, mounting and a correction.

    ``n_cols, n_rows``: image size (the extent is ``[-0.5, n-0.5]`` in internal pixels).
    ``body_from_camera (3,3)``: mounting (boresight) rotation of the camera frame in the body frame.
    ``lever_arm_body_m (3,)``: perspective centre relative to the ephemeris point, body frame.
    ``ellipsoid``: the body's ellipsoid (WGS84 for Earth; usgscsm ISDs give Mars/Moon radii); all
    positions are in the body-fixed frame centred on it. ``epoch_utc``: ISO-8601 UTC of ``t = 0``
    (informative). ``h_min_m, h_max_m``: the height range the model is meant for.
    ``velocity_aberration``: the detector sees the apparent direction ``normalise(u + v/c)`` of
    the geometric ray ``u`` (``v`` the sensor's body-fixed velocity); DigitalGlobe RPCs include it.
    ``atmospheric_refraction``: Earth only; the arriving ray is bent away from the nadir by
    Saastamoinen's ``K(H, h) tan(alpha)`` (``alpha`` its off-nadir angle, ``H`` the sensor and
    ``h`` the target height), so the geometric ray is ``alpha - K tan(alpha)`` off nadir.
    """

    line_time: LinearLineTime | TabulatedLineTime
    ephemeris: Ephemeris
    attitude: QuaternionAttitude | PolynomialQuaternionAttitude | OrbitalAttitude
    detector: LinearArrayDetector | LookAnglePolynomialDetector | LookAngleTableDetector
    n_cols: int
    n_rows: int
    body_from_camera: F64 = field(default_factory=lambda: np.eye(3))
    lever_arm_body_m: F64 = field(default_factory=lambda: np.zeros(3))
    correction: PushbroomCorrection = field(default_factory=PushbroomCorrection)
    ellipsoid: Ellipsoid = WGS84
    h_min_m: float = -500.0
    h_max_m: float = 9000.0
    name: str = "pushbroom"
    epoch_utc: str = ""
    velocity_aberration: bool = False
    atmospheric_refraction: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.line_time, LinearLineTime | TabulatedLineTime):
            raise InvalidInputError(
                f"PushbroomModel.line_time must be a line-time model, got {type(self.line_time).__name__}"
            )
        if not isinstance(self.ephemeris, Ephemeris):
            raise InvalidInputError(
                f"PushbroomModel.ephemeris must be an Ephemeris, got {type(self.ephemeris).__name__}"
            )
        if not isinstance(
            self.attitude, QuaternionAttitude | PolynomialQuaternionAttitude | OrbitalAttitude
        ):
            raise InvalidInputError(
                f"PushbroomModel.attitude must be a QuaternionAttitude, PolynomialQuaternionAttitude or OrbitalAttitude, got {type(self.attitude).__name__}"
            )
        if not isinstance(self.detector, _DETECTORS):
            raise InvalidInputError(
                f"PushbroomModel.detector must be a detector model, got {type(self.detector).__name__}"
            )
        if not isinstance(self.correction, PushbroomCorrection):
            raise InvalidInputError(
                f"PushbroomModel.correction must be a PushbroomCorrection, got {type(self.correction).__name__}"
            )
        if not isinstance(self.ellipsoid, Ellipsoid):
            raise InvalidInputError(
                f"PushbroomModel.ellipsoid must be an Ellipsoid, got {type(self.ellipsoid).__name__}"
            )
        for name in ("n_cols", "n_rows"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InvalidInputError(
                    f"PushbroomModel.{name} must be a positive integer, got {v}"
                )
            object.__setattr__(self, name, int(v))
        if self.atmospheric_refraction and abs(self.ellipsoid.a_m - WGS84.a_m) > 1e5:
            raise InvalidInputError(
                f"PushbroomModel.atmospheric_refraction models the Earth's atmosphere; the ellipsoid {self.ellipsoid.name or self.ellipsoid.a_m} is not the Earth"
            )
        r = np.asarray(self.body_from_camera, dtype=float)
        if (
            r.shape != (3, 3)
            or not np.isfinite(r).all()
            or np.abs(r @ r.T - np.eye(3)).max() > 1e-9
            or np.linalg.det(r) < 0
        ):
            raise InvalidInputError(
                f"PushbroomModel.body_from_camera must be a 3x3 rotation matrix, got {r.tolist()}"
            )
        object.__setattr__(self, "body_from_camera", r)
        lever = np.asarray(self.lever_arm_body_m, dtype=float)
        if lever.shape != (3,) or not np.isfinite(lever).all():
            raise InvalidInputError(
                f"PushbroomModel.lever_arm_body_m must be 3 finite metres, got {lever!r}"
            )
        object.__setattr__(self, "lever_arm_body_m", lever)
        if not (
            np.isfinite(self.h_min_m) and np.isfinite(self.h_max_m) and self.h_min_m <= self.h_max_m
        ):
            raise InvalidInputError(
                f"PushbroomModel height range must be finite and ordered, got [{self.h_min_m}, {self.h_max_m}]"
            )
        bad_col = non_monotonic_col(self.detector, self.n_cols)
        if bad_col is not None:
            raise InvalidInputError(
                f"PushbroomModel {self.name!r}: the detector's across-track look tangent is not strictly monotonic "
                f"over the {self.n_cols} columns (it turns near column {bad_col:.1f}), so columns cannot be recovered from look directions"
            )
        # The data must cover every row centre (the outer half rows may fall outside by rounding).
        tc = self.line_time.time_from_row(np.array([0.0, self.n_rows - 1.0]))
        t0, t1 = float(tc.min()) + 1e-9, float(tc.max()) - 1e-9  # rounding of vendor time tables
        if not self.ephemeris.covers(t0, t1):
            e0, e1 = self.ephemeris.time_span_s
            raise InvalidInputError(
                f"PushbroomModel {self.name!r}: the ephemeris ([{e0:.6f}, {e1:.6f}] s) does not cover the image rows' time span [{t0:.6f}, {t1:.6f}] s"
            )
        if not self.attitude.covers(t0, t1):
            a0, a1 = self.attitude.time_span_s
            raise InvalidInputError(
                f"PushbroomModel {self.name!r}: the attitude samples ([{a0:.6f}, {a1:.6f}] s) do not cover the image rows' time span [{t0:.6f}, {t1:.6f}] s"
            )

    # ------------------------------------------------------------------ structure
    @property
    def image_time_span_s(self) -> tuple[float, float]:
        """Times of the top edge of row 0 and the bottom edge of the last row."""
        t = self.line_time.time_from_row(np.array([-0.5, self.n_rows - 0.5]))
        return float(min(t)), float(max(t))

    def extent(self) -> ImageExtent:
        return ImageExtent(
            -0.5, self.n_cols - 0.5, -0.5, self.n_rows - 0.5, self.h_min_m, self.h_max_m
        )

    def with_correction(self, correction: PushbroomCorrection) -> PushbroomModel:
        """The same model with another correction (the simulator's perturbed truth, an adjustment's estimate)."""
        return replace(self, correction=correction)

    def identity_correction(
        self, attitude_order: int = 0, position_order: int = 0
    ) -> PushbroomCorrection:
        """A zero correction whose time polynomials use ``tau = (t - t_mid) / (half the image duration)``."""
        t0, t1 = self.image_time_span_s
        return PushbroomCorrection.identity(
            0.5 * (t0 + t1), 0.5 * (t1 - t0), attitude_order, position_order
        )

    # ------------------------------------------------------------------ exterior orientation
    def time_from_row(self, row: ArrayLike) -> F64:
        """Acquisition times (s from the epoch) of rows ``(N,)``."""
        return np.atleast_1d(self.line_time.time_from_row(row))

    def pose_at_time(self, time_s: ArrayLike) -> CameraPose:
        """Corrected perspective centres and camera rotations at times ``(N,)``; NaN outside the data."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        pos, vel = self.ephemeris.state_at(t)
        ecef_from_body = self.attitude.ecef_from_body(t, self.ephemeris)
        if self.lever_arm_body_m.any():
            pos = pos + ecef_from_body @ self.lever_arm_body_m
        rot = ecef_from_body @ self.body_from_camera
        c = self.correction
        if c.position_coeffs_m.any() or c.attitude_coeffs_rad.any():
            orb = orbital_frame_ecef(pos, vel)
            if c.position_coeffs_m.any():
                d = c.position_offset_at(t)
                pos = (
                    pos
                    + orb[:, :, 0] * d[0][:, None]
                    + orb[:, :, 1] * d[1][:, None]
                    - orb[:, :, 2] * d[2][:, None]
                )
            if c.attitude_coeffs_rad.any():
                rpy = c.attitude_rpy_at(t)
                rot = orb @ rotation_from_rpy(rpy[0], rpy[1], rpy[2]) @ np.swapaxes(orb, 1, 2) @ rot
        return CameraPose(pos, rot, vel)

    def camera_position_ecef(self, row: ArrayLike) -> F64:
        """Perspective centres ``(N,3)`` (body-fixed m) of rows ``(N,)``."""
        return self.pose_at_time(self.time_from_row(row)).position_ecef

    def ecef_from_camera(self, row: ArrayLike) -> F64:
        """Camera-to-body-fixed rotations ``(N,3,3)`` of rows ``(N,)``."""
        return self.pose_at_time(self.time_from_row(row)).ecef_from_camera

    # ------------------------------------------------------------------ interior orientation
    def look_vectors_camera(self, col: ArrayLike) -> F64:
        """Unit look directions ``(N,3)`` in the camera frame for columns ``(N,)`` (corrected scale)."""
        ta, tc, _, _ = self.detector.tangents(np.atleast_1d(np.asarray(col, dtype=float)))
        s = 1.0 + self.correction.look_angle_scale
        v = np.stack([s * ta, s * tc, np.ones_like(ta)], axis=-1)
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    def look_vectors_ecef(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike = 0.0) -> F64:
        """Unit lines of sight ``(N,3)`` in the body-fixed frame of image points ``(N,)``.

        These are the geometric rays from :meth:`camera_position_ecef` to the ground (velocity
        aberration removed when the model applies it; with atmospheric refraction the ray depends
        slightly on the target height ``h_m``).
        """
        c, r, h = as_float_arrays(col, row, h_m)
        pose = self.pose_at_time(self.time_from_row(r))
        return self._rays(c, pose, h)

    def _rays(self, col: F64, pose: CameraPose, h_m: F64) -> F64:
        """Geometric unit rays ``(N,3)`` of columns seen at ``pose`` towards targets at heights ``h_m``
        (aberration and refraction removed when the model applies them)."""
        look = np.einsum("nij,nj->ni", pose.ecef_from_camera, self.look_vectors_camera(col))
        arrival = self._true_from_apparent(look, pose.velocity_ecef)
        return self._geometric_from_arrival(arrival, pose.position_ecef, h_m)

    # ------------------------------------------------------------------ light path
    def _true_from_apparent(self, look_ecef: F64, velocity_ecef: F64) -> F64:
        if not self.velocity_aberration:
            return look_ecef
        return true_from_apparent(look_ecef, velocity_ecef)

    def _apparent_from_true(self, ray_ecef: F64, velocity_ecef: F64) -> F64:
        if not self.velocity_aberration:
            return ray_ecef
        return apparent_from_true(ray_ecef, velocity_ecef)

    def _geometric_from_arrival(self, d: F64, s_ecef: F64, h_m: F64) -> F64:
        if not self.atmospheric_refraction:
            return d
        return geometric_from_arrival(d, s_ecef, h_m, self.ellipsoid)

    def _arrival_from_geometric(self, u: F64, s_ecef: F64, h_m: F64) -> F64:
        if not self.atmospheric_refraction:
            return u
        return arrival_from_geometric(u, s_ecef, h_m, self.ellipsoid)

    # ------------------------------------------------------------------ image -> ground
    def ground_from_image_ecef(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike) -> F64:
        """Body-fixed points ``(N,3)`` where the lines of sight reach geodetic height ``h_m``; NaN if they miss."""
        c, r, h = as_float_arrays(col, row, h_m)
        pose = self.pose_at_time(self.time_from_row(r))
        return self._intersect(pose.position_ecef, self._rays(c, pose, h), h)

    def _intersect(self, s_ecef: F64, d_ecef: F64, h: F64) -> F64:
        ell = self.ellipsoid
        axes = np.stack([ell.a_m + h, ell.a_m + h, ell.b_m + h], axis=-1)
        so, do = s_ecef / axes, d_ecef / axes
        qa = np.sum(do * do, axis=1)
        qb = np.sum(so * do, axis=1)
        qc = np.sum(so * so, axis=1) - 1.0
        disc = qb * qb - qa * qc
        hit = disc >= 0  # False for NaN too
        rng = np.where(
            hit, (-qb - np.sqrt(np.where(hit, disc, 0.0))) / np.where(hit, qa, 1.0), np.nan
        )
        rng = np.where(rng > 0, rng, np.nan)
        # Newton on the exact geodetic height: dh/ds = up . d.
        for _ in range(3):
            p = s_ecef + rng[:, None] * d_ecef
            lon, lat, hp = geodetic_from_ecef(p, ell)
            cl, sl = np.cos(lat * DEG), np.sin(lat * DEG)
            up = np.stack([cl * np.cos(lon * DEG), cl * np.sin(lon * DEG), sl], axis=-1)
            rng = rng - (hp - h) / np.sum(up * d_ecef, axis=1)
        return s_ecef + rng[:, None] * d_ecef

    def ground_from_image(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike) -> tuple[F64, F64]:
        """Localise N image points at ellipsoidal heights; returns ``(lon_deg, lat_deg)`` (NaN if the ray misses)."""
        lon, lat, _ = geodetic_from_ecef(self.ground_from_image_ecef(col, row, h_m), self.ellipsoid)
        return lon, lat

    def ground_from_image_dem(
        self,
        col: ArrayLike,
        row: ArrayLike,
        dem: HeightSurface,
        h_start_m: float = 0.0,
        tol_m: float = 1e-3,
        max_iterations: int = 50,
    ) -> tuple[F64, F64, F64]:
        """Localise N image points on a height surface; returns ``(lon_deg, lat_deg, h_m)``.

        Secant iterations on ``g(h) = dem(ground_from_image(col, row, h)) - h`` from ``h_start_m``;
        points whose ray leaves the DEM or that do not converge to ``tol_m`` are NaN.
        """
        c, r = as_float_arrays(col, row)
        pose = self.pose_at_time(self.time_from_row(r))
        d0 = self._rays(c, pose, np.zeros(c.shape))

        def g(h: F64) -> tuple[F64, F64, F64]:
            d = self._rays(c, pose, h) if self.atmospheric_refraction else d0
            lo, la, _ = geodetic_from_ecef(
                self._intersect(pose.position_ecef, d, h), self.ellipsoid
            )
            return np.asarray(dem.height_at(lo, la), dtype=float) - h, lo, la

        h0 = np.full(c.shape, float(h_start_m))
        g0, lon, lat = g(h0)
        h1 = h0 + g0
        done = np.zeros(c.shape, dtype=bool)
        for _ in range(max_iterations):
            g1, lon, lat = g(h1)
            done = np.abs(g1) < tol_m
            if np.all(done | ~np.isfinite(g1)):
                break
            den = g1 - g0
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(np.abs(den) > 1e-12, -g1 * (h1 - h0) / den, g1)
            # Keep the step from flying off on steep terrain: at most the fixed-point step twice.
            step = np.clip(step, -2 * np.abs(g1) - 1.0, 2 * np.abs(g1) + 1.0)
            h0, g0 = h1, g1
            h1 = np.where(done, h1, h1 + step)
        bad = ~done
        return np.where(bad, np.nan, lon), np.where(bad, np.nan, lat), np.where(bad, np.nan, h1)

    # ------------------------------------------------------------------ ground -> image
    def image_from_ecef(self, points_ecef: ArrayLike) -> tuple[F64, F64]:
        """Project body-fixed points ``(N,3)`` (m); returns ``(col, row)``, NaN where no solution.

        See :mod:`blockgraph.sensors.pushbroom.projection` for the line-time solve.
        """
        return projection.image_from_ecef(self, points_ecef)

    def jacobian_image_from_ecef(
        self, points_ecef: ArrayLike, col: ArrayLike, row: ArrayLike
    ) -> F64:
        """d(col, row)/d(points_ecef) ``(N,2,3)`` (px/m) at projected points (see :mod:`.projection`)."""
        return projection.jacobian_image_from_ecef(self, points_ecef, col, row)

    def jacobian_image_from_correction(
        self, points_ecef: ArrayLike, col: ArrayLike, row: ArrayLike
    ) -> F64:
        """d(col, row)/d(correction parameters) ``(N,2,P)`` in :meth:`PushbroomCorrection.parameter_names`
        order, at projected points (see :mod:`.projection`); for issue 4's collinearity factor."""
        return projection.jacobian_image_from_correction(self, points_ecef, col, row)

    def project(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike, jacobian: bool = False
    ) -> PushbroomProjection:
        """Project N ground points; with ``jacobian=True`` also d(col,row)/d(lon_deg, lat_deg, h_m) ``(N,2,3)``."""
        lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
        pts = ecef_from_geodetic(lon, lat, h, self.ellipsoid)
        col, row = self.image_from_ecef(pts)
        valid = np.isfinite(col) & np.isfinite(row)
        jac = None
        if jacobian:
            jac = np.full((lon.size, 2, 3), np.nan)
            if valid.any():
                j_ecef = self.jacobian_image_from_ecef(pts[valid], col[valid], row[valid])
                jac[valid] = j_ecef @ jacobian_ecef_from_geodetic(
                    lon[valid], lat[valid], h[valid], self.ellipsoid
                )
        return PushbroomProjection(col, row, valid, jac)

    def image_from_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64]:
        """Project N ground points ``(lon_deg, lat_deg, h_m)``; returns ``(col, row)`` (NaN where invalid)."""
        lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
        return self.image_from_ecef(ecef_from_geodetic(lon, lat, h, self.ellipsoid))

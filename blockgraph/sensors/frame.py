"""Frame (perspective) camera: pinhole + Brown distortion, posed in a local ENU frame. Numpy only.

Conventions
-----------
* Camera frame: OpenCV / COLMAP / GTSAM ``Cal3DS2`` — x right, y down, z along the viewing
  direction. ``points_cam = R_cam_from_world @ (points_enu − centre_enu)`` with
  ``R_cam_from_world = world_from_cam_rotation.T`` (GTSAM's ``wTc`` rotation is
  ``world_from_cam_rotation``; its translation is ``centre_enu``).
* World frame: the east-north-up :class:`~blockgraph.frames.geodesy.LocalFrame` of the block.
* Distortion (OpenCV and GTSAM ``Cal3DS2`` order ``k1, k2, p1, p2`` plus ``k3``), on normalised
  coordinates ``x = X/Z, y = Y/Z``, ``r² = x² + y²``::

      x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
      y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
      col = fx_px x_d + cx_px,   row = fy_px y_d + cy_px

* Fisheye (:class:`FisheyeDistortion`): the equidistant Kannala–Brandt model of OpenCV's
  ``cv2.fisheye``, COLMAP's ``OPENCV_FISHEYE`` and GTSAM's ``Cal3Fisheye``, with
  ``r = √(x² + y²)``, ``θ = atan r``::

      θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸),   x_d = (θ_d / r) x,   y_d = (θ_d / r) y

  then the same ``col, row`` as above. With all ``k = 0`` it is still not a pinhole
  (``θ_d = θ ≠ tan θ``), so ``FisheyeDistortion().is_zero`` is False.

* Pixels are in the internal convention (0-based, pixel centre, ``(col, row)``): the image
  covers ``col ∈ [−0.5, width_px − 0.5]``. ``cx_px, cy_px`` are in that convention too
  (COLMAP's principal point is corner based: subtract 0.5 in ``io/``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.geodesy import DEG, LocalFrame
from blockgraph.sensors.base import ImageExtent, as_float_arrays

F64 = NDArray[np.float64]

__all__ = [
    "BrownDistortion",
    "FisheyeDistortion",
    "Distortion",
    "FrameIntrinsics",
    "FrameCamera",
    "FrameProjection",
    "world_from_cam_nadir",
]


def _finite(owner: str, **values: float) -> None:
    for k, v in values.items():
        if not np.isfinite(v):
            raise InvalidInputError(f"{owner}.{k} must be finite, got {v}")


@dataclass(frozen=True)
class BrownDistortion:
    """Brown–Conrady radial (``k1, k2, k3``) and tangential (``p1, p2``) coefficients (OpenCV)."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def __post_init__(self) -> None:
        _finite("BrownDistortion", k1=self.k1, k2=self.k2, k3=self.k3, p1=self.p1, p2=self.p2)

    @property
    def is_zero(self) -> bool:
        return self.k1 == self.k2 == self.k3 == self.p1 == self.p2 == 0.0

    def distort(self, x: F64, y: F64, jacobian: bool = False) -> tuple[F64, F64, F64 | None]:
        """Distorted normalised coordinates of ``x, y (N,)``; Jacobian ``(N, 2, 2)`` if asked."""
        k1, k2, k3, p1, p2 = self.k1, self.k2, self.k3, self.p1, self.p2
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        if not jacobian:
            return xd, yd, None
        drad_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        drad_dx = 2.0 * x * drad_dr2
        drad_dy = 2.0 * y * drad_dr2
        jac = np.empty(x.shape + (2, 2))
        jac[:, 0, 0] = rad + x * drad_dx + 2.0 * p1 * y + 6.0 * p2 * x
        jac[:, 0, 1] = x * drad_dy + 2.0 * p1 * x + 2.0 * p2 * y
        jac[:, 1, 0] = y * drad_dx + 2.0 * p1 * x + 2.0 * p2 * y
        jac[:, 1, 1] = rad + y * drad_dy + 6.0 * p1 * y + 2.0 * p2 * x
        return xd, yd, jac

    def undistort(
        self, xd: F64, yd: F64, *, tol: float = 1e-14, max_iterations: int = 20
    ) -> tuple[F64, F64]:
        """Invert :meth:`distort` by Newton iterations (vectorised); NaN where it fails."""
        if self.is_zero:
            return xd.copy(), yd.copy()
        x, y = xd.copy(), yd.copy()
        for _ in range(max_iterations):
            fx, fy, jac = self.distort(x, y, jacobian=True)
            assert jac is not None
            ex, ey = fx - xd, fy - yd
            det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (jac[:, 1, 1] * ex - jac[:, 0, 1] * ey) / det
                dy = (-jac[:, 1, 0] * ex + jac[:, 0, 0] * ey) / det
            x, y = x - dx, y - dy
            if np.all(~np.isfinite(dx) | (np.abs(dx) + np.abs(dy) < tol)):
                break
        fx, fy, _ = self.distort(x, y)
        bad = ~(np.abs(fx - xd) + np.abs(fy - yd) < 1e-10)
        x[bad] = np.nan
        y[bad] = np.nan
        return x, y


@dataclass(frozen=True)
class FisheyeDistortion:
    """Equidistant (Kannala–Brandt) fisheye coefficients ``k1..k4`` (OpenCV ``cv2.fisheye``,
    COLMAP ``OPENCV_FISHEYE``, GTSAM ``Cal3Fisheye``): ``θ_d = θ (1 + k1 θ² + … + k4 θ⁸)``."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0

    def __post_init__(self) -> None:
        _finite("FisheyeDistortion", k1=self.k1, k2=self.k2, k3=self.k3, k4=self.k4)

    @property
    def is_zero(self) -> bool:
        """Never: the equidistant mapping ``θ_d = θ`` differs from the pinhole ``tan θ``."""
        return False

    def distorted_angle(self, theta: F64) -> tuple[F64, F64]:
        """Distorted angle ``θ_d (N,)`` of off-axis angles ``theta (N,)`` (radians) and its
        derivative ``dθ_d/dθ (N,)``."""
        t2 = theta * theta
        k1, k2, k3, k4 = self.k1, self.k2, self.k3, self.k4
        poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
        dpoly = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        return theta * poly, dpoly

    def distort(self, x: F64, y: F64, jacobian: bool = False) -> tuple[F64, F64, F64 | None]:
        """Distorted normalised coordinates of ``x, y (N,)`` (pinhole ``X/Z, Y/Z``); Jacobian
        ``(N, 2, 2)`` = d(x_d, y_d)/d(x, y) if asked."""
        r2 = x * x + y * y
        r = np.sqrt(r2)
        theta = np.arctan(r)
        theta_d, dtheta_d = self.distorted_angle(theta)
        small = r < 1e-12
        r_safe = np.where(small, 1.0, r)
        scale = np.where(small, 1.0, theta_d / r_safe)  # θ_d / r → 1 at the axis
        xd, yd = scale * x, scale * y
        if not jacobian:
            return xd, yd, None
        # d(scale)/dr / r, with dθ/dr = 1 / (1 + r²); zero weight at the axis (x x^T → 0).
        dscale_dr = (dtheta_d / (1.0 + r2) - scale) / r_safe
        c = np.where(small, 0.0, dscale_dr / r_safe)
        jac = np.empty(np.shape(x) + (2, 2))
        jac[..., 0, 0] = scale + c * x * x
        jac[..., 0, 1] = c * x * y
        jac[..., 1, 0] = c * x * y
        jac[..., 1, 1] = scale + c * y * y
        return xd, yd, jac

    def undistort(
        self, xd: F64, yd: F64, *, tol: float = 1e-14, max_iterations: int = 20
    ) -> tuple[F64, F64]:
        """Invert :meth:`distort`: scalar Newton on ``θ_d(θ) = |x_d|`` (vectorised), then
        ``r = tan θ``. NaN where it fails or ``θ`` leaves ``[0, π/2)`` (behind the camera)."""
        rd = np.sqrt(xd * xd + yd * yd)
        theta = np.minimum(rd, 1.5)
        for _ in range(max_iterations):
            f, df = self.distorted_angle(theta)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = (f - rd) / df
            theta = theta - step
            if np.all(~np.isfinite(step) | (np.abs(step) < tol)):
                break
        f, df = self.distorted_angle(theta)
        ok = (np.abs(f - rd) < 1e-10) & (theta >= 0.0) & (theta < 0.5 * np.pi) & (df > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(rd < 1e-12, 1.0, np.tan(theta) / np.where(rd < 1e-12, 1.0, rd))
        x = np.where(ok, xd * ratio, np.nan)
        y = np.where(ok, yd * ratio, np.nan)
        return x, y


Distortion = BrownDistortion | FisheyeDistortion  #: the lens models a FrameIntrinsics can hold


@dataclass(frozen=True)
class FrameIntrinsics:
    """Pinhole intrinsics in pixels (internal convention) plus Brown or fisheye distortion."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: Distortion = field(default_factory=BrownDistortion)

    def __post_init__(self) -> None:
        if (
            int(self.width_px) != self.width_px
            or int(self.height_px) != self.height_px
            or self.width_px < 2
            or self.height_px < 2
        ):
            raise InvalidInputError(
                f"FrameIntrinsics: image size must be integers >= 2, got {self.width_px}x{self.height_px}"
            )
        _finite(
            "FrameIntrinsics",
            fx_px=self.fx_px,
            fy_px=self.fy_px,
            cx_px=self.cx_px,
            cy_px=self.cy_px,
        )
        if self.fx_px <= 0 or self.fy_px <= 0:
            raise InvalidInputError(
                f"FrameIntrinsics: focal lengths must be positive, got fx={self.fx_px}, fy={self.fy_px}"
            )
        if not isinstance(self.distortion, (BrownDistortion, FisheyeDistortion)):
            raise InvalidInputError(
                "FrameIntrinsics.distortion must be a BrownDistortion or FisheyeDistortion, "
                f"got {type(self.distortion).__name__}"
            )
        object.__setattr__(self, "width_px", int(self.width_px))
        object.__setattr__(self, "height_px", int(self.height_px))

    @classmethod
    def ideal(
        cls,
        width_px: int,
        height_px: int,
        focal_px: float,
        distortion: Distortion | None = None,
    ) -> FrameIntrinsics:
        """Square pixels, principal point at the image centre."""
        return cls(
            width_px,
            height_px,
            focal_px,
            focal_px,
            0.5 * (width_px - 1),
            0.5 * (height_px - 1),
            distortion or BrownDistortion(),
        )

    @property
    def camera_matrix(self) -> F64:
        """The 3×3 calibration matrix ``K`` (internal pixel convention)."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def image_from_normalised(self, xd: F64, yd: F64) -> tuple[F64, F64]:
        return self.fx_px * xd + self.cx_px, self.fy_px * yd + self.cy_px

    def inside(self, col: F64, row: F64, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Mask of pixels inside the image (``[−0.5, size − 0.5]``) shrunk by ``margin_px``."""
        with np.errstate(invalid="ignore"):
            return (
                (col >= -0.5 + margin_px)
                & (col <= self.width_px - 0.5 - margin_px)
                & (row >= -0.5 + margin_px)
                & (row <= self.height_px - 0.5 - margin_px)
            )


def _rotation_xyz(roll: float, pitch: float, yaw: float) -> F64:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def world_from_cam_nadir(heading_deg: float, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> F64:
    """Rotation ``world_from_cam (3,3)`` of a nadir-looking camera flying along ``heading_deg``.

    Heading is clockwise from north. Image top (``−y`` camera axis) points along the flight
    direction, image right (``+x``) to its right, ``+z`` straight down; then small ``roll_deg``
    (about the camera x axis) and ``pitch_deg`` (about y) tilts are applied in the camera frame.
    """
    hd = heading_deg * DEG
    fwd = np.array([np.sin(hd), np.cos(hd), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    y_cam = -fwd
    x_cam = np.cross(y_cam, down)
    base = np.column_stack([x_cam, y_cam, down])
    return base @ _rotation_xyz(roll_deg * DEG, pitch_deg * DEG, 0.0)


@dataclass(frozen=True)
class FrameProjection:
    """Projection of N points: ``col, row (N,)``, ``valid (N,)`` (in front of the camera and
    within the distortion model's domain), ``depth_m (N,)`` (camera z) and optionally
    ``jac_enu (N, 2, 3)`` = d(col, row)/d(points_enu)."""

    col: F64
    row: F64
    valid: NDArray[np.bool_]
    depth_m: F64
    jac_enu: F64 | None = None


@dataclass(frozen=True)
class FrameCamera:
    """A posed frame camera implementing :class:`~blockgraph.sensors.base.SensorModel`.

    ``world_from_cam_rotation (3,3)`` maps camera axes to ``frame``'s ENU axes and
    ``centre_enu (3,)`` is the projection centre in that frame (metres). ``h_min_m, h_max_m``
    give the ellipsoidal height range the model is meant for (used by :meth:`extent`).
    """

    name: str
    intrinsics: FrameIntrinsics
    frame: LocalFrame
    world_from_cam_rotation: F64
    centre_enu: F64
    h_min_m: float = -100.0
    h_max_m: float = 1000.0
    _max_r2: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        r = np.asarray(self.world_from_cam_rotation, dtype=float)
        if r.shape != (3, 3) or not np.isfinite(r).all():
            raise InvalidInputError(
                f"FrameCamera {self.name!r}: world_from_cam_rotation must be a finite 3x3 matrix, got shape {r.shape}"
            )
        if np.abs(r.T @ r - np.eye(3)).max() > 1e-9 or np.linalg.det(r) < 0:
            raise InvalidInputError(
                f"FrameCamera {self.name!r}: world_from_cam_rotation is not a proper rotation (R^T R != I or det < 0)"
            )
        c = np.asarray(self.centre_enu, dtype=float)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise InvalidInputError(
                f"FrameCamera {self.name!r}: centre_enu must be 3 finite values, got {c}"
            )
        if not isinstance(self.intrinsics, FrameIntrinsics) or not isinstance(
            self.frame, LocalFrame
        ):
            raise InvalidInputError(f"FrameCamera {self.name!r}: intrinsics/frame have wrong types")
        if (
            not (np.isfinite(self.h_min_m) and np.isfinite(self.h_max_m))
            or self.h_max_m < self.h_min_m
        ):
            raise InvalidInputError(
                f"FrameCamera {self.name!r}: bad height range [{self.h_min_m}, {self.h_max_m}]"
            )
        r.setflags(write=False)
        c.setflags(write=False)
        object.__setattr__(self, "world_from_cam_rotation", r)
        object.__setattr__(self, "centre_enu", c)
        # Domain of the distortion polynomial: 1.5x the radius of the (undistorted) image corners.
        k = self.intrinsics
        cc = np.array([-0.5, k.width_px - 0.5, -0.5, k.width_px - 0.5])
        rr = np.array([-0.5, -0.5, k.height_px - 0.5, k.height_px - 0.5])
        xd, yd = (cc - k.cx_px) / k.fx_px, (rr - k.cy_px) / k.fy_px
        x, y = k.distortion.undistort(xd, yd)
        r2 = np.where(np.isfinite(x), x * x + y * y, xd * xd + yd * yd)
        object.__setattr__(self, "_max_r2", float(2.25 * r2.max()))

    @property
    def cam_from_world_rotation(self) -> F64:
        return self.world_from_cam_rotation.T

    def project_enu(self, points_enu: ArrayLike, jacobian: bool = False) -> FrameProjection:
        """Project ``points_enu (N, 3)``; invalid points (behind, outside the distortion domain) are NaN."""
        p = np.atleast_2d(np.asarray(points_enu, dtype=float))
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidInputError(f"points_enu must have shape (N, 3), got {p.shape}")
        pc = (p - self.centre_enu) @ self.world_from_cam_rotation  # rows: R^T (P - C)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = pc[:, 0] / z
            y = pc[:, 1] / z
        valid = (z > 0) & np.isfinite(x) & np.isfinite(y) & (x * x + y * y <= self._max_r2)
        k = self.intrinsics
        xd, yd, jd = k.distortion.distort(x, y, jacobian=jacobian)
        col, row = k.image_from_normalised(xd, yd)
        col = np.where(valid, col, np.nan)
        row = np.where(valid, row, np.nan)
        jac = None
        if jacobian and jd is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                iz = 1.0 / z
                dn = np.zeros((p.shape[0], 2, 3))  # d(x, y)/d(points_cam)
                dn[:, 0, 0] = iz
                dn[:, 0, 2] = -x * iz
                dn[:, 1, 1] = iz
                dn[:, 1, 2] = -y * iz
            jac = (
                np.array([k.fx_px, k.fy_px])[None, :, None]
                * (jd @ dn)
                @ self.cam_from_world_rotation
            )
            jac[~valid] = np.nan
        return FrameProjection(col=col, row=row, valid=valid, depth_m=z, jac_enu=jac)

    def rays_enu_from_image(self, col: ArrayLike, row: ArrayLike) -> F64:
        """Unit viewing directions ``(N, 3)`` in ENU of image points (NaN where undistortion fails)."""
        c, r = as_float_arrays(col, row)
        k = self.intrinsics
        x, y = k.distortion.undistort((c - k.cx_px) / k.fx_px, (r - k.cy_px) / k.fy_px)
        d_cam = np.column_stack([x, y, np.ones_like(x)])
        d = d_cam @ self.world_from_cam_rotation.T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    # ------------------------------------------------------------------ SensorModel protocol
    def image_from_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64]:
        """Project N geodetic points; returns ``(col, row)`` (NaN behind the camera)."""
        lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
        proj = self.project_enu(self.frame.enu_from_geodetic(lon, lat, h))
        return proj.col, proj.row

    def ground_from_image(
        self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike, *, max_iterations: int = 8
    ) -> tuple[F64, F64]:
        """Intersect the rays of N image points with the ellipsoid raised by ``h_m``.

        Starts from the intersection with the ENU plane ``u = h − h0`` and refines the ray
        parameter with Newton steps on the geodetic height (the local up vector is the
        height gradient). NaN where the ray does not hit the surface in front of the camera.
        """
        c, r, h = as_float_arrays(col, row, h_m)
        d = self.rays_enu_from_image(c, r)
        centre = self.centre_enu
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (h - self.frame.h0_m - centre[2]) / d[:, 2]
        rot = self.frame.enu_from_ecef_rotation
        lon = lat = np.full(c.shape, np.nan)
        for _ in range(max_iterations):
            pts = centre + t[:, None] * d
            lon, lat, hh = self.frame.geodetic_from_enu(pts)
            lo, la = lon * DEG, lat * DEG
            up_ecef = np.column_stack(
                [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]
            )
            slope = np.einsum("ij,ij->i", d, up_ecef @ rot.T)
            with np.errstate(divide="ignore", invalid="ignore"):
                dt = (hh - h) / slope
            t = t - dt
            if np.all(~np.isfinite(dt) | (np.abs(dt) < 1e-9)):
                break
        pts = centre + t[:, None] * d
        lon, lat, hh = self.frame.geodetic_from_enu(pts)
        bad = ~(t > 0) | ~(np.abs(hh - h) < 1e-6)
        return np.where(bad, np.nan, lon), np.where(bad, np.nan, lat)

    def extent(self) -> ImageExtent:
        k = self.intrinsics
        return ImageExtent(
            -0.5, k.width_px - 0.5, -0.5, k.height_px - 0.5, self.h_min_m, self.h_max_m
        )

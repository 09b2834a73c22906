"""Frame-camera factors built from GTSAM's C++ built-ins (no Python callbacks in the solve loop).

Three layers, as for every factor family:

* a vectorised numpy residual, :func:`project_points` (the Cal3DS2 / Cal3_S2 projection of K
  observations at once) and :func:`project_with_intrinsics` (any lens model of one camera,
  Brown or fisheye), used for residual tables, outlier flags and tests;
* its Jacobian: the built-in C++ factors (``GenericProjectionFactorCal3DS2`` /
  ``…Cal3_S2`` / ``…Cal3Fisheye``, ``GeneralSFMFactor2Cal3DS2`` / ``…Cal3Fisheye``,
  ``GPSFactorArm``, ``PriorFactorPoint3``) carry GTSAM's analytic Jacobians; tests check the
  numpy residual against their ``unwhitenedError``;
* thin adapters (:func:`projection_factor`, :func:`gps_factor`, :func:`gcp_prior_factor`) that
  choose the factor class and the (robust) noise model.

Frames and units: poses are GTSAM ``Pose3`` ``world_from_cam`` (GTSAM's ``wTc``) in the block's
local ENU frame (metres); camera axes are x right, y down, z forward (OpenCV / COLMAP). Residuals
are measured − predicted; image residuals are ``(dcol_px, drow_px)`` in the internal pixel
convention (0-based, pixel centre). Tangent order of a ``Pose3`` is (rotation, translation), of a
``Point3`` (x, y, z), of ``Cal3DS2`` (fx, fy, s, u0, v0, k1, k2, p1, p2), of ``Cal3_S2``
(fx, fy, s, u0, v0), of ``Cal3Fisheye`` (fx, fy, s, u0, v0, k1, k2, k3, k4).

GTSAM's self-calibrating factors (``GeneralSFMFactor2``) write a line ``CheiralityException:
Landmark p12 behind Camera x3`` to C++ ``std::cout`` each time they are evaluated with the point
behind the camera (a Levenberg–Marquardt trial step can do that thousands of times);
:class:`BehindCameraLog` captures that text around the GTSAM calls (file descriptor 1) and counts
it, so that the solver can say so once, with the block's names.
"""

from __future__ import annotations

import ctypes
import os
import re
import sys
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from enum import Enum
from typing import IO

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.robust import RobustLoss
from blockgraph.sensors.frame import BrownDistortion, FisheyeDistortion, FrameIntrinsics

__all__ = [
    "RobustLoss",
    "CalibrationModel",
    "calibration_model_for",
    "calibration_from_intrinsics",
    "intrinsics_from_calibration",
    "intrinsics_vector",
    "robust_noise",
    "project_points",
    "project_with_intrinsics",
    "projection_factor",
    "projection_factor_maker",
    "gps_factor",
    "gcp_prior_factor",
    "calibration_prior_factor",
    "BehindCameraLog",
    "DEFAULT_HUBER_K",
    "DEFAULT_TUKEY_C",
]

F64 = NDArray[np.float64]

DEFAULT_HUBER_K = 1.345  #: Huber threshold on whitened residuals (95 % efficiency)
DEFAULT_TUKEY_C = 4.685  #: Tukey biweight threshold on whitened residuals (95 % efficiency)


class CalibrationModel(Enum):
    """GTSAM calibration class used for a camera: ``Cal3_S2`` (pinhole), ``Cal3DS2`` (Brown) or
    ``Cal3Fisheye`` (equidistant fisheye)."""

    PINHOLE = "pinhole"
    BROWN = "brown"
    FISHEYE = "fisheye"


Calibration = gtsam.Cal3_S2 | gtsam.Cal3DS2 | gtsam.Cal3Fisheye

#: calibration class -> (fixed-calibration factor, estimated-calibration factor, prior factor)
_FACTOR_CLASSES = {
    gtsam.Cal3_S2: (
        gtsam.GenericProjectionFactorCal3_S2,
        gtsam.GeneralSFMFactor2Cal3_S2,
        gtsam.PriorFactorCal3_S2,
    ),
    gtsam.Cal3DS2: (
        gtsam.GenericProjectionFactorCal3DS2,
        gtsam.GeneralSFMFactor2Cal3DS2,
        gtsam.PriorFactorCal3DS2,
    ),
    gtsam.Cal3Fisheye: (
        gtsam.GenericProjectionFactorCal3Fisheye,
        gtsam.GeneralSFMFactor2Cal3Fisheye,
        gtsam.PriorFactorCal3Fisheye,
    ),
}


def _factor_classes(calibration: Calibration) -> tuple[type, type, type]:
    try:
        return _FACTOR_CLASSES[type(calibration)]
    except KeyError:
        raise InvalidInputError(
            f"unsupported calibration type {type(calibration).__name__}; expected Cal3_S2, Cal3DS2 or Cal3Fisheye"
        ) from None


def calibration_model_for(
    intrinsics: FrameIntrinsics, self_calibrate: bool = False
) -> CalibrationModel:
    """Fisheye for a fisheye lens; Brown when the camera has distortion or its distortion is to
    be estimated; else pinhole."""
    if isinstance(intrinsics.distortion, FisheyeDistortion):
        return CalibrationModel.FISHEYE
    if self_calibrate or not intrinsics.distortion.is_zero:
        return CalibrationModel.BROWN
    return CalibrationModel.PINHOLE


def _check_no_k3(intrinsics: FrameIntrinsics) -> None:
    if isinstance(intrinsics.distortion, BrownDistortion) and intrinsics.distortion.k3 != 0.0:
        raise InvalidInputError(
            f"GTSAM Cal3DS2 has no k3 term; got k3={intrinsics.distortion.k3} "
            "(refit the distortion with k3 = 0 or use a 4-parameter Brown model)"
        )


def calibration_from_intrinsics(
    intrinsics: FrameIntrinsics, model: CalibrationModel
) -> Calibration:
    """The GTSAM calibration object of ``intrinsics`` (pixels in the internal convention)."""
    k = intrinsics
    d = k.distortion
    fisheye = isinstance(d, FisheyeDistortion)
    if fisheye != (model is CalibrationModel.FISHEYE):
        raise InvalidInputError(
            f"calibration model {model.value} does not fit a {type(d).__name__} lens "
            "(fisheye lenses need CalibrationModel.FISHEYE, and only they)"
        )
    if isinstance(d, FisheyeDistortion):
        return gtsam.Cal3Fisheye(k.fx_px, k.fy_px, 0.0, k.cx_px, k.cy_px, d.k1, d.k2, d.k3, d.k4)
    if model is CalibrationModel.PINHOLE:
        if not k.distortion.is_zero:
            raise InvalidInputError(
                "a pinhole (Cal3_S2) calibration cannot hold non-zero distortion"
            )
        return gtsam.Cal3_S2(k.fx_px, k.fy_px, 0.0, k.cx_px, k.cy_px)
    _check_no_k3(k)
    return gtsam.Cal3DS2(k.fx_px, k.fy_px, 0.0, k.cx_px, k.cy_px, d.k1, d.k2, d.p1, d.p2)


def intrinsics_from_calibration(
    calibration: Calibration, template: FrameIntrinsics
) -> FrameIntrinsics:
    """Intrinsics with the image size of ``template`` and the parameters of ``calibration``."""
    if isinstance(calibration, gtsam.Cal3Fisheye):
        # The wrapper's Cal3Fisheye.vector() returns only the 5 pinhole terms: use accessors.
        c = calibration
        fish = FisheyeDistortion(c.k1(), c.k2(), c.k3(), c.k4())
        return FrameIntrinsics(
            template.width_px, template.height_px, c.fx(), c.fy(), c.px(), c.py(), fish
        )
    v = np.asarray(calibration.vector(), dtype=float)
    dist = BrownDistortion()
    if v.size == 9:
        dist = BrownDistortion(k1=v[5], k2=v[6], p1=v[7], p2=v[8])
    return FrameIntrinsics(template.width_px, template.height_px, v[0], v[1], v[3], v[4], dist)


def intrinsics_vector(intrinsics: FrameIntrinsics) -> F64:
    """``(8,)``: fx_px, fy_px, cx_px, cy_px, k1, k2, p1, p2 (the :func:`project_points` layout;
    Brown and pinhole cameras only — fisheye cameras go through :func:`project_with_intrinsics`)."""
    k, d = intrinsics, intrinsics.distortion
    if not isinstance(d, BrownDistortion):
        raise InvalidInputError(
            "intrinsics_vector holds Brown coefficients only; use project_with_intrinsics for a fisheye camera"
        )
    return np.array([k.fx_px, k.fy_px, k.cx_px, k.cy_px, d.k1, d.k2, d.p1, d.p2])


def project_points(
    world_from_cam_rotation: ArrayLike,
    centre_world: ArrayLike,
    points_world: ArrayLike,
    intrinsics_k: ArrayLike,
) -> tuple[F64, F64]:
    """Project K points through K cameras (Cal3DS2 model without skew), vectorised.

    ``world_from_cam_rotation (K, 3, 3)``, ``centre_world (K, 3)``, ``points_world (K, 3)`` in
    one metric frame; ``intrinsics_k (K, 8)`` rows as :func:`intrinsics_vector`. Returns
    ``uv_px (K, 2)`` (internal convention; NaN behind the camera) and ``depth_m (K,)``.
    """
    r = np.asarray(world_from_cam_rotation, dtype=float)
    c = np.asarray(centre_world, dtype=float)
    p = np.asarray(points_world, dtype=float)
    q = np.asarray(intrinsics_k, dtype=float)
    if r.shape[1:] != (3, 3) or c.shape[1:] != (3,) or p.shape[1:] != (3,) or q.shape[1:] != (8,):
        raise InvalidInputError(
            f"project_points: shapes (K,3,3), (K,3), (K,3), (K,8) expected, got {r.shape}, {c.shape}, {p.shape}, {q.shape}"
        )
    pc = np.einsum("kji,kj->ki", r, p - c)  # R^T (P - C)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = pc[:, 0] / z
        y = pc[:, 1] / z
    fx, fy, cx, cy, k1, k2, p1, p2 = q.T
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * k2)
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    uv = np.column_stack([fx * xd + cx, fy * yd + cy])
    uv[~(z > 0)] = np.nan
    return uv, z


def project_with_intrinsics(
    world_from_cam_rotation: ArrayLike,
    centre_world: ArrayLike,
    points_world: ArrayLike,
    intrinsics: FrameIntrinsics,
) -> tuple[F64, F64]:
    """Project K points through K poses of one camera model (any lens: pinhole, Brown with k3,
    fisheye), vectorised; shapes as :func:`project_points`. Returns ``uv_px (K, 2)`` (NaN
    behind the camera) and ``depth_m (K,)``."""
    r = np.asarray(world_from_cam_rotation, dtype=float).reshape(-1, 3, 3)
    c = np.asarray(centre_world, dtype=float).reshape(-1, 3)
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    pc = np.einsum("kji,kj->ki", r, p - c)  # R^T (P - C)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = pc[:, 0] / z
        y = pc[:, 1] / z
    xd, yd, _ = intrinsics.distortion.distort(x, y)
    col, row = intrinsics.image_from_normalised(xd, yd)
    uv = np.column_stack([col, row])
    uv[~(z > 0)] = np.nan
    return uv, z


def robust_noise(
    base: gtsam.noiseModel.Base, loss: RobustLoss, threshold: float
) -> gtsam.noiseModel.Base:
    """Wrap ``base`` in a Huber or Tukey M-estimator on the whitened residual norm."""
    if loss is RobustLoss.NONE:
        return base
    if not threshold > 0:
        raise InvalidInputError(f"robust threshold must be positive, got {threshold}")
    if loss is RobustLoss.HUBER:
        est: gtsam.noiseModel.mEstimator.Base = gtsam.noiseModel.mEstimator.Huber.Create(threshold)
    else:
        est = gtsam.noiseModel.mEstimator.Tukey.Create(threshold)
    return gtsam.noiseModel.Robust.Create(est, base)


def projection_factor(
    uv_px: ArrayLike,
    noise: gtsam.noiseModel.Base,
    pose_key: int,
    point_key: int,
    calibration: Calibration,
    calibration_key: int | None = None,
) -> gtsam.NonlinearFactor:
    """A reprojection factor: fixed calibration (``GenericProjectionFactor``) or, with
    ``calibration_key``, a shared estimated one (``GeneralSFMFactor2``), for ``Cal3_S2``,
    ``Cal3DS2`` or ``Cal3Fisheye``. Residual order ``(dcol, drow)`` px; variables ``Pose3
    world_from_cam``, ``Point3`` (and the calibration)."""
    return projection_factor_maker(calibration, calibration_key)(
        np.asarray(uv_px, dtype=float).reshape(2), noise, pose_key, point_key
    )


def projection_factor_maker(
    calibration: Calibration, calibration_key: int | None = None
) -> Callable[[F64, gtsam.noiseModel.Base, int, int], gtsam.NonlinearFactor]:
    """``make(uv_px (2,), noise, pose_key, point_key)`` for many observations of one camera: the
    same factors as :func:`projection_factor`, with the class chosen once (graph building for
    10⁵ observations is Python-bound)."""
    fixed_cls, estimated_cls, _ = _factor_classes(calibration)
    if calibration_key is None:

        def make(
            uv: F64, noise: gtsam.noiseModel.Base, pose_key: int, point_key: int
        ) -> gtsam.NonlinearFactor:
            return fixed_cls(uv, noise, pose_key, point_key, calibration)

        return make

    def make2(
        uv: F64, noise: gtsam.noiseModel.Base, pose_key: int, point_key: int
    ) -> gtsam.NonlinearFactor:
        return estimated_cls(uv, noise, pose_key, point_key, calibration_key)

    return make2


def enu_diagonal_noise(sigma_h_m: float, sigma_v_m: float) -> gtsam.noiseModel.Base:
    """Diagonal ENU noise ``(σh, σh, σv)``; raises unless both sigmas are positive and finite."""
    if not (np.isfinite(sigma_h_m) and np.isfinite(sigma_v_m) and sigma_h_m > 0 and sigma_v_m > 0):
        raise InvalidInputError(
            f"sigmas must be positive and finite, got h={sigma_h_m}, v={sigma_v_m}"
        )
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_h_m, sigma_h_m, sigma_v_m]))


def gps_factor(
    pose_key: int,
    antenna_enu: ArrayLike,
    sigma_h_m: float,
    sigma_v_m: float,
    lever_arm_cam: ArrayLike | None = None,
    loss: RobustLoss = RobustLoss.NONE,
    threshold: float = DEFAULT_TUKEY_C,
) -> gtsam.NonlinearFactor:
    """GPS prior on the antenna position ``centre + R_world_from_cam @ lever_arm_cam``.

    Residual ``(dE, dN, dU)`` m, predicted − measured as GTSAM defines it (the sign does not matter
    for the cost); the variable is the image's ``Pose3``. Without a lever arm this is ``GPSFactor``.
    """
    gps = np.asarray(antenna_enu, dtype=float).reshape(3)
    noise = robust_noise(enu_diagonal_noise(sigma_h_m, sigma_v_m), loss, threshold)
    if lever_arm_cam is None or not np.any(np.asarray(lever_arm_cam, dtype=float)):
        return gtsam.GPSFactor(pose_key, gps, noise)
    return gtsam.GPSFactorArm(
        pose_key, gps, np.asarray(lever_arm_cam, dtype=float).reshape(3), noise
    )


def gcp_prior_factor(
    point_key: int,
    control_enu: ArrayLike,
    sigma_h_m: float,
    sigma_v_m: float,
    loss: RobustLoss = RobustLoss.NONE,
    threshold: float = DEFAULT_TUKEY_C,
) -> gtsam.NonlinearFactor:
    """Ground prior of a GCP (``PriorFactorPoint3``) with horizontal/vertical sigmas in ENU."""
    noise = robust_noise(enu_diagonal_noise(sigma_h_m, sigma_v_m), loss, threshold)
    return gtsam.PriorFactorPoint3(
        point_key, np.asarray(control_enu, dtype=float).reshape(3), noise
    )


def calibration_prior_factor(
    calibration_key: int,
    calibration: Calibration,
    sigma_focal_px: float,
    sigma_principal_px: float,
    sigma_distortion: float = 0.5,
) -> gtsam.NonlinearFactor:
    """Weak prior on a self-calibrated camera (keeps the skew at 0 with a tight sigma); the
    distortion coefficients (4 for Cal3DS2 and Cal3Fisheye) get ``sigma_distortion``."""
    _, _, prior_cls = _factor_classes(calibration)
    sig = [sigma_focal_px, sigma_focal_px, 1e-6, sigma_principal_px, sigma_principal_px]
    if not isinstance(calibration, gtsam.Cal3_S2):
        sig += [sigma_distortion] * 4
    return prior_cls(calibration_key, calibration, gtsam.noiseModel.Diagonal.Sigmas(np.array(sig)))


# ------------------------------------------------------------------ C++ console output

#: what GTSAM's reprojection factors print for a point behind the camera (GeneralSFMFactor2:
#: "Landmark p1 behind Camera x0"; GenericProjectionFactor with verboseCheirality: "... moved
#: behind camera x0")
_BEHIND_LINE = re.compile(
    rb"^CheiralityException: Landmark (\S+) (?:moved )?behind [Cc]amera (\S+)\s*$"
)
_EXAMPLES = 3  #: (point, image) examples kept for the summary


_LIBC: list[ctypes.CDLL | None] = []


def _flush_c_stdout() -> None:
    """Flush C stdio's ``stdout`` buffer (C++ ``std::cout`` writes through it), best effort."""
    if not _LIBC:
        try:
            _LIBC.append(ctypes.CDLL(None))
        except OSError:  # pragma: no cover (no process symbol table)
            _LIBC.append(None)
    libc = _LIBC[0]
    if libc is not None:
        try:
            libc.fflush(None)
        except AttributeError:  # pragma: no cover (no fflush symbol)
            pass


def _flush_python_stdout() -> None:
    try:
        sys.stdout.flush()
    except (OSError, ValueError, AttributeError):  # closed or replaced by an object without it
        pass


def _key_name(key: str, char: str, names: Sequence[str]) -> str:
    """``names[i]`` for GTSAM's key text ``f"{char}{i}"``; the key text itself otherwise."""
    if key[:1] == char and key[1:].isdigit() and int(key[1:]) < len(names):
        return names[int(key[1:])]
    return key


_REDIRECT_LOCK = threading.Lock()  # held by the one capture that redirects descriptor 1


class BehindCameraLog:
    """Counts GTSAM's C++ reports of points behind their camera made inside :meth:`capture`,
    and keeps them off the console.

    ``n_evaluations``: the lines captured (one per factor evaluation or linearisation with the
    point behind the camera); ``per_image`` / ``points``: GTSAM key texts (``x3`` / ``p12``).
    Any other text the calls print is passed on to file descriptor 1 unchanged.
    """

    def __init__(self) -> None:
        self.n_evaluations = 0
        self.per_image: Counter[str] = Counter()
        self.points: set[str] = set()
        self.examples: list[tuple[str, str]] = []  # (point key, image key), distinct points

    @contextmanager
    def capture(self) -> Iterator[None]:
        """Run the body with file descriptor 1 redirected to a temporary file (one redirection
        for the whole body: no cost per factor), restored in every case, then count what it
        received. Without a usable descriptor 1 the body runs uncaptured."""
        # descriptor 1 is the process's: one capture redirects it at a time. Another thread's
        # capture (threaded Dask workers) runs uncaptured meanwhile — its lines reach the active
        # capture's file and are counted and passed on there, never lost; nested captures alike
        if not _REDIRECT_LOCK.acquire(blocking=False):
            yield
            return
        try:
            _flush_python_stdout()
            _flush_c_stdout()
            try:
                saved = os.dup(1)
            except OSError:  # no descriptor 1 (a closed stdout): nothing to keep off it
                saved = -1
            if saved < 0:
                yield
                return
            try:
                with tempfile.TemporaryFile() as tmp:
                    os.dup2(tmp.fileno(), 1)
                    try:
                        yield
                    finally:
                        _flush_python_stdout()
                        _flush_c_stdout()
                        os.dup2(saved, 1)
                        self._parse(tmp)
            finally:
                os.close(saved)
        finally:
            _REDIRECT_LOCK.release()

    def _parse(self, f: IO[bytes]) -> None:
        """Count the lines of ``f`` (positioned at its end); write the others to descriptor 1."""
        if f.tell() == 0:
            return
        f.seek(0)
        other: list[bytes] = []
        for line in f:
            m = _BEHIND_LINE.match(line)
            if m is None:
                other.append(line)
                continue
            point, image = m.group(1).decode(errors="replace"), m.group(2).decode(errors="replace")
            self.n_evaluations += 1
            self.per_image[image] += 1
            if point not in self.points:
                self.points.add(point)
                if len(self.examples) < _EXAMPLES:
                    self.examples.append((point, image))
        if other:  # not ours to hide
            data = b"".join(other)
            while data:
                data = data[os.write(1, data) :]

    def summary(self, image_names: Sequence[str], point_names: Sequence[str]) -> str | None:
        """One sentence with the counts and a few (point, image) examples named as the block
        names them (``image_names[i]`` for key ``x{i}``, ``point_names[j]`` for ``p{j}``), or
        None when nothing was captured."""
        if not self.n_evaluations:
            return None
        ex = ", ".join(
            f"point {_key_name(p, 'p', point_names)} in {_key_name(i, 'x', image_names)}"
            for p, i in self.examples
        )
        most, n_most = self.per_image.most_common(1)[0]
        n, n_pts, n_img = self.n_evaluations, len(self.points), len(self.per_image)
        return (
            f"{n} evaluation{'s' * (n != 1)} of reprojection factors met a point behind its "
            f"camera ({n_pts} point{'s' * (n_pts != 1)} in {n_img} image{'s' * (n_img != 1)}, "
            f"most in {_key_name(most, 'x', image_names)}: {n_most}; e.g. {ex}); GTSAM counts "
            "such a reprojection as zero residual while the point stays behind"
        )

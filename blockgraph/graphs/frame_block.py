"""A frame-camera block (UAV / aerial): pure, validated data, and its GTSAM graph.

Index letters: ``i`` images, ``c`` cameras (intrinsics shared by images), ``j`` ground points,
``k`` image observations. Every coordinate is in the block's local ENU frame (``frame``), metres;
image coordinates are in the internal convention (0-based, pixel centre, ``(col, row)``).
Poses are ``world_from_cam`` (GTSAM's ``wTc``): ``points_enu = R @ points_cam + centre_enu``.

Check points are carried in the block (so that analysis can intersect them) but their image
observations never enter the graph.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.frame import (
    DEFAULT_TUKEY_C,
    CalibrationModel,
    RobustLoss,
    calibration_from_intrinsics,
    calibration_model_for,
    calibration_prior_factor,
    gcp_prior_factor,
    gps_factor,
    projection_factor_maker,
    robust_noise,
)
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import PointRole, check_sigmas
from blockgraph.sensors.frame import FrameIntrinsics

__all__ = [
    "PointRole",
    "FrameBlock",
    "FrameGraph",
    "GraphLosses",
    "pose_key",
    "point_key",
    "calibration_key",
    "build_frame_graph",
    "check_datum_after_weights",
    "COLLINEAR_SIGMAS",
    "FREE_ROLL_SIGMAS",
    "ControlLine",
    "control_line",
    "points_first_ordering",
    "triangulate_points",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def _keys(char: str, index: NDArray[np.int64]) -> list[int]:
    """Vectorised ``gtsam.symbol(char, i)`` (8-bit character, 56-bit index)."""
    return ((np.uint64(ord(char)) << np.uint64(56)) | np.asarray(index).astype(np.uint64)).tolist()


def pose_key(i: int) -> int:
    """GTSAM key of image ``i``'s ``Pose3 world_from_cam``."""
    return gtsam.symbol("x", i)


def point_key(j: int) -> int:
    """GTSAM key of ground point ``j``'s ``Point3`` (ENU)."""
    return gtsam.symbol("p", j)


def calibration_key(c: int) -> int:
    """GTSAM key of camera ``c``'s calibration (only when self-calibrating)."""
    return gtsam.symbol("k", c)


def _array(name: str, value: ArrayLike, shape: tuple[int, ...], dtype: type = float) -> NDArray:
    arr: NDArray[Any] = np.array(value, dtype=dtype)
    if arr.shape != shape:
        raise InvalidInputError(f"FrameBlock.{name}: expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class FrameBlock:
    """Images, cameras, ground points, observations and GPS of a frame-camera block.

    Images (I): ``image_names``, ``camera_index (I,)`` into ``cameras`` (C intrinsics: pinhole,
    Brown or fisheye lenses, each mapped to GTSAM ``Cal3_S2`` / ``Cal3DS2`` / ``Cal3Fisheye``),
    ``world_from_cam_rotation (I, 3, 3)`` and ``centre_enu (I, 3)`` — the initial poses.
    GPS (per image, NaN rows for images without GPS): ``gps_enu (I, 3)`` antenna positions,
    ``gps_sigma_h_m, gps_sigma_v_m (I,)``; ``lever_arm_cam (3,)`` antenna offset in camera axes.
    Points (J): ``point_names``, ``point_roles``, ``points_enu (J, 3)`` initial values,
    ``control_enu (J, 3)`` surveyed coordinates (NaN for ties), ``control_sigma_h_m,
    control_sigma_v_m (J,)``.
    Observations (K): ``obs_image (K,)``, ``obs_point (K,)``, ``obs_uv_px (K, 2)``,
    ``obs_sigma_px (K,)``; one observation per (image, point) pair.
    """

    frame: LocalFrame
    image_names: tuple[str, ...]
    cameras: tuple[FrameIntrinsics, ...]
    camera_index: I64
    world_from_cam_rotation: F64
    centre_enu: F64
    point_names: tuple[str, ...]
    point_roles: tuple[PointRole, ...]
    points_enu: F64
    control_enu: F64
    control_sigma_h_m: F64
    control_sigma_v_m: F64
    obs_image: I64
    obs_point: I64
    obs_uv_px: F64
    obs_sigma_px: F64
    gps_enu: F64
    gps_sigma_h_m: F64
    gps_sigma_v_m: F64
    lever_arm_cam: F64 = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        n_i, n_j = len(self.image_names), len(self.point_names)
        n_k = int(np.asarray(self.obs_image).size)
        if len(set(self.image_names)) != n_i:
            raise InvalidInputError("FrameBlock.image_names: duplicate image names")
        if len(set(self.point_names)) != n_j:
            raise InvalidInputError("FrameBlock.point_names: duplicate point names")
        if len(self.point_roles) != n_j:
            raise InvalidInputError(
                f"FrameBlock.point_roles: {len(self.point_roles)} roles for {n_j} points"
            )
        if not self.cameras:
            raise InvalidInputError("FrameBlock.cameras: at least one camera is required")
        spec = {
            "camera_index": ((n_i,), np.int64),
            "world_from_cam_rotation": ((n_i, 3, 3), float),
            "centre_enu": ((n_i, 3), float),
            "points_enu": ((n_j, 3), float),
            "control_enu": ((n_j, 3), float),
            "control_sigma_h_m": ((n_j,), float),
            "control_sigma_v_m": ((n_j,), float),
            "obs_image": ((n_k,), np.int64),
            "obs_point": ((n_k,), np.int64),
            "obs_uv_px": ((n_k, 2), float),
            "obs_sigma_px": ((n_k,), float),
            "gps_enu": ((n_i, 3), float),
            "gps_sigma_h_m": ((n_i,), float),
            "gps_sigma_v_m": ((n_i,), float),
            "lever_arm_cam": ((3,), float),
        }
        for name, (shape, dtype) in spec.items():
            object.__setattr__(self, name, _array(name, getattr(self, name), shape, dtype))
        if n_i and (self.camera_index.min() < 0 or self.camera_index.max() >= len(self.cameras)):
            raise InvalidInputError("FrameBlock.camera_index: index out of range of cameras")
        if n_k:
            if self.obs_image.min() < 0 or self.obs_image.max() >= n_i:
                raise InvalidInputError("FrameBlock.obs_image: image index out of range")
            if self.obs_point.min() < 0 or self.obs_point.max() >= n_j:
                raise InvalidInputError("FrameBlock.obs_point: point index out of range")
            pair = self.obs_image * max(n_j, 1) + self.obs_point
            uniq, counts = np.unique(pair, return_counts=True)
            if (counts > 1).any():
                k = int(uniq[counts > 1][0])
                raise InvalidInputError(
                    f"FrameBlock: duplicate observation of point {self.point_names[k % n_j]!r} "
                    f"in image {self.image_names[k // n_j]!r}"
                )
        for name in ("world_from_cam_rotation", "centre_enu", "obs_uv_px"):
            if not np.isfinite(getattr(self, name)).all():
                raise InvalidInputError(f"FrameBlock.{name}: values must be finite")
        check_sigmas(
            self.obs_sigma_px, "px",
            lambda k: f"FrameBlock.obs_sigma_px: the observation of {self.point_names[int(self.obs_point[k])]!r} "
            f"in {self.image_names[int(self.obs_image[k])]!r}",
        )  # fmt: skip
        ctrl = self.control_mask
        has = np.isfinite(self.control_enu).all(axis=1)
        if (ctrl & ~has).any():
            j = int(np.flatnonzero(ctrl & ~has)[0])
            raise InvalidInputError(
                f"FrameBlock: {self.point_roles[j].value} point {self.point_names[j]!r} has no coordinates"
            )
        gj = np.flatnonzero(self.gcp_mask)
        names = self.point_names
        check_sigmas(self.control_sigma_h_m[gj], "m", lambda q: f"FrameBlock: GCP {names[int(gj[q])]!r}: control_sigma_h_m")  # fmt: skip
        check_sigmas(self.control_sigma_v_m[gj], "m", lambda q: f"FrameBlock: GCP {names[int(gj[q])]!r}: control_sigma_v_m")  # fmt: skip
        g = self.has_gps
        # (an image without GPS has NaN or non-positive sigmas: has_gps leaves it out)
        gi = np.flatnonzero(g)
        images = self.image_names
        check_sigmas(self.gps_sigma_h_m[gi], "m", lambda q: f"FrameBlock: the GPS of image {images[int(gi[q])]!r}: gps_sigma_h_m")  # fmt: skip
        check_sigmas(self.gps_sigma_v_m[gi], "m", lambda q: f"FrameBlock: the GPS of image {images[int(gi[q])]!r}: gps_sigma_v_m")  # fmt: skip
        partial = np.isfinite(self.gps_enu).any(axis=1) & ~g
        if partial.any():
            raise InvalidInputError(
                f"FrameBlock.gps_enu: image {self.image_names[int(np.flatnonzero(partial)[0])]!r} has partial GPS"
            )

    # ------------------------------------------------------------------ views
    @property
    def n_images(self) -> int:
        return len(self.image_names)

    @property
    def n_points(self) -> int:
        return len(self.point_names)

    def _role_mask(self, role: PointRole) -> NDArray[np.bool_]:
        return np.array([r is role for r in self.point_roles], dtype=bool).reshape(-1)

    @property
    def gcp_mask(self) -> NDArray[np.bool_]:
        return self._role_mask(PointRole.GCP)

    @property
    def check_mask(self) -> NDArray[np.bool_]:
        return self._role_mask(PointRole.CHECK)

    @property
    def tie_mask(self) -> NDArray[np.bool_]:
        return self._role_mask(PointRole.TIE)

    @property
    def control_mask(self) -> NDArray[np.bool_]:
        return self.gcp_mask | self.check_mask

    @property
    def has_gps(self) -> NDArray[np.bool_]:
        return (
            np.isfinite(self.gps_enu).all(axis=1)
            & (self.gps_sigma_h_m > 0)
            & (self.gps_sigma_v_m > 0)
        )

    def image_index(self, name: str) -> int:
        try:
            return self.image_names.index(name)
        except ValueError:
            raise InvalidInputError(f"unknown image {name!r}") from None

    def with_poses(
        self,
        world_from_cam_rotation: ArrayLike,
        centre_enu: ArrayLike,
        points_enu: ArrayLike | None = None,
    ) -> FrameBlock:
        """A copy with other initial poses (and points)."""
        # float64 as __post_init__ makes them (it still copies and checks the shapes)
        pts = self.points_enu if points_enu is None else np.asarray(points_enu, dtype=float)
        return replace(
            self,
            world_from_cam_rotation=np.asarray(world_from_cam_rotation, dtype=float),
            centre_enu=np.asarray(centre_enu, dtype=float),
            points_enu=pts,
        )

    def with_roles(self, point_roles: tuple[PointRole, ...]) -> FrameBlock:
        """A copy with other point roles (e.g. a different GCP / check split)."""
        return replace(self, point_roles=tuple(point_roles))


@dataclass(frozen=True)
class GraphLosses:
    """Robust loss and threshold per residual family (image, GPS, GCP prior)."""

    image: RobustLoss = RobustLoss.NONE
    gps: RobustLoss = RobustLoss.NONE
    gcp: RobustLoss = RobustLoss.NONE
    threshold: float = DEFAULT_TUKEY_C

    @classmethod
    def uniform(cls, loss: RobustLoss, threshold: float) -> GraphLosses:
        return cls(loss, loss, loss, threshold)


@dataclass(frozen=True)
class FrameGraph:
    """A block's factor graph and the block row of each factor.

    ``obs_rows (F_obs,)`` are observation indices k, ``gps_rows`` image indices i, ``gcp_rows``
    point indices j, each in factor order; the graph holds the observation factors first, then GPS,
    then GCP priors, then calibration priors. ``point_used (J,)`` marks points with a variable.
    """

    graph: gtsam.NonlinearFactorGraph
    obs_rows: I64
    gps_rows: I64
    gcp_rows: I64
    point_used: NDArray[np.bool_]
    calibration_models: tuple[CalibrationModel, ...]
    self_calibrate: tuple[bool, ...]  # per camera

    @property
    def any_calibrated(self) -> bool:
        return any(self.self_calibrate)


def used_observations(block: FrameBlock) -> NDArray[np.bool_]:
    """Observations that enter the graph: not of check points, and of points that are
    determined (ties seen by ≥ 2 images, GCPs seen by ≥ 1)."""
    k_ok = ~block.check_mask[block.obs_point]
    counts = np.bincount(block.obs_point[k_ok], minlength=block.n_points)
    determined = (block.tie_mask & (counts >= 2)) | (block.gcp_mask & (counts >= 1))
    return k_ok & determined[block.obs_point]


#: Control positions (GPS centres, GCPs) are collinear when their rms spread across their best-fit
#: line is below this many times their median sigma in the direction a rotation about the line
#: moves them (:func:`control_line`): the rotation about the line is then weakly determined, by
#: little more than the control's noise. The one collinearity test of the weak-datum warning, of
#: the Helmert's orientation prior (:func:`blockgraph.graphs.frame_assembly.collinear_axis`) and,
#: with :data:`FREE_ROLL_SIGMAS`, of the refusal of GCP-only blocks.
COLLINEAR_SIGMAS = 2.0
#: GCPs alone (no GPS) whose spread across their line is below this many sigmas (and that fix the
#: tilt along it: :attr:`ControlLine.roll_free`) leave the rotation about the line undetermined
#: beyond their noise — a GCP's 1-sigma error turns the block by about 1 / sqrt(N) rad — and are
#: refused before solving and after a robust solve; between this and :data:`COLLINEAR_SIGMAS` they
#: are warned about (weak datum). The review's 3 GCPs 0.03 m off a 44 m line (2 / 5 cm sigmas:
#: 0.014 m rms across, 0.3 sigma) stopped at the iteration limit with check points 7 m off:
#: refused. A 522 m corridor's 8 GCPs alternating 1 m either side of its centre line (2 / 5 cm),
#: less than 1 % of their spread along it but 1.4 m (30 sigmas) across it, solve with check points
#: 50 m off the line at 3.5 cm plane / 25 cm height (a68c427's rule, across < 1 % of along,
#: refused them); 5 GCPs of 5 m sigmas 9.5 m rms across a 62 m line (1.9 sigma) solve, warned.
FREE_ROLL_SIGMAS = 1.0


@dataclass(frozen=True)
class ControlLine:
    """The line that control positions nearly lie on (:func:`control_line`): unit ``direction
    (3,)``, their rms spread ``across_m`` and ``along_m`` (m) about it, and ``sigma_m``, the
    median of their sigmas in the direction a rotation about the line (or across it) moves them:
    the normal of their best-fit plane, horizontal and vertical sigmas combined by its components
    (for control on flat ground: the vertical sigma)."""

    direction: F64
    across_m: float
    along_m: float
    sigma_m: float

    @property
    def roll_free(self) -> bool:
        """The rotation about the line is not determined beyond the noise (spread across it below
        :data:`FREE_ROLL_SIGMAS` sigmas) while the tilt along it is (spread along it at least
        :data:`COLLINEAR_SIGMAS` sigmas): collinearity is what leaves the datum free. False too
        when the sigmas fix neither tilt (e.g. hand-held GPS GCPs with Z = 0 and a 50 m vertical
        sigma, the real COPR kite block: horizontal control, whose tilt rests on the Helmert's
        upright start wherever the GCPs lie)."""
        return self.across_m < FREE_ROLL_SIGMAS * self.sigma_m and self.along_m >= COLLINEAR_SIGMAS * self.sigma_m  # fmt: skip


def control_line(positions: ArrayLike, sigma_h_m: ArrayLike, sigma_v_m: ArrayLike | None = None) -> ControlLine | None:  # fmt: skip
    """The :class:`ControlLine` of ``positions (N, 3)`` (ENU, m) when they are collinear: their rms
    spread across their best-fit line below :data:`COLLINEAR_SIGMAS` times the median of their
    sigmas in the direction a rotation about the line moves them — ``sigma_h_m (N,)``
    horizontally, ``sigma_v_m (N,)`` (default: ``sigma_h_m``) vertically, combined by that
    direction's components. A position's error e turns the control about the line by about e /
    across (a point a distance D off the line moves by about D e / across), so there the rotation
    is determined by little more than the noise; below :data:`FREE_ROLL_SIGMAS` not beyond it
    (:attr:`ControlLine.roll_free`). None for N < 3 (too few for a datum anyway) or well spread
    positions."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(pos) < 3:
        return None
    sh = np.broadcast_to(np.asarray(sigma_h_m, dtype=float), (len(pos),))
    sv = sh if sigma_v_m is None else np.broadcast_to(np.asarray(sigma_v_m, dtype=float), (len(pos),))  # fmt: skip
    _, sing, vt = np.linalg.svd(pos - pos.mean(axis=0), full_matrices=False)
    across, along = float(sing[1] / np.sqrt(len(pos))), float(sing[0] / np.sqrt(len(pos)))
    up2 = float(vt[2][2] ** 2)  # the vertical share of the direction a rotation moves them
    sigma = float(np.median(np.sqrt(sh**2 * (1.0 - up2) + sv**2 * up2)))
    if across < COLLINEAR_SIGMAS * sigma:
        return ControlLine(vt[0] / np.linalg.norm(vt[0]), across, along, sigma)
    return None


def _warn_weak_datum(block: FrameBlock, gps_rows: I64, gcp_rows: I64) -> None:
    """Log a warning when the absolute control (GPS centres and GCPs) is collinear
    (:func:`control_line`): the rotation about that line is then determined by little more than
    the noise (e.g. three street-level photos). (GCPs alone that fix the tilt along their line are refused by
    :func:`build_frame_graph` instead: :attr:`ControlLine.roll_free`.)"""
    line = control_line(
        np.vstack([block.gps_enu[gps_rows], block.control_enu[gcp_rows]]),
        np.concatenate([block.gps_sigma_h_m[gps_rows], block.control_sigma_h_m[gcp_rows]]),
        np.concatenate([block.gps_sigma_v_m[gps_rows], block.control_sigma_v_m[gcp_rows]]),
    )
    if line is not None:
        log.warning(
            "weak datum: GPS/GCP positions are nearly collinear (spread across the line %.3g m vs sigma %.3g m); "
            "the roll about that line is poorly determined — add GCPs off the line",
            line.across_m, line.sigma_m,
        )  # fmt: skip


#: at most this many rejected and kept control points are listed in the datum error
DATUM_LISTED = 8


def _gcp_line(block: FrameBlock, rows: I64) -> ControlLine | None:
    """:func:`control_line` of the GCPs ``rows`` when it leaves the datum free
    (:attr:`ControlLine.roll_free`), else None."""
    line = control_line(block.control_enu[rows], block.control_sigma_h_m[rows], block.control_sigma_v_m[rows])  # fmt: skip
    return line if line is not None and line.roll_free else None


def _line_words(line: ControlLine) -> str:
    return (
        f"{line.across_m:.3g} m rms across it vs {line.along_m:.3g} m along it, below "
        + ("their sigma" if FREE_ROLL_SIGMAS == 1 else f"{FREE_ROLL_SIGMAS:g} x their sigma")
        + f" ({line.sigma_m:.3g} m)"
    )


def _collinear_gcps_message(block: FrameBlock, rows: I64, line: ControlLine, lead: str) -> str:  # fmt: skip
    names = [block.point_names[j] for j in rows.tolist()]
    shown = ", ".join(names[:DATUM_LISTED]) + (f" and {len(names) - DATUM_LISTED} more" if len(names) > DATUM_LISTED else "")  # fmt: skip
    return (
        f"{lead}the {len(names)} GCPs ({shown}) lie on a line — {_line_words(line)} — and no image "
        "has GPS: nothing beyond the GCPs' noise fixes the block's rotation about that line, so the "
        "solution would turn about it (check points metres off, the adjustment at its iteration "
        f"limit). Add GCPs off the line (spread across it by more than {COLLINEAR_SIGMAS:g} sigmas, "
        "the more the better), or the photos' GPS (--gps)"
    )


def check_datum_after_weights(
    block: FrameBlock,
    obs_weight: ArrayLike,
    gps_weight: ArrayLike,
    gcp_weight: ArrayLike,
    gps_residual_enu: ArrayLike | None = None,
    gcp_residual_enu: ArrayLike | None = None,
    min_weight: float = 0.01,
) -> None:
    """Raise :class:`UnderconstrainedError` when the control the robust solve kept cannot fix the
    7-parameter datum (the pre-solve test in :func:`build_frame_graph` counts every prior).

    ``obs_weight (K,)``, ``gps_weight (I,)``, ``gcp_weight (J,)``: the final robust weights (0 for
    factors not in the graph); a prior or ray with weight below ``min_weight`` does not count.
    A surviving GPS centre gives 3 equations, a surviving GCP 3 with ≥ 2 surviving rays and 2
    with one; the datum needs 7 from ≥ 3 non-collinear positions. The message names the rejected
    control and its residual (``*_residual_enu``, measured − adjusted, when given).
    """
    w_obs = np.asarray(obs_weight, float)
    w_gps = np.asarray(gps_weight, float)
    w_gcp = np.asarray(gcp_weight, float)
    rays = np.bincount(block.obs_point[w_obs >= min_weight], minlength=block.n_points)
    used = used_observations(block)
    marked = np.bincount(block.obs_point[used], minlength=block.n_points)
    gps_in = block.has_gps
    gps_ok = gps_in & (w_gps >= min_weight)
    gcp_in = block.gcp_mask & (marked >= 1)
    gcp_ok = gcp_in & (w_gcp >= min_weight) & (rays >= 1)
    n_eq = 3 * int(gps_ok.sum()) + int(np.where(rays[gcp_ok] >= 2, 3, 2).sum())
    pos = np.vstack([block.gps_enu[gps_ok], block.control_enu[gcp_ok]])
    spread = np.linalg.svd(pos - pos.mean(axis=0), compute_uv=False) if len(pos) >= 3 else None
    # GCPs alone whose line leaves the roll about it free (ControlLine.roll_free), as the pre-solve
    # test in build_frame_graph says (the kept ones may be so where the given are not)
    line = None if gps_ok.any() else _gcp_line(block, np.flatnonzero(gcp_ok))
    if n_eq >= 7 and spread is not None and spread[1] > 1e-6 * max(spread[0], 1e-9) and line is None:  # fmt: skip
        return
    gps_res = None if gps_residual_enu is None else np.asarray(gps_residual_enu, float)
    gcp_res = None if gcp_residual_enu is None else np.asarray(gcp_residual_enu, float)
    rejected: list[str] = []
    for j in np.flatnonzero(gcp_in & ~gcp_ok).tolist():
        why = (
            "its marks were rejected"
            if rays[j] == 0
            else f"prior weight {w_gcp[j]:.2g}"
            + (
                f", residual {np.linalg.norm(gcp_res[j]):.3g} m"
                if gcp_res is not None and np.isfinite(gcp_res[j]).all()
                else ""
            )
            + f" vs sigma {block.control_sigma_h_m[j]:.3g}/{block.control_sigma_v_m[j]:.3g} m"
        )
        rejected.append(f"GCP {block.point_names[j]} ({why})")
    for i in np.flatnonzero(gps_in & ~gps_ok).tolist():
        res = (
            f"residual {np.linalg.norm(gps_res[i]):.3g} m, "
            if gps_res is not None and np.isfinite(gps_res[i]).all()
            else ""
        )
        rejected.append(
            f"GPS of {block.image_names[i]} ({res}sigma {block.gps_sigma_h_m[i]:.3g}/"
            f"{block.gps_sigma_v_m[i]:.3g} m)"
        )
    kept = [f"GCP {block.point_names[j]}" for j in np.flatnonzero(gcp_ok)]
    kept += [f"GPS of {block.image_names[i]}" for i in np.flatnonzero(gps_ok)]
    # (a 208-photo block listed every GPS: a 5 kB message)
    if len(rejected) > DATUM_LISTED:
        rejected = rejected[:DATUM_LISTED] + [f"and {len(rejected) - DATUM_LISTED} more"]
    if len(kept) > DATUM_LISTED:
        kept = kept[:DATUM_LISTED] + [f"and {len(kept) - DATUM_LISTED} more"]
    hints = []
    if (gcp_in & ~gcp_ok).any():
        hints.append("larger GCP sigmas (--gcp-sigma-h / --gcp-sigma-v)")
    if (gps_in & ~gps_ok).any():
        hints.append("larger GPS sigmas (--gps-sigma-h / --gps-sigma-v)")
    raise UnderconstrainedError(
        f"the robust adjustment rejected the control that fixes the datum: {'; '.join(rejected) or 'none'}. "
        f"What it kept ({', '.join(kept) or 'nothing'}; {n_eq} of the 7 equations needed, from "
        "non-collinear positions) cannot fix the block's position, orientation and scale, so the "
        "solution is arbitrary"
        + (f" (the kept GCPs lie on a line, {_line_words(line)}, and no GPS: nothing fixes the "
           "rotation about it)" if line else "")
        + f". Give {' or '.join(hints) or 'more control'} if the control is "
        "less accurate than its sigmas, or check the marks and coordinates of the rejected points.",
        ["datum.translation", "datum.rotation", "datum.scale"],
    )  # fmt: skip


def factor_rows(block: FrameBlock) -> tuple[I64, I64, I64, NDArray[np.bool_]]:
    """What :func:`build_frame_graph` puts in the graph: observation rows, images with a GPS
    prior, GCP rows (observed GCPs), and ``point_used (J,)``, the points with a variable."""
    obs_rows = np.flatnonzero(used_observations(block))
    gps_rows = np.flatnonzero(block.has_gps)
    point_used = np.zeros(block.n_points, dtype=bool)
    point_used[block.obs_point[obs_rows]] = True
    gcp_rows = np.flatnonzero(block.gcp_mask & point_used)
    return obs_rows, gps_rows, gcp_rows, point_used


def build_frame_graph(
    block: FrameBlock,
    losses: GraphLosses = GraphLosses(),
    self_calibrate: bool | Sequence[bool] = False,
    calibration_sigma_focal_px: float | None = None,
    warn_weak_datum: bool = True,
) -> FrameGraph:
    """The GTSAM graph of ``block``: one built-in factor per observation, GPS prior and GCP prior.

    Raises :class:`UnderconstrainedError` when the datum is not fixed (fewer than 3 images with
    GPS and fewer than 3 GCPs with observations; or no GPS and GCPs on a line that leaves the
    rotation about it free, :attr:`ControlLine.roll_free`, naming them) or when an image has no
    usable observation.
    ``warn_weak_datum``: log the nearly-collinear-control warning (once per solve, not per stage).
    """
    obs_rows, gps_rows, gcp_rows, point_used = factor_rows(block)
    obs_points = block.obs_point[obs_rows]
    seen = np.bincount(block.obs_image[obs_rows], minlength=block.n_images)
    if (seen == 0).any():
        free = [f"{block.image_names[i]}.pose" for i in np.flatnonzero(seen == 0)]
        raise UnderconstrainedError(f"{len(free)} images have no usable observation", free)
    if len(gps_rows) < 3 and len(gcp_rows) < 3:
        raise UnderconstrainedError(
            f"the datum is not fixed: {len(gps_rows)} images with GPS and {len(gcp_rows)} observed GCPs "
            "(need 3 of either)",
            ["datum.translation", "datum.rotation", "datum.scale"],
        )
    if not len(gps_rows):
        line = _gcp_line(block, gcp_rows)
        if line is not None:
            raise UnderconstrainedError(
                _collinear_gcps_message(block, gcp_rows, line, "the datum is not fixed: "),
                ["datum.rotation"],
            )
    if warn_weak_datum:
        _warn_weak_datum(block, gps_rows, gcp_rows)
    if isinstance(self_calibrate, (bool, np.bool_)):
        calib = (bool(self_calibrate),) * len(block.cameras)
    else:
        calib = tuple(bool(v) for v in self_calibrate)
        if len(calib) != len(block.cameras):
            raise InvalidInputError(
                f"self_calibrate: {len(calib)} flags for {len(block.cameras)} cameras"
            )
    models = tuple(
        calibration_model_for(cam, f) for cam, f in zip(block.cameras, calib, strict=True)
    )
    cals = [
        calibration_from_intrinsics(cam, m) for cam, m in zip(block.cameras, models, strict=True)
    ]
    graph = gtsam.NonlinearFactorGraph()
    unit_noise: dict[float, gtsam.noiseModel.Base] = {}
    img = block.obs_image[obs_rows]
    cam_of = block.camera_index[img]
    makers = [
        projection_factor_maker(cal, calibration_key(c) if calib[c] else None)
        for c, cal in enumerate(cals)
    ]
    sig = block.obs_sigma_px[obs_rows]
    for s in np.unique(sig).tolist():
        unit_noise[s] = robust_noise(
            gtsam.noiseModel.Isotropic.Sigma(2, s), losses.image, losses.threshold
        )
    uv = block.obs_uv_px[obs_rows]
    add = graph.add
    # Iterating the rows of uv (not uv[q]) and binding add halve this loop's cost (10⁵ factors).
    for uv_q, pk, jk, c, s in zip(
        uv, _keys("x", img), _keys("p", obs_points), cam_of.tolist(), sig.tolist(), strict=True
    ):
        add(makers[c](uv_q, unit_noise[s], pk, jk))
    for i in gps_rows.tolist():
        graph.add(
            gps_factor(
                pose_key(i),
                block.gps_enu[i],
                float(block.gps_sigma_h_m[i]),
                float(block.gps_sigma_v_m[i]),
                block.lever_arm_cam,
                losses.gps,
                losses.threshold,
            )
        )
    for j in gcp_rows.tolist():
        graph.add(
            gcp_prior_factor(
                point_key(j),
                block.control_enu[j],
                float(block.control_sigma_h_m[j]),
                float(block.control_sigma_v_m[j]),
                losses.gcp,
                losses.threshold,
            )
        )
    for c, cal in enumerate(cals):
        if calib[c]:
            focal = block.cameras[c].fx_px
            sf = (
                calibration_sigma_focal_px
                if calibration_sigma_focal_px is not None
                else 0.2 * focal
            )
            graph.add(calibration_prior_factor(calibration_key(c), cal, sf, 0.05 * focal))
    return FrameGraph(graph, obs_rows, gps_rows, gcp_rows, point_used, models, calib)


def points_first_ordering(block: FrameBlock, fgraph: FrameGraph) -> gtsam.Ordering:
    """Elimination order: every used ground point, then every pose, then the calibrations.

    Eliminating the points first is the Schur complement of bundle adjustment: each point's
    clique holds only the poses that see it, and what remains is the reduced camera system. It
    needs no graph partitioner (METIS / COLAMD on 10⁴ points cost 0.2–0.3 s per solve here).
    """
    keys = _keys("p", np.flatnonzero(fgraph.point_used)) + _keys("x", np.arange(block.n_images))
    keys += [calibration_key(c) for c, f in enumerate(fgraph.self_calibrate) if f]
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    return ordering


def initial_values(
    block: FrameBlock, fgraph: FrameGraph, intrinsics: tuple[FrameIntrinsics, ...] | None = None
) -> gtsam.Values:
    """``gtsam.Values`` with the block's initial poses, used points and (self-calibration) cameras."""
    values = gtsam.Values()
    for i in range(block.n_images):
        values.insert(
            pose_key(i),
            gtsam.Pose3(gtsam.Rot3(block.world_from_cam_rotation[i]), block.centre_enu[i]),
        )
    for j in np.flatnonzero(fgraph.point_used).tolist():
        values.insert(point_key(j), block.points_enu[j])
    cams = intrinsics if intrinsics is not None else block.cameras
    for c, (cam, m) in enumerate(zip(cams, fgraph.calibration_models, strict=True)):
        if fgraph.self_calibrate[c]:
            values.insert(calibration_key(c), calibration_from_intrinsics(cam, m))
    return values


def triangulate_points(
    block: FrameBlock,
    world_from_cam_rotation: ArrayLike | None = None,
    centre_enu: ArrayLike | None = None,
    cameras: tuple[FrameIntrinsics, ...] | None = None,
    obs_mask: ArrayLike | None = None,
) -> tuple[F64, NDArray[np.int64]]:
    """Multi-ray forward intersection of every point (least-squares ray midpoint), vectorised.

    Uses the block's (or the given) poses and intrinsics and the observations in ``obs_mask``
    (default all). Returns ``points_enu (J, 3)`` (NaN with fewer than 2 rays or degenerate
    geometry) and ``n_rays (J,)``.
    """
    rot = (
        block.world_from_cam_rotation
        if world_from_cam_rotation is None
        else np.asarray(world_from_cam_rotation, float)
    )
    cen = block.centre_enu if centre_enu is None else np.asarray(centre_enu, float)
    cams = block.cameras if cameras is None else cameras
    mask = np.ones(block.obs_image.size, bool) if obs_mask is None else np.asarray(obs_mask, bool)
    k = np.flatnonzero(mask)
    i, j = block.obs_image[k], block.obs_point[k]
    uv = block.obs_uv_px[k]
    dirs_cam = np.empty((k.size, 3))
    cam_of = block.camera_index[i]
    for c, cam in enumerate(cams):
        sel = cam_of == c
        if not sel.any():
            continue
        xd = (uv[sel, 0] - cam.cx_px) / cam.fx_px
        yd = (uv[sel, 1] - cam.cy_px) / cam.fy_px
        x, y = cam.distortion.undistort(xd, yd)
        dirs_cam[sel] = np.column_stack([x, y, np.ones_like(x)])
    d = np.einsum("kab,kb->ka", rot[i], dirs_cam)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ok = np.isfinite(d).all(axis=1)
    d, i, j = d[ok], i[ok], j[ok]
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (K,3,3) I - d d^T
    a = np.zeros((block.n_points, 3, 3))
    b = np.zeros((block.n_points, 3))
    np.add.at(a, j, proj)
    np.add.at(b, j, np.einsum("kab,kb->ka", proj, cen[i]))
    n_rays = np.bincount(j, minlength=block.n_points)
    out = np.full((block.n_points, 3), np.nan)
    good = n_rays >= 2
    if good.any():
        cond = np.linalg.cond(a[good])
        sub = np.flatnonzero(good)[cond < 1e8]
        out[sub] = np.linalg.solve(a[sub], b[sub][:, :, None])[:, :, 0]
    return out, n_rays

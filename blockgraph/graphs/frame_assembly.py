"""Assemble a :class:`~blockgraph.graphs.frame_block.FrameBlock` from a reconstruction, GPS and control.

Inputs are plain data, independent of file formats (readers in ``io/`` produce them):

* :class:`FrameModelParts` — a reconstruction in its own frame (COLMAP, OpenSfM, or the
  incremental initialiser in :mod:`blockgraph.features.initialise`);
* GPS per image as geodetic ``lonlath (I, 3)`` (EPSG:4979, ellipsoidal heights);
* :class:`ControlPoints` — GCPs and check points, geodetic, with sigmas and image observations.

:func:`assemble_frame_block` builds the local ENU frame (at the GPS or control centroid), moves an
OpenSfM-style georeferenced model into it exactly (ECEF round trip), or brings an arbitrary SfM
frame into it with a 7-parameter Helmert from the GPS centres (else from GCPs intersected in the
model frame), with one robust refit.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.helmert import Similarity3, similarity_robust
from blockgraph.graphs.frame_block import FrameBlock, PointRole, triangulate_points
from blockgraph.sensors.frame import FrameIntrinsics

__all__ = [
    "FrameModelParts",
    "ControlPoints",
    "FrameDefaults",
    "FrameInputs",
    "assemble_frame_block",
    "robust_helmert",
    "near_miss",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FrameModelParts:
    """A reconstruction as blockgraph arrays (model frame, internal pixel convention).

    Images ``(I,)``: ``image_names``, ``camera_index`` into ``cameras``, ``world_from_cam_rotation
    (I, 3, 3)``, ``centre (I, 3)``. Points ``(J,)``: ``point_names``, ``points_xyz (J, 3)``.
    Observations ``(K,)``: ``obs_image``, ``obs_point``, ``obs_uv_px (K, 2)``.
    """

    image_names: tuple[str, ...]
    cameras: tuple[FrameIntrinsics, ...]
    camera_index: NDArray[np.int64]
    world_from_cam_rotation: F64
    centre: F64
    point_names: tuple[str, ...]
    points_xyz: F64
    obs_image: NDArray[np.int64]
    obs_point: NDArray[np.int64]
    obs_uv_px: F64


@dataclass(frozen=True)
class ControlPoints:
    """Surveyed points ``(P,)``: ``names``, ``roles`` (GCP or CHECK), ``lonlath (P, 3)``
    (EPSG:4979, ellipsoidal heights), ``sigma_h_m, sigma_v_m (P,)`` (NaN = default); image
    observations ``(M,)``: ``obs_point`` (index into names), ``obs_image`` (image names),
    ``obs_uv_px (M, 2)`` internal convention."""

    names: tuple[str, ...]
    roles: tuple[PointRole, ...]
    lonlath: F64
    sigma_h_m: F64
    sigma_v_m: F64
    obs_point: NDArray[np.int64]
    obs_image: tuple[str, ...]
    obs_uv_px: F64

    def __post_init__(self) -> None:
        n = len(self.names)
        if len(set(self.names)) != n:
            dup = sorted({x for x in self.names if self.names.count(x) > 1})
            raise InvalidInputError(
                f"control points: duplicate names {dup[:5]} (GCP and check files must not share names)"
            )
        if len(self.roles) != n or any(r is PointRole.TIE for r in self.roles):
            raise InvalidInputError("control points: one role per point, GCP or CHECK")
        for name, shape in (("lonlath", (n, 3)), ("sigma_h_m", (n,)), ("sigma_v_m", (n,))):
            if np.shape(getattr(self, name)) != shape:
                raise InvalidInputError(
                    f"ControlPoints.{name}: expected shape {shape}, got {np.shape(getattr(self, name))}"
                )
        m = len(self.obs_image)
        if np.shape(self.obs_point) != (m,) or np.shape(self.obs_uv_px) != (m, 2):
            raise InvalidInputError("ControlPoints: observation arrays disagree in length")

    @classmethod
    def empty(cls) -> ControlPoints:
        return cls(
            (),
            (),
            np.zeros((0, 3)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, np.int64),
            (),
            np.zeros((0, 2)),
        )

    def concatenate(self, other: ControlPoints) -> ControlPoints:
        """Both sets of points (names must not repeat)."""
        n = len(self.names)
        return ControlPoints(
            self.names + other.names, self.roles + other.roles, np.vstack([self.lonlath, other.lonlath]),
            np.concatenate([self.sigma_h_m, other.sigma_h_m]), np.concatenate([self.sigma_v_m, other.sigma_v_m]),
            np.concatenate([self.obs_point, n + np.asarray(other.obs_point, np.int64)]), self.obs_image + other.obs_image,
            np.vstack([self.obs_uv_px, other.obs_uv_px]),
        )  # fmt: skip


@dataclass(frozen=True)
class FrameDefaults:
    """Default sigmas (used where a file gives none); echoed in report.json ``options``."""

    image_sigma_px: float = 1.0
    gcp_sigma_h_m: float = 0.02
    gcp_sigma_v_m: float = 0.05
    gps_sigma_h_m: float = 3.0
    gps_sigma_v_m: float = 5.0


@dataclass(frozen=True)
class FrameInputs:
    """Everything read from files, before the block is built.

    ``parts``: the model (its frame: ``model_frame`` ENU, or None for an arbitrary SfM frame).
    ``gps_lonlath (I, 3)``: per image of ``parts`` (NaN rows without GPS), EPSG:4979;
    ``gps_sigma_h_m, gps_sigma_v_m (I,)`` (NaN = default). ``control``: GCPs and check points.
    """

    parts: FrameModelParts
    model_frame: LocalFrame | None
    gps_lonlath: F64
    gps_sigma_h_m: F64
    gps_sigma_v_m: F64
    control: ControlPoints | None = None


def near_miss(name: str, valid: Sequence[str]) -> str | None:
    """The name in ``valid`` that ``name`` most likely meant to be: equal ignoring case, or with
    or without the file extension (``IMG_0031`` / ``img_0031.JPG`` for ``IMG_0031.jpg``); None
    when there is none (a mark in a photo the block does not hold is not a near miss)."""
    key = name.strip().lower()
    stem = key.rsplit(".", 1)[0] if "." in key else key
    for v in valid:
        lv = v.lower()
        if lv == key or lv.rsplit(".", 1)[0] == stem:
            return v
    return None


def robust_helmert(
    source: F64, target: F64, sigma: F64, names: Sequence[str] | None = None
) -> tuple[Similarity3, NDArray[np.bool_], float]:
    """Helmert fit robust to one blunder among >= 4 pairs (:func:`similarity_robust`: least median
    of squares over 3-point subsets, then least squares on the consistent pairs). Returns the
    transform, ``keep (N,)`` and the RMS (m) of the kept pairs. ``names`` (N,) name the pairs in the
    log and in errors."""
    labels = list(names) if names is not None else [str(q) for q in range(len(source))]
    try:
        fit, keep = similarity_robust(source, target, sigma)
    except UnderconstrainedError as exc:
        raise UnderconstrainedError(f"{exc} (points: {', '.join(labels)})", exc.free) from None
    if (~keep).any():
        res_all = target - fit.transform.apply(source)
        log.warning(
            "Helmert georeferencing rejected %s (residual %s m against the other %d)",
            ", ".join(labels[q] for q in np.flatnonzero(~keep)),
            ", ".join(f"{np.linalg.norm(res_all[q]):.3g}" for q in np.flatnonzero(~keep)),
            int(keep.sum()),
        )
    res = target - fit.transform.apply(source)
    return fit.transform, keep, float(np.sqrt(np.mean(np.sum(res[keep] ** 2, axis=1))))


def assemble_frame_block(
    inputs: FrameInputs, defaults: FrameDefaults = FrameDefaults()
) -> tuple[FrameBlock, dict[str, Any]]:
    """Build the :class:`FrameBlock` in a local ENU frame; returns it and a dict of georeferencing
    information (Helmert parameters, which data fixed the datum) for the report."""
    p = inputs.parts
    n_img = len(p.image_names)
    cp = inputs.control if inputs.control is not None else ControlPoints.empty()
    names, roles, ctrl_llh, ctrl_sh, ctrl_sv = (
        cp.names,
        cp.roles,
        cp.lonlath,
        cp.sigma_h_m,
        cp.sigma_v_m,
    )
    ctrl_obs = list(zip(cp.obs_point.tolist(), cp.obs_image, cp.obs_uv_px, strict=True))
    has_gps = np.isfinite(inputs.gps_lonlath).all(axis=1)
    ref = inputs.gps_lonlath[has_gps] if has_gps.any() else ctrl_llh
    if len(ref) == 0:
        if inputs.model_frame is None:
            raise UnderconstrainedError(
                "no GPS and no GCPs: the model's datum cannot be fixed", ["datum"]
            )
        frame = inputs.model_frame
    else:
        frame = LocalFrame(
            float(np.mean(ref[:, 0])), float(np.mean(ref[:, 1])), float(np.mean(ref[:, 2]))
        )
    gps_enu = np.full((n_img, 3), np.nan)
    if has_gps.any():
        g = inputs.gps_lonlath[has_gps]
        gps_enu[has_gps] = frame.enu_from_geodetic(g[:, 0], g[:, 1], g[:, 2])
    ctrl_enu = frame.enu_from_geodetic(ctrl_llh[:, 0], ctrl_llh[:, 1], ctrl_llh[:, 2]).reshape(
        -1, 3
    )
    # Model frame -> this ENU frame.
    rot, cen, pts = p.world_from_cam_rotation, p.centre, p.points_xyz
    if inputs.model_frame is not None and inputs.model_frame != frame:
        mf = inputs.model_frame
        r = frame.enu_from_ecef_rotation @ mf.enu_from_ecef_rotation.T
        cen = frame.enu_from_ecef(mf.ecef_from_enu(cen))
        pts = frame.enu_from_ecef(mf.ecef_from_enu(pts)) if len(pts) else pts
        rot = np.einsum("ab,ibc->iac", r, rot)
    # Observations: model tie points, then control points.
    img_index = {n: i for i, n in enumerate(p.image_names)}
    tie_names = tuple(f"tie:{n}" for n in p.point_names)
    n_tie = len(tie_names)
    c_obs = [(j, img_index[im], uv) for j, im, uv in ctrl_obs if im in img_index]
    dropped = sorted({im for _, im, _ in ctrl_obs if im not in img_index})
    misses = {im: near_miss(im, p.image_names) for im in dropped}
    misnamed = {im: v for im, v in misses.items() if v is not None}
    if misnamed:
        log.warning(
            "%d control images match no image of the model but differ from one only in case or "
            "extension (left out): %s",
            len(misnamed),
            ", ".join(f"{im!r} (did you mean {v!r}?)" for im, v in list(misnamed.items())[:10]),
        )
    if dropped:
        log.info(
            "%d control observations are in images not in the model: %s",
            len(ctrl_obs) - len(c_obs),
            dropped[:10],
        )
    obs_image = np.concatenate([p.obs_image, np.array([i for _, i, _ in c_obs], np.int64)])
    obs_point = np.concatenate([p.obs_point, n_tie + np.array([j for j, _, _ in c_obs], np.int64)])
    obs_uv = np.vstack([p.obs_uv_px, np.array([uv for _, _, uv in c_obs], float).reshape(-1, 2)])
    control = np.vstack([np.full((n_tie, 3), np.nan), ctrl_enu])
    sig_h = np.concatenate(
        [np.full(n_tie, np.nan), np.where(np.isfinite(ctrl_sh), ctrl_sh, defaults.gcp_sigma_h_m)]
    )
    sig_v = np.concatenate(
        [np.full(n_tie, np.nan), np.where(np.isfinite(ctrl_sv), ctrl_sv, defaults.gcp_sigma_v_m)]
    )
    gps_sh = np.where(
        np.isfinite(inputs.gps_sigma_h_m), inputs.gps_sigma_h_m, defaults.gps_sigma_h_m
    )
    gps_sv = np.where(
        np.isfinite(inputs.gps_sigma_v_m), inputs.gps_sigma_v_m, defaults.gps_sigma_v_m
    )

    def make(rot_: F64, cen_: F64, pts_: F64) -> FrameBlock:
        return FrameBlock(
            frame=frame, image_names=p.image_names, cameras=p.cameras, camera_index=p.camera_index,
            world_from_cam_rotation=rot_, centre_enu=cen_, point_names=tie_names + names,
            point_roles=(PointRole.TIE,) * n_tie + roles, points_enu=pts_, control_enu=control,
            control_sigma_h_m=sig_h, control_sigma_v_m=sig_v, obs_image=obs_image, obs_point=obs_point,
            obs_uv_px=obs_uv, obs_sigma_px=np.full(obs_image.size, defaults.image_sigma_px),
            gps_enu=gps_enu, gps_sigma_h_m=gps_sh, gps_sigma_v_m=gps_sv,
        )  # fmt: skip

    init_pts = np.vstack([pts.reshape(-1, 3), ctrl_enu])
    block = make(rot, cen, init_pts)
    info: dict[str, Any] = {
        "frame": {"lon0_deg": frame.lon0_deg, "lat0_deg": frame.lat0_deg, "h0_m": frame.h0_m}
    }
    # Helmert: model -> map, from GPS centres, else from intersected GCPs.
    src = tgt = sig = None
    src_names: list[str] = []
    how = None
    georeferenced = (
        inputs.model_frame is not None
    )  # e.g. OpenSfM: already aligned to its GPS / GCPs
    if has_gps.sum() >= 3 and not georeferenced:
        src, tgt = cen[has_gps], gps_enu[has_gps]
        sig = np.column_stack([gps_sh, gps_sh, gps_sv])[has_gps]
        src_names = [p.image_names[i] for i in np.flatnonzero(has_gps)]
        how = "gps"
    gcp_idx = np.flatnonzero(np.array([r is PointRole.GCP for r in block.point_roles]))
    if how is None and gcp_idx.size >= 3 and not georeferenced:
        tri, n_rays = triangulate_points(block, obs_mask=block.control_mask[block.obs_point])
        ok = gcp_idx[(n_rays[gcp_idx] >= 2) & np.isfinite(tri[gcp_idx]).all(axis=1)]
        if ok.size >= 3:
            src, tgt = tri[ok], control[ok]
            sig = np.column_stack([sig_h[ok], sig_h[ok], sig_v[ok]])
            src_names = [block.point_names[j] for j in ok]
            how = "gcp"
    if how is not None:
        assert src is not None and tgt is not None and sig is not None  # set together with how
        try:
            h, keep, rms = robust_helmert(src, tgt, sig, src_names)
        except UnderconstrainedError as exc:
            if inputs.model_frame is None:
                raise UnderconstrainedError(
                    f"cannot georeference the model: {exc}", exc.free
                ) from None
            h, keep, rms, how = (
                Similarity3.identity(),
                np.ones(len(src), np.bool_),
                float("nan"),
                None,
            )
        if how is not None:
            block = make(
                h.apply_rotation(rot),
                h.apply(cen),
                np.vstack([h.apply(pts.reshape(-1, 3)), ctrl_enu]),
            )
            info["helmert"] = {
                "from": how, "scale": h.scale, "rotation": h.rotation.tolist(), "translation_m": h.translation.tolist(),
                "n_points": int(len(src)), "n_rejected": int((~keep).sum()), "rms_m": rms,
                "rejected": [src_names[q] for q in np.flatnonzero(~keep)],
            }  # fmt: skip
    elif inputs.model_frame is None:
        raise UnderconstrainedError(
            "the model is in an arbitrary frame and neither 3 GPS positions nor 3 GCPs seen in 2 images "
            "are available to georeference it", ["datum"],
        )  # fmt: skip
    return block, info

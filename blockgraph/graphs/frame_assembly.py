"""Assemble a :class:`~blockgraph.graphs.frame_block.FrameBlock` from a reconstruction, GPS and control.

Inputs are plain data, independent of file formats (readers in ``io/`` produce them):

* :class:`FrameModelParts` — a reconstruction in its own frame (COLMAP, OpenSfM, or the
  incremental initialiser in :mod:`blockgraph.features.initialise`);
* GPS per image as geodetic ``lonlath (I, 3)`` (EPSG:4979, ellipsoidal heights);
* :class:`ControlPoints` — GCPs and check points, geodetic, with sigmas and image observations.

:func:`assemble_frame_block` builds the local ENU frame (at the GPS or control centroid), moves an
OpenSfM-style georeferenced model into it exactly (ECEF round trip), or brings an arbitrary SfM
frame into it with a 7-parameter Helmert from the GPS centres (else from GCPs intersected in the
model frame), with one robust refit. When those positions are nearly collinear the Helmert leaves
the rotation about their line to the noise (three street photos once came out upside down); an
orientation prior (:func:`upright_rotation_about_line`, OpenSfM's ``align_orientation_prior``
"horizontal") then fixes it: photos are upright, looking down-forward.

When the GPS georeferences the model, the GCPs are then checked against it
(:func:`gcps_against_gps`): GCPs whose marks intersect hundreds of metres or kilometres (and
many sigmas) horizontally from their surveyed coordinates mean a wrong CRS line, swapped lon/lat
or a wrong ``--gps-crs`` in one of the two files, and are refused (:class:`InvalidInputError`)
before anything is solved (before: a GCP file in the next UTM zone, 450 km off, adjusted with
exit 0, every GCP mark rejected as an outlier and no word). GCPs off only vertically (by hundreds
of metres) mean GPS altitudes on another reference (above the take-off point, barometric), which
the GCPs fix: a warning naming it and --gps-sigma-v.

The warnings logged while a block is assembled (the Helmert's rejected pairs, the weak-datum
orientation prior) are kept in ``info["warnings"]`` as well, for report.json.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.helmert import Similarity3, similarity_robust
from blockgraph.graphs.frame_block import FrameBlock, PointRole, control_line, triangulate_points
from blockgraph.graphs.observations import OBSERVATION_TOLERANCE_PX
from blockgraph.sensors.frame import FrameIntrinsics

__all__ = [
    "FrameModelParts",
    "ControlPoints",
    "FrameDefaults",
    "FrameInputs",
    "assemble_frame_block",
    "robust_helmert",
    "near_miss",
    "name_hint",
    "no_image_match_message",
    "match_image_names",
    "MARK_SLACK_PX",
    "keypoint_slack_px",
    "mark_outside_image",
    "check_control_marks",
    "UprightAlignment",
    "upright_rotation_about_line",
    "collinear_axis",
    "ControlOffsets",
    "gcps_against_gps",
    "logged_warnings",
    "FAR_CONTROL_H_M",
    "FAR_CONTROL_V_M",
    "FAR_CONTROL_SIGMAS",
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
    ``obs_uv_px (M, 2)`` internal convention; ``obs_where (M,)``: where each mark was read
    (``gcp_list.txt, line 4``; "" unknown), for messages, or None; ``obs_source (M,)``: the file
    each mark was read from ("" unknown), or None: a file none of whose marks is in a photo of the
    model is refused (:func:`assemble_frame_block`)."""

    names: tuple[str, ...]
    roles: tuple[PointRole, ...]
    lonlath: F64
    sigma_h_m: F64
    sigma_v_m: F64
    obs_point: NDArray[np.int64]
    obs_image: tuple[str, ...]
    obs_uv_px: F64
    obs_where: tuple[str, ...] | None = None
    obs_source: tuple[str, ...] | None = None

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
        for name in ("obs_where", "obs_source"):
            if getattr(self, name) is not None and len(getattr(self, name)) != m:
                raise InvalidInputError(
                    f"ControlPoints: {name} disagrees with the observations in length"
                )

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
        where = source = None
        if self.obs_where is not None or other.obs_where is not None:
            where = (self.obs_where or ("",) * len(self.obs_image)) + (other.obs_where or ("",) * len(other.obs_image))  # fmt: skip
        if self.obs_source is not None or other.obs_source is not None:
            source = (self.obs_source or ("",) * len(self.obs_image)) + (other.obs_source or ("",) * len(other.obs_image))  # fmt: skip
        return ControlPoints(
            self.names + other.names, self.roles + other.roles, np.vstack([self.lonlath, other.lonlath]),
            np.concatenate([self.sigma_h_m, other.sigma_h_m]), np.concatenate([self.sigma_v_m, other.sigma_v_m]),
            np.concatenate([self.obs_point, n + np.asarray(other.obs_point, np.int64)]), self.obs_image + other.obs_image,
            np.vstack([self.obs_uv_px, other.obs_uv_px]), where, source,
        )  # fmt: skip

    def where(self, k: int) -> str:
        """Mark ``k`` for a message: ``observation (image, point)``, after its file and line when
        known (the wording of :meth:`~blockgraph.graphs.observations.ImageObservations.where`)."""
        what = f"observation ({self.obs_image[k]!r}, {self.names[int(self.obs_point[k])]!r})"
        src = self.obs_where[k] if self.obs_where is not None else ""
        return f"{src}: {what}" if src else what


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
    #: where the GPS and the GCPs were read from (file names), named in the errors
    gps_source: str | None = None
    gcp_source: str | None = None


@contextmanager
def logged_warnings(logger: str = "blockgraph") -> Iterator[list[str]]:
    """Collect the WARNING (and worse) records of ``logger`` and its children while the block
    runs, as their messages (the records still reach the console as before): what a run warned
    about, for report.json ``warnings``."""
    out: list[str] = []

    class _Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            out.append(record.getMessage())

    handler = _Collect(logging.WARNING)
    lg = logging.getLogger(logger)
    lg.addHandler(handler)
    try:
        yield out
    finally:
        lg.removeHandler(handler)


#: GCPs whose marks intersect farther than this horizontally from their surveyed coordinates (m)
#: and :data:`FAR_CONTROL_SIGMAS` times their combined sigmas, in a block the GPS georeferences,
#: are in another place than the photos: a wrong CRS line (the next UTM zone is ~450 km off, a
#: local datum such as ED50 100-200 m), lon/lat swapped (thousands of km) or a wrong --gps-crs —
#: an input error. Beyond the vertical floor only (m, and the sigmas) it is the GPS heights'
#: reference: EXIF altitudes above the take-off point or barometric ones are off by the site's
#: height (hundreds of metres), exactly what the GCPs fix — a warning. A consumer GPS is off by
#: metres, a geoid height error by tens of metres (the undulation stays within -106..+85 m): the
#: vertical floor leaves those to the robust adjustment.
FAR_CONTROL_H_M = 100.0
FAR_CONTROL_V_M = 250.0
FAR_CONTROL_SIGMAS = 20.0


@dataclass(frozen=True)
class ControlOffsets:
    """The GCPs against the GPS-georeferenced block: ``names (P,)`` of the GCPs marked in 2 or
    more photos, ``offset_enu (P, 3)`` surveyed − intersected (block ENU, m), ``far (P,)``
    horizontally beyond both :data:`FAR_CONTROL_H_M` and :data:`FAR_CONTROL_SIGMAS` times
    ``sigma_h_m (P,)`` (GCP and median GPS sigma combined), ``high (P,)`` vertically beyond both
    :data:`FAR_CONTROL_V_M` and :data:`FAR_CONTROL_SIGMAS` times ``sigma_v_m (P,)``."""

    names: tuple[str, ...]
    offset_enu: F64
    far: NDArray[np.bool_]
    sigma_h_m: F64
    sigma_v_m: F64
    high: NDArray[np.bool_]

    @property
    def mostly_far(self) -> bool:
        """More than half of the GCPs far horizontally (one blunder is the robust adjustment's to
        reject)."""
        return bool(len(self.names) and int(self.far.sum()) > len(self.names) / 2)

    @property
    def mostly_high(self) -> bool:
        """More than half of the GCPs off vertically beyond :data:`FAR_CONTROL_V_M` (and the
        sigmas): the GPS heights' reference, not the GCPs' place."""
        return bool(len(self.names) and int(self.high.sum()) > len(self.names) / 2)

    @property
    def median_distance_m(self) -> float:
        return float(np.median(np.linalg.norm(self.offset_enu, axis=1)))


def gcps_against_gps(block: FrameBlock, gps_sigma_h_m: float, gps_sigma_v_m: float) -> ControlOffsets | None:  # fmt: skip
    """Intersect every GCP of ``block`` (georeferenced by its GPS) from its marks and compare
    with its surveyed coordinates (:class:`ControlOffsets`); None when no GCP is marked in two
    photos. ``gps_sigma_h_m``, ``gps_sigma_v_m``: the GPS sigmas (median) the block rests on."""
    tri, n_rays = triangulate_points(block, obs_mask=block.gcp_mask[block.obs_point])
    js = np.flatnonzero(block.gcp_mask & (n_rays >= 2) & np.isfinite(tri).all(axis=1))
    if not js.size:
        return None
    off = block.control_enu[js] - tri[js]
    sh = np.hypot(block.control_sigma_h_m[js], gps_sigma_h_m)
    sv = np.hypot(block.control_sigma_v_m[js], gps_sigma_v_m)
    dh, dv = np.hypot(off[:, 0], off[:, 1]), np.abs(off[:, 2])
    # horizontal only: a vertical-only disagreement is the GPS heights' reference (EXIF altitude
    # above the take-off point, barometric), which the GCPs fix (before: refused as a wrong CRS
    # line or lon/lat swapped)
    far = (dh > FAR_CONTROL_H_M) & (dh > FAR_CONTROL_SIGMAS * sh)
    high = (dv > FAR_CONTROL_V_M) & (dv > FAR_CONTROL_SIGMAS * sv)
    return ControlOffsets(tuple(block.point_names[j] for j in js), off, far, sh, sv, high)


#: GCPs that agree with one another but lie this many times their combined sigma (and 1 m) from
#: where the GPS puts them, all in one direction, are warned about before the solve
SHIFTED_CONTROL_SIGMAS = 10.0


def _shifted_control_warning(off: ControlOffsets, inputs: FrameInputs) -> str | None:
    """The warning for GCPs offset as a whole from the block the GPS georeferences — below the
    refusal of :data:`FAR_CONTROL_H_M`, yet far beyond the sigmas (a datum, epoch or CRS
    difference, a biased GPS): the robust solve then rejects one side or both, and its datum
    error could only blame the sigmas. None when the offsets do not share one direction."""
    if len(off.names) < 2 or off.mostly_far:
        return None
    m = off.offset_enu.mean(axis=0)
    rms = float(np.sqrt(np.mean(np.sum(off.offset_enu**2, axis=1))))
    sig = float(np.median(np.hypot(off.sigma_h_m, off.sigma_v_m)))
    dist = float(np.linalg.norm(m))
    if not (dist > max(1.0, SHIFTED_CONTROL_SIGMAS * sig) and dist > 0.7 * rms):
        return None
    gcps = f"--gcps {inputs.gcp_source}" if inputs.gcp_source else "the GCPs"
    gps = f"--gps {inputs.gps_source}" if inputs.gps_source else "the GPS"
    return (
        f"{gcps} and {gps} disagree as a whole: the {len(off.names)} GCPs marked in 2 or more photos lie "
        f"{_distance(dist)} (mean E {m[0]:.3g}, N {m[1]:.3g}, U {m[2]:.3g} m, surveyed - intersected) from where "
        f"their marks intersect in the block the GPS georeferences, {dist / sig:.0f} times their combined "
        "sigma: another datum, epoch or CRS in one of them, or a biased GPS. The adjustment will reject "
        "one side or both; fix the coordinates, or let the GCPs fix the datum with GPS sigmas above the "
        "offset (--gps-sigma-h / --gps-sigma-v)"
    )


def _high_control_warning(off: ControlOffsets, inputs: FrameInputs) -> str:
    """The warning for GCPs that agree with the GPS horizontally but lie hundreds of metres
    above or below where their marks intersect: the GPS heights' reference."""
    gcps = f"--gcps {inputs.gcp_source}" if inputs.gcp_source else "the GCPs"
    gps = f"--gps {inputs.gps_source}" if inputs.gps_source else "the GPS"
    dv = off.offset_enu[off.high, 2]
    med = float(np.median(dv))
    return (
        f"{gcps} and {gps} disagree in height: {int(off.high.sum())} of the {len(off.names)} GCPs "
        f"marked in 2 or more photos lie {_distance(abs(med))} {'above' if med > 0 else 'below'} "
        f"(median) where their marks intersect in the block the GPS georeferences, while they agree "
        f"horizontally (beyond {FAR_CONTROL_V_M:.0f} m and {FAR_CONTROL_SIGMAS:.0f} times their "
        f"vertical sigmas, GCP and GPS: {float(np.median(off.sigma_v_m)):.3g} m). The GPS altitudes' "
        "reference is likely wrong: EXIF altitudes above the take-off point or barometric, or above "
        "the geoid read as ellipsoidal (--gps-crs, --geoid-undulation). The GCPs fix the heights; "
        f"give the GPS a vertical sigma that covers the offset (--gps-sigma-v, e.g. "
        f"{_distance(abs(med))}, or the sigma_v_m column of {gps}, which --gps-sigma-v only "
        "fills where empty) or correct its heights, else the GPS pulls the block off them"
    )


def _distance(m: float) -> str:
    return f"{m / 1000:.4g} km" if abs(m) >= 1000 else f"{m:.3g} m"


def _swapped_distance(lonlath: F64, other: F64) -> tuple[float, float] | None:
    """Distances (m) from the median of ``other (M, 3)`` to the median of ``lonlath (N, 3)``
    (both EPSG:4979) as given and with its lon and lat exchanged; None when they cannot be."""
    a = np.nanmedian(lonlath, axis=0)
    b = np.nanmedian(other, axis=0)
    if not (np.isfinite(a).all() and np.isfinite(b).all()) or abs(a[0]) > 90.0:
        return None
    frame = LocalFrame(float(b[0]), float(b[1]), float(b[2]))
    d = float(np.linalg.norm(frame.enu_from_geodetic(a[0], a[1], a[2])))
    return d, float(np.linalg.norm(frame.enu_from_geodetic(a[1], a[0], a[2])))


def _far_control_error(off: ControlOffsets, inputs: FrameInputs, gps_llh: F64, gcp_llh: F64) -> InvalidInputError:  # fmt: skip
    gcps = f"--gcps {inputs.gcp_source}" if inputs.gcp_source else "the GCPs"
    gps = f"--gps {inputs.gps_source}" if inputs.gps_source else "the GPS"
    far = off.far
    med = np.median(off.offset_enu[far], axis=0)
    named = [f"{n} {_distance(float(np.linalg.norm(o)))}" for n, o, f in zip(off.names, off.offset_enu, far, strict=True) if f]  # fmt: skip
    swaps = []
    for what, a, b in ((gps, gps_llh, gcp_llh), (gcps, gcp_llh, gps_llh)):
        d = _swapped_distance(a, b)
        if d is not None and d[1] < min(0.01 * d[0], 20_000.0):
            swaps.append(f"x and y of {what} exchanged put the two {_distance(d[1])} apart")
    if swaps:  # (either exchange brings them together: which file is wrong, only its user knows)
        cause = (
            f"lon and lat swapped in one of the two files ({'; '.join(swaps)}): check the x, y column "
            f"order of {gps} (x = lon, y = lat for --gps-crs EPSG:4979) and of {gcps} (x = easting or "
            "lon first)"
        )
    else:
        cause = (
            f"a wrong CRS line in {gcps} (its first line: e.g. EPSG:32633 for EPSG:32632, the next UTM "
            "zone, puts points ~450 km away; a local datum such as ED50 100-200 m), x and y (lon/lat, "
            f"easting/northing) swapped in either file, or a wrong --gps-crs for {gps}"
        )
    return InvalidInputError(
        f"{gcps} and {gps} disagree: {int(far.sum())} of the {len(off.names)} GCPs marked in 2 or more "
        f"photos lie {_distance(off.median_distance_m)} (median) from where their marks intersect in the "
        f"block the GPS georeferences ({', '.join(named[:5])}{', ...' if len(named) > 5 else ''}; median "
        f"surveyed - intersected: east {_distance(float(med[0]))}, north {_distance(float(med[1]))}, up "
        f"{_distance(float(med[2]))}), beyond {FAR_CONTROL_H_M:.0f} m and {FAR_CONTROL_SIGMAS:.0f} times "
        f"their sigmas (GCP and GPS: {float(np.median(off.sigma_h_m)):.3g} m horizontal, "
        f"{float(np.median(off.sigma_v_m)):.3g} m vertical). Both cannot be right; the likely cause: {cause}"
    )


#: how far (px) a control mark may lie outside its image (``[-0.5, size - 0.5]``, 0-based pixel
#: centres): :data:`blockgraph.graphs.observations.OBSERVATION_TOLERANCE_PX`, the one rule
MARK_SLACK_PX = OBSERVATION_TOLERANCE_PX


def keypoint_slack_px(width_px: int, height_px: int) -> float:
    """How far (px) a keypoint of OpenSfM's ``tracks.csv`` may lie outside its ``width_px x
    height_px`` image (``[-0.5, size - 0.5]``, 0-based pixel centres) before the reader refuses it:
    2 px or 1 % of the larger side, whichever is more — the rounding of OpenSfM's normalised
    coordinates, and some slack (its tracks are keypoints of the original, distorted photos). A
    keypoint farther out is a corrupt file. COLMAP's ``images.txt`` has its own, wider rule
    (:data:`blockgraph.io.colmap.KEYPOINT_OUTSIDE_IMAGES`: an undistorted model's border keypoints
    lie far outside its cropped image)."""
    return max(2.0, 0.01 * max(width_px, height_px))


def mark_outside_image(image: str, col: float, row: float, width_px: int, height_px: int) -> str | None:  # fmt: skip
    """The words for a mark at ``col, row`` (0-based pixel centres) outside its ``width_px x
    height_px`` image by more than :data:`MARK_SLACK_PX` — as ``blockgraph update`` refuses one —
    or None when it is inside."""
    s = MARK_SLACK_PX
    if -0.5 - s <= col <= width_px - 0.5 + s and -0.5 - s <= row <= height_px - 0.5 + s:
        return None
    return (
        f"col {col:.6g}, row {row:.6g} lies outside image {image!r} ({width_px} x {height_px} px: col in "
        f"[-0.5, {width_px - 0.5}], row in [-0.5, {height_px - 0.5}], 0-based pixel centres)"
    )


def check_control_marks(control: ControlPoints, sizes: dict[str, tuple[int, int]]) -> None:
    """Refuse (:class:`InvalidInputError`, naming file, line and image size) the marks of
    ``control`` that lie outside their image: ``sizes`` maps image names to ``(width_px,
    height_px)``; marks in other images are not looked at. Before: `adjust frame` adjusted a mark
    at row -20 (a 4.6 m check height error) and ended one at col 5000 of a 4272 px photo in a
    robust adjustment that blamed another GCP, where `blockgraph update` refused both."""
    bad = []
    for k, (im, uv) in enumerate(zip(control.obs_image, control.obs_uv_px, strict=True)):
        if im in sizes:
            text = mark_outside_image(im, float(uv[0]), float(uv[1]), *sizes[im])
            if text is not None:
                bad.append(f"{control.where(k)}: {text}")
    if bad:
        more = f" (and {len(bad) - 5} more such marks)" if len(bad) > 5 else ""
        raise InvalidInputError(
            f"{'; '.join(bad[:5])}{more}: a mistyped coordinate, col/row swapped or the wrong image"
        )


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


def _file_name(name: str) -> str:
    """The file name of an image name that may carry folders (``images/IMG_0037.jpg``)."""
    return name.replace("\\", "/").rsplit("/", 1)[-1]


def _path_ends_with(a: str, b: str) -> bool:
    """One of the two image paths is the other with folders in front (``/``-separated parts)."""
    pa, pb = a.replace("\\", "/").split("/"), b.replace("\\", "/").split("/")
    short, long = (pa, pb) if len(pa) <= len(pb) else (pb, pa)
    return long[len(long) - len(short) :] == short


def match_image_names(names: Sequence[str], valid: Sequence[str]) -> tuple[dict[str, str], dict[str, list[str]]]:  # fmt: skip
    """The names of ``names`` that are not in ``valid`` but name one of its photos by file name
    alone — a folder prefix on either side (``images/IMG_0037.jpg`` for ``IMG_0037.jpg``, as a
    gcp_list written beside the photo folder has them) — when that is unambiguous: ``(matched,
    ambiguous)``, ``matched`` mapping such names to the photo of ``valid``, ``ambiguous`` the
    names left unmatched to the photos they could mean (several photos of ``valid`` share that
    file name, or several names of ``names`` would be the same photo)."""
    have = set(valid)
    by_file: dict[str, list[str]] = {}
    for v in valid:
        by_file.setdefault(_file_name(v), []).append(v)
    # a prefix on one side only: one path ends with the other (``101MEDIA/DJI_0001.JPG`` is not
    # ``100MEDIA/DJI_0001.JPG``: DJI restarts its numbering in each folder — review 9)
    want = {n: [v for v in by_file.get(_file_name(n), []) if _path_ends_with(n, v)]
            for n in dict.fromkeys(names) if n not in have}  # fmt: skip
    claims: dict[str, list[str]] = {}
    for n, vs in want.items():
        if len(vs) == 1:
            claims.setdefault(vs[0], []).append(n)
    matched: dict[str, str] = {}
    ambiguous: dict[str, list[str]] = {}
    taken = set(names) & have  # a photo named exactly too is not taken again by file name
    for n, vs in want.items():
        if len(vs) == 1 and len(claims[vs[0]]) == 1 and vs[0] not in taken:
            matched[n] = vs[0]
        elif vs:
            ambiguous[n] = vs
    return matched, ambiguous


def _one_char_off(a: str, b: str) -> bool:
    """``b`` is ``a`` with one character more — not a digit, unless a padding zero leading a
    number (``IMG_001`` / ``IMG_0001``): unpadded photo numbers differ by one digit (``2.jpg`` /
    ``25.jpg``, ``DJI_12`` / ``DJI_125``: other photos, not typos — review 9)."""

    def typo(i: int) -> bool:
        if not b[i].isdigit():
            return True
        pad = b[i] == "0" and i + 1 < len(b) and b[i + 1].isdigit()
        return pad and (i == 0 or not b[i - 1].isdigit())

    return len(b) == len(a) + 1 and any(b[:i] + b[i + 1 :] == a and typo(i) for i in range(len(b)))


def name_hint(name: str, valid: Sequence[str]) -> str | None:
    """What ``name`` (an image name not in ``valid``) probably meant, for a message: the name
    equal ignoring case or extension (:func:`near_miss`), the same file name in another folder,
    or one character dropped or added — as ``repr`` (or ``one of 'a', 'b'``); None otherwise. Not
    the closest name of ``valid`` by spelling: survey photos share one name width, so a
    neighbour's name (``24.jpg`` for ``25.jpg``, a photo that did not register) is no typo."""
    v = near_miss(name, valid)
    if v is not None:
        return repr(v)
    f = _file_name(name)
    same = [b for b in valid if _file_name(b) == f or near_miss(f, [_file_name(b)]) is not None]
    if not same:
        same = [b for b in valid if _one_char_off(name, b) or _one_char_off(b, name)]
    if len(same) <= 1:
        return repr(same[0]) if same else None
    return "one of " + ", ".join(map(repr, same[:3])) + (", ..." if len(same) > 3 else "")


def no_image_match_message(what: str, names: Sequence[str], valid: Sequence[str], verb: str = "names") -> str:  # fmt: skip
    """The message for a file all of whose ``names`` (the image names of its ``what``: ``"control
    marks"``, ``"GPS rows"``, one per item) are in none of the model's images ``valid``: the count,
    the first few names (with :func:`name_hint`'s guess), the model's names, and — when names
    differ from the model's only in case or extension — that, since image names match exactly.
    ``verb`` joins them (``none of the 8 control marks is in a photo of the model``); the callers
    put the file in front. Before: a warning, then "GCPs: 0 pts" and exit 0."""
    distinct = list(dict.fromkeys(names))
    shown = []
    for nm in distinct[:5]:
        h = name_hint(nm, valid)
        shown.append(f"{nm!r} (did you mean {h}?)" if h else repr(nm))
    more = f" and {len(distinct) - 5} more" if len(distinct) > 5 else ""
    model = ", ".join(map(repr, list(valid)[:5])) + (", ..." if len(valid) > 5 else "")
    near = [(nm, v) for nm in distinct if (v := near_miss(nm, valid)) is not None]
    why = ""
    if near:
        nm, v = near[0]
        how = "case" if nm.lower() == v.lower() else "extension"
        share = "all" if len(near) == len(distinct) else f"{len(near)}"
        why = (
            f"; {share} of these {len(distinct)} image names differ from the model's only in case or "
            f"extension (e.g. {nm!r} for {v!r}: the {how}): image names must match the model's "
            "exactly — rename them"
        )
    n = len(names)
    return (
        f"none of the {n} {what} {verb} a photo of the model: all {n} {what} are in images the model "
        f"does not hold, e.g. {', '.join(shown)}{more} ({len(distinct)} images); the model's "
        f"{len(valid)} images are {model}{why}"
    )


def _control_in_model(cp: ControlPoints, image_names: Sequence[str]) -> ControlPoints:
    """``cp`` with its image names that name a photo of the model by file name alone
    (:func:`match_image_names`) replaced by the model's (said once, as a warning); what is left
    out warned about: names that could mean several photos, near misses (with the name meant),
    and a control list none of whose marks is in a photo of the model."""
    matched, ambiguous = match_image_names(cp.obs_image, image_names)
    if matched:
        log.warning(
            "%d image names of the control match the model's photos by file name only (a folder "
            "prefix ignored; matched): %s",
            len(matched),
            ", ".join(f"{a!r} -> {b!r}" for a, b in list(matched.items())[:5])
            + (", ..." if len(matched) > 5 else ""),
        )
        cp = replace(cp, obs_image=tuple(matched.get(im, im) for im in cp.obs_image))
    if ambiguous:
        log.warning(
            "%d image names of the control match several of the model's photos by file name "
            "(left out; give the model's names): %s",
            len(ambiguous),
            ", ".join(f"{a!r} (one of {', '.join(map(repr, b[:3]))})" for a, b in list(ambiguous.items())[:5]),
        )  # fmt: skip
    have = set(image_names)
    dropped = [im for im in dict.fromkeys(cp.obs_image) if im not in have and im not in ambiguous]
    hints = {im: h for im in dropped if (h := name_hint(im, image_names)) is not None}
    if hints:
        log.warning(
            "%d control images match no image of the model but are close to one (left out): %s",
            len(hints),
            ", ".join(f"{im!r} (did you mean {v}?)" for im, v in list(hints.items())[:10]),
        )
    by_source: dict[str, list[str]] = {}
    for src, im in zip(cp.obs_source or ("",) * len(cp.obs_image), cp.obs_image, strict=True):
        by_source.setdefault(src, []).append(im)
    for src, ims in by_source.items():  # a file none of whose marks is in a photo of the model
        if not any(im in have or im in ambiguous for im in ims):
            raise InvalidInputError(
                f"{src or 'control points'}: "
                + no_image_match_message("control marks", ims, image_names, "is in")
            )
    return cp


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


UP_ENU = np.array([0.0, 0.0, 1.0])
#: The cameras' x axes must make at least this angle with the line (rms of its sine) for "x
#: horizontal" to fix the rotation about it: an x axis along the line stays as tilted whatever the
#: rotation (nadir photos with the image width along the flight line, facades shot sideways from a
#: street). The same angle bounds the down-forward fallback (a near-vertical line: a heading).
MIN_ACROSS_LINE_DEG = 10.0
_N_GRID = 720  # 0.5 degree steps, then a bounded 1-D refinement


def collinear_axis(points_enu: F64, sigma_h_m: F64, sigma_v_m: F64 | None = None) -> tuple[F64, float] | None:  # fmt: skip
    """``(direction (3,), spread_m)`` of the line that ``points_enu (N, 3)`` nearly lie on, by the
    one collinearity rule (:func:`~blockgraph.graphs.frame_block.control_line`: rms spread
    across it below twice the median of their sigmas in the direction a rotation about it moves
    them, ``sigma_h_m (N,)`` horizontally, ``sigma_v_m`` vertically, default ``sigma_h_m``) — that
    of the "weak datum" warning and (with ``FREE_ROLL_SIGMAS``) of the refusal of collinear GCPs
    in :mod:`blockgraph.graphs.frame_block`, here on the pairs of the Helmert. None for N < 3 or
    well-spread points."""
    line = control_line(points_enu, sigma_h_m, sigma_v_m)
    return None if line is None else (line.direction, line.across_m)


def _rotation_about(axis: F64, angle_rad: float) -> F64:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


@dataclass(frozen=True)
class UprightAlignment:
    """The rotation by ``angle_rad`` about the line through ``pivot_enu (3,)`` along the unit
    ``axis_enu (3,)`` that makes a block's photos upright (:func:`upright_rotation_about_line`).

    ``criterion``: what fixed the angle — ``"x_horizontal"`` (the prior), ``"down_forward"`` (the
    x axes lie along the line: the cameras' mean (y + z) axis made to point down) or ``"none"``
    (a near-vertical line, whose rotation is a heading no prior on "up" sees: angle 0).
    ``x_tilt_rms_deg_*``: rms elevation of the cameras' x axes, before and after;
    ``yz_up_*``: mean ``(y_cam + z_cam)·up / √2`` (negative: looking down-forward), before and after.
    """

    angle_rad: float
    axis_enu: F64
    pivot_enu: F64
    criterion: Literal["x_horizontal", "down_forward", "none"]
    x_tilt_rms_deg_before: float
    x_tilt_rms_deg_after: float
    yz_up_before: float
    yz_up_after: float

    @property
    def rotation(self) -> F64:
        return _rotation_about(self.axis_enu, self.angle_rad)

    @property
    def similarity(self) -> Similarity3:
        """The rotation about the line as a :class:`Similarity3` (ENU → ENU)."""
        r = self.rotation
        return Similarity3(1.0, r, self.pivot_enu - r @ self.pivot_enu)

    def as_dict(self) -> dict[str, Any]:
        return {
            "prior": "horizontal", "criterion": self.criterion, "angle_deg": float(np.degrees(self.angle_rad)),
            "axis_enu": self.axis_enu.tolist(), "pivot_enu_m": self.pivot_enu.tolist(),
            "x_tilt_rms_deg_before": self.x_tilt_rms_deg_before, "x_tilt_rms_deg_after": self.x_tilt_rms_deg_after,
            "yz_up_before": self.yz_up_before, "yz_up_after": self.yz_up_after,
        }  # fmt: skip


def upright_rotation_about_line(
    world_from_cam_rotation: F64, axis_enu: F64, pivot_enu: F64
) -> UprightAlignment:
    """The rotation about a line (``axis_enu (3,)`` through ``pivot_enu (3,)``) that makes photos
    ``world_from_cam_rotation (I, 3, 3)`` (ENU, camera axes x right, y down, z forward) upright.

    Why: a Helmert from (nearly) collinear positions fixes everything but the rotation about their
    line, which the noise decides — as often upside down as not. OpenSfM then re-levels the whole
    model with an orientation prior (``align_orientation_prior``, default "horizontal": the
    cameras' x and z axes horizontal, −y up). Here only the one free angle is set, from the part of
    that prior that holds for street and aerial photos alike — **photos are taken upright**, each
    camera's image x axis (along the rows) horizontal — and the side "y (down the image) points
    down" decides between the two solutions, extended to nadir photos as below.

    The angle: a world vector ``v`` rotated by θ about the unit ``u`` (Rodrigues) has the height
    ``up·R(θ)v = cos θ (up·v − (u·up)(u·v)) + sin θ up·(u×v) + (u·up)(u·v)``, so the mean squared
    elevation of the x axes, ``S(θ) = mean_i (up·R(θ)x_i)²``, is a trigonometric polynomial of
    degree 2: at most two minima. For a horizontal line they are 180° apart with equal S (a
    rotation by π about a horizontal ``u`` maps ``v`` to ``2(u·v)u − v``: same x elevation up to
    sign, every height reversed); for a tilted line they differ but remain "upright" and
    "upside down". They are found on a 0.5° grid and refined (bounded Brent).

    The choice between them: the cameras look down-forward. A camera pitched α below the horizon
    with x horizontal has ``y·up = −cos α`` and ``z·up = −sin α``, so
    ``(y + z)·up = −(cos α + sin α) = −√2 cos(α − 45°)``: negative for every α in (−45°, 135°) —
    upright street photos (α ≈ 0, also when tilted up to a facade by < 45°), oblique and nadir
    aerial photos (α = 90°) alike — and, about a horizontal line, positive by the same amount once
    flipped. The minimum with the lower ``mean_i (y_i + z_i)·up`` is taken (one vote over all
    cameras).

    When the x axes lie along the line (sin of their angle to it below ``MIN_ACROSS_LINE_DEG``
    rms), no rotation about it tilts them and S is flat; the angle then makes the mean (y + z) axis
    point as far down as it can (45° below the horizon for cameras perpendicular to the line:
    within 45° of both street and nadir photos; a warning says so). A near-vertical line (its
    rotation is a heading, invisible to both) keeps angle 0.

    Photos taken with the camera held sideways are upright as displayed: blockgraph's pixel grid is
    the displayed one (EXIF Orientation applied, :func:`blockgraph.io.exif.read_exif`), so their x
    axis is horizontal too. A model imported with stored-grid cameras of such photos (or a camera
    really rolled 90°) breaks the prior.
    """
    from scipy.optimize import minimize_scalar

    rot = np.asarray(world_from_cam_rotation, dtype=float).reshape(-1, 3, 3)
    u = np.asarray(axis_enu, dtype=float) / np.linalg.norm(axis_enu)
    pivot = np.asarray(pivot_enu, dtype=float).reshape(3)

    def height_coefficients(v: F64) -> tuple[F64, F64, F64]:
        along = (v @ u) * float(u @ UP_ENU)
        return v @ UP_ENU - along, np.cross(u, v) @ UP_ENU, along

    px, qx, cx = height_coefficients(rot[:, :, 0])
    pb, qb, cb = height_coefficients((rot[:, :, 1] + rot[:, :, 2]) / np.sqrt(2.0))

    def x_up(th: F64 | float) -> F64:
        t = np.asarray(th, dtype=float)[..., None]
        return np.cos(t) * px + np.sin(t) * qx + cx

    def s_of(th: F64 | float) -> F64:
        return np.mean(x_up(th) ** 2, axis=-1)

    def v_of(th: F64 | float) -> F64:
        t = np.asarray(th, dtype=float)[..., None]
        return np.mean(np.cos(t) * pb + np.sin(t) * qb + cb, axis=-1)

    def refine(f: Any, th0: float, step: float) -> float:
        r = minimize_scalar(
            lambda t: float(f(t)), bounds=(th0 - step, th0 + step), method="bounded",
            options={"xatol": 1e-10},
        )  # fmt: skip
        return float(r.x) if float(f(r.x)) <= float(f(th0)) else th0

    grid = np.linspace(0.0, 2.0 * np.pi, _N_GRID, endpoint=False)
    step = float(grid[1])
    s_grid, v_grid = s_of(grid), v_of(grid)
    floor = np.sin(np.radians(MIN_ACROSS_LINE_DEG))
    criterion: Literal["x_horizontal", "down_forward", "none"]
    if np.sqrt(max(float(s_grid.max() - s_grid.min()), 0.0)) >= floor:
        criterion = "x_horizontal"
        minima = np.flatnonzero((s_grid <= np.roll(s_grid, 1)) & (s_grid < np.roll(s_grid, -1)))
        candidates = [refine(s_of, float(grid[k]), step) for k in minima]
        angle = min(candidates, key=lambda t: float(v_of(t)))
    elif 0.5 * float(v_grid.max() - v_grid.min()) >= floor:
        criterion = "down_forward"
        angle = refine(v_of, float(grid[int(np.argmin(v_grid))]), step)
    else:
        criterion, angle = "none", 0.0
    angle = float(np.angle(np.exp(1j * angle)))  # (-pi, pi]

    def tilt_rms_deg(th: float) -> float:
        return float(np.degrees(np.sqrt(np.mean(np.arcsin(np.clip(x_up(th), -1, 1)) ** 2))))

    return UprightAlignment(
        angle, u, pivot, criterion, tilt_rms_deg(0.0), tilt_rms_deg(angle),
        float(v_of(0.0)), float(v_of(angle)),
    )  # fmt: skip


def _orientation_prior(
    h: Similarity3, rms: float, rot: F64, src: F64, tgt: F64, sig: F64, how: str
) -> tuple[Similarity3, float, dict[str, Any] | None]:
    """The Helmert ``h`` (RMS ``rms``) of the kept pairs ``src, tgt, sig (N, 3)``, turned about the
    targets' line by :func:`upright_rotation_about_line` when they are nearly collinear
    (:func:`collinear_axis`); unchanged otherwise. Returns it, its RMS (m) and the report entry
    (None when unchanged)."""
    line = control_line(tgt, sig[:, 0], sig[:, 2])  # collinear_axis, with the sigma it used
    if line is None:
        return h, rms, None
    axis, spread = line.direction, line.across_m
    up = upright_rotation_about_line(h.apply_rotation(rot), axis, tgt.mean(axis=0))
    turned = up.similarity.compose(h)
    res = tgt - turned.apply(src)
    rms_after = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    what = {"gps": "GPS", "gcp": "GCP"}.get(how, how)
    az = float((np.degrees(np.arctan2(axis[0], axis[1])) + 0.5) % 180.0 - 0.5)  # a line: [0, 180)
    el = float(np.degrees(np.arcsin(abs(float(axis[2])))))
    log.warning(
        "weak datum: the %d %s positions of the Helmert are nearly collinear (spread across the line "
        "%.3g m vs sigma %.3g m); orientation prior 'horizontal' (photos upright: image x horizontal, "
        "looking down-forward, %s): turned %.1f deg about the line (azimuth %.0f deg, elevation %.0f deg); "
        "camera x-axis tilt rms %.1f -> %.1f deg, mean (y+z).up/sqrt2 %.2f -> %.2f, Helmert rms %.3g -> %.3g m",
        len(tgt), what, spread, line.sigma_m, up.criterion, np.degrees(up.angle_rad), az, el,
        up.x_tilt_rms_deg_before, up.x_tilt_rms_deg_after, up.yz_up_before, up.yz_up_after, rms, rms_after,
    )  # fmt: skip
    if up.criterion == "down_forward":
        log.warning(
            "orientation prior: the cameras' x axes lie along the line, so 'x horizontal' cannot fix "
            "the rotation about it; the cameras were pointed down-forward (their pitch may be off by "
            "up to 45 deg) — add GCPs or GPS positions off the line"
        )
    elif up.criterion == "none":
        log.warning(
            "orientation prior: the line is near vertical; the rotation about it (a heading) is "
            "left to the Helmert — add GCPs or GPS positions off the line"
        )
    entry = up.as_dict() | {"spread_across_line_m": spread, "rms_m_before": rms}
    return turned, rms_after, entry


def assemble_frame_block(
    inputs: FrameInputs, defaults: FrameDefaults = FrameDefaults()
) -> tuple[FrameBlock, dict[str, Any]]:
    """Build the :class:`FrameBlock` in a local ENU frame; returns it and a dict of georeferencing
    information (Helmert parameters, which data fixed the datum) for the report.

    ``info["warnings"]``: the warnings logged while assembling (also on the console). Raises
    :class:`InvalidInputError` when the GPS georeferences the model and most GCPs lie far from
    where their marks intersect (:func:`gcps_against_gps`), naming both files and the likely
    cause.

    ``info["helmert"]["orientation_prior"]``: None, or when the Helmert's positions are nearly
    collinear the rotation about their line that :func:`upright_rotation_about_line` applied
    (:meth:`UprightAlignment.as_dict`, plus ``spread_across_line_m`` and ``rms_m_before``, the
    plain Helmert's RMS); the other keys then describe the transform actually applied."""
    with logged_warnings(__name__) as warned:
        block, info = _assemble(inputs, defaults)
    info["warnings"] = list(warned)
    return block, info


def _assemble(inputs: FrameInputs, defaults: FrameDefaults) -> tuple[FrameBlock, dict[str, Any]]:
    p = inputs.parts
    n_img = len(p.image_names)
    cp = inputs.control if inputs.control is not None else ControlPoints.empty()
    cp = _control_in_model(cp, p.image_names)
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
    sizes = {n: (p.cameras[c].width_px, p.cameras[c].height_px) for n, c in zip(p.image_names, p.camera_index.tolist(), strict=True)}  # fmt: skip
    check_control_marks(cp, sizes)  # (file, line and image size, as `blockgraph update` says)
    tie_names = tuple(f"tie:{n}" for n in p.point_names)
    n_tie = len(tie_names)
    c_obs = [(j, img_index[im], uv) for j, im, uv in ctrl_obs if im in img_index]
    dropped = sorted({im for _, im, _ in ctrl_obs if im not in img_index})
    if dropped:  # (the near misses and a list without any mark in the model: warned above)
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
            h, rms, prior = _orientation_prior(h, rms, rot, src[keep], tgt[keep], sig[keep], how)
            block = make(
                h.apply_rotation(rot),
                h.apply(cen),
                np.vstack([h.apply(pts.reshape(-1, 3)), ctrl_enu]),
            )
            info["helmert"] = {
                "from": how, "scale": h.scale, "rotation": h.rotation.tolist(), "translation_m": h.translation.tolist(),
                "n_points": int(len(src)), "n_rejected": int((~keep).sum()), "rms_m": rms,
                "rejected": [src_names[q] for q in np.flatnonzero(~keep)],
                "orientation_prior": prior,
            }  # fmt: skip
            if how == "gps":
                off = gcps_against_gps(block, float(np.median(gps_sh[has_gps])), float(np.median(gps_sv[has_gps])))  # fmt: skip
                if off is not None and off.mostly_far:
                    gcp = np.array([r is PointRole.GCP for r in roles], bool)
                    raise _far_control_error(
                        off, inputs, inputs.gps_lonlath[has_gps], ctrl_llh[gcp]
                    )
                if off is not None and off.mostly_high:
                    log.warning("%s", _high_control_warning(off, inputs))
                elif off is not None and (shifted := _shifted_control_warning(off, inputs)):
                    log.warning("%s", shifted)
    elif inputs.model_frame is None:
        raise UnderconstrainedError(
            "the model is in an arbitrary frame and neither 3 GPS positions nor 3 GCPs seen in 2 images "
            "are available to georeference it"
            + (f" ({len(ctrl_obs) - len(c_obs)} control marks are in images the model does not hold, e.g. "
               f"{dropped[0]!r}: see the warnings above)" if dropped else ""), ["datum"],
        )  # fmt: skip
    return block, info

"""COLMAP text models: ``cameras.txt``, ``images.txt``, ``points3D.txt`` — read and write.

COLMAP's image coordinates put the centre of the first pixel at ``(0.5, 0.5)``; blockgraph's
internal convention puts it at ``(0, 0)`` (docs/conventions.md). This module converts on the way
in (subtract 0.5 from principal points and keypoints) and back on the way out, so a
:class:`ColmapModel` holds internal coordinates only.

Poses: COLMAP stores ``cam_from_world`` as a unit quaternion ``(qw, qx, qy, qz)`` and
translation; :class:`ColmapImage` keeps them and offers ``world_from_cam_rotation`` and
``centre`` (``−Rᵀ t``).

Supported camera models (COLMAP names): SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV,
and FULL_OPENCV when k3…k6 are zero (GTSAM's Cal3DS2 has k1, k2, p1, p2); the equidistant
fisheye models OPENCV_FISHEYE (fx fy cx cy k1 k2 k3 k4), RADIAL_FISHEYE (f cx cy k1 k2) and
SIMPLE_RADIAL_FISHEYE (f cx cy k1), all GTSAM ``Cal3Fisheye``. Fisheye cameras are written as
OPENCV_FISHEYE, Brown ones as OPENCV, distortion-free ones as PINHOLE. Others raise
:class:`~blockgraph.errors.UnsupportedFormatError`.

Reading checks what COLMAP guarantees: UTF-8 text (a leading byte-order mark is accepted), valid
intrinsics (positive focal lengths and sizes), unique CAMERA_ID, IMAGE_ID, NAME and POINT3D_ID,
two lines per image, integer POINT3D_IDs (−1 = no 3D point), keypoints with a 3D point no
farther than one image width / height outside their camera's image (X in [−W, 2W], Y in [−H, 2H]:
:data:`KEYPOINT_OUTSIDE_IMAGES`). Keypoints outside the image but within that are kept: COLMAP's
``image_undistorter`` maps every keypoint into the undistorted pinhole camera and (blank_pixels
0) crops its image, so border keypoints of a real undistorted model lie tens to hundreds of pixels
outside it, valid observations of that pinhole camera; their count is logged in one line (INFO for
distortion-free cameras, WARNING for others, whose keypoints come from their own image). A keypoint
naming a POINT3D_ID that ``points3D.txt`` does not hold is left out of the observations with a
logged warning (count and first image). Every error names the file, the line and the field.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import (
    FileFormatError,
    InvalidInputError,
    UnsupportedFormatError,
    closest_key_hint,
)
from blockgraph.graphs.frame_assembly import FrameModelParts  # re-exported for io users
from blockgraph.io.tables import number_error, parse_number, read_text_file
from blockgraph.sensors.frame import BrownDistortion, FisheyeDistortion, FrameIntrinsics

__all__ = [
    "ColmapCamera",
    "ColmapImage",
    "ColmapModel",
    "read_colmap_text",
    "write_colmap_text",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "COLMAP_PIXEL_OFFSET",
    "FrameModelParts",
    "parts_from_colmap",
    "colmap_from_parts",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
COLMAP_PIXEL_OFFSET = 0.5  #: internal = COLMAP − 0.5
#: how far outside its camera's image a keypoint with a 3D point may lie, in image widths (X) and
#: heights (Y), before ``images.txt`` is refused as corrupt: an undistorted model's cropped image
#: leaves border keypoints some 50-300 px (a few % of the side) outside; X 99999 of a 4000 px
#: camera (found in review: it ruined a whole adjustment) is not an observation of that camera
KEYPOINT_OUTSIDE_IMAGES = 1.0
#: distortion-free camera models: what ``colmap image_undistorter`` writes
_PINHOLE_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")

_NPARAMS = {
    "SIMPLE_PINHOLE": 3,
    "PINHOLE": 4,
    "SIMPLE_RADIAL": 4,
    "RADIAL": 5,
    "OPENCV": 8,
    "FULL_OPENCV": 12,
    "SIMPLE_RADIAL_FISHEYE": 4,
    "RADIAL_FISHEYE": 5,
    "OPENCV_FISHEYE": 8,
}
#: models with one focal length: params start ``f, cx, cy``
_SINGLE_FOCAL = (
    "SIMPLE_PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
)


def rotation_from_quaternion(q: ArrayLike) -> F64:
    """Rotation matrix of a unit quaternion ``(qw, qx, qy, qz)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_from_rotation(r: ArrayLike) -> F64:
    """Unit quaternion ``(qw, qx, qy, qz)`` with ``qw ≥ 0`` of a rotation matrix (Shepperd)."""
    m = np.asarray(r, dtype=float)
    tr = np.trace(m)
    cand = np.array([tr, m[0, 0], m[1, 1], m[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(
            [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        )
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(
            [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        )
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(
            [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


@dataclass(frozen=True)
class ColmapCamera:
    """A COLMAP camera: ``model`` name, size and ``params`` (principal point already internal)."""

    camera_id: int
    model: str
    width_px: int
    height_px: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in _NPARAMS:
            raise UnsupportedFormatError(
                f"COLMAP camera model {self.model!r} is not supported; expected one of {sorted(_NPARAMS)}"
                f"{closest_key_hint(self.model, _NPARAMS)}"
            )
        if len(self.params) != _NPARAMS[self.model]:
            raise InvalidInputError(
                f"COLMAP {self.model} camera {self.camera_id}: {len(self.params)} params, expected {_NPARAMS[self.model]}"
            )

    def intrinsics(self) -> FrameIntrinsics:
        """Blockgraph intrinsics (internal pixel convention)."""
        p, m, w, h = self.params, self.model, self.width_px, self.height_px
        if m == "SIMPLE_PINHOLE":
            return FrameIntrinsics(w, h, p[0], p[0], p[1], p[2])
        if m == "PINHOLE":
            return FrameIntrinsics(w, h, p[0], p[1], p[2], p[3])
        if m == "SIMPLE_RADIAL":
            return FrameIntrinsics(w, h, p[0], p[0], p[1], p[2], BrownDistortion(k1=p[3]))
        if m == "RADIAL":
            return FrameIntrinsics(w, h, p[0], p[0], p[1], p[2], BrownDistortion(k1=p[3], k2=p[4]))
        if m == "SIMPLE_RADIAL_FISHEYE":
            return FrameIntrinsics(w, h, p[0], p[0], p[1], p[2], FisheyeDistortion(k1=p[3]))
        if m == "RADIAL_FISHEYE":
            return FrameIntrinsics(
                w, h, p[0], p[0], p[1], p[2], FisheyeDistortion(k1=p[3], k2=p[4])
            )
        if m == "OPENCV_FISHEYE":
            return FrameIntrinsics(w, h, p[0], p[1], p[2], p[3], FisheyeDistortion(*p[4:8]))
        if m == "FULL_OPENCV" and any(p[8:]):
            # FULL_OPENCV: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6 (rational model).
            raise UnsupportedFormatError(
                f"COLMAP FULL_OPENCV camera {self.camera_id}: k3..k6 must be zero for Cal3DS2, got {p[8:]}"
            )
        return FrameIntrinsics(
            w, h, p[0], p[1], p[2], p[3], BrownDistortion(k1=p[4], k2=p[5], p1=p[6], p2=p[7])
        )

    @classmethod
    def from_intrinsics(cls, camera_id: int, k: FrameIntrinsics) -> ColmapCamera:
        """The smallest COLMAP model that holds ``k`` exactly."""
        d = k.distortion
        if isinstance(d, FisheyeDistortion):
            return cls(
                camera_id,
                "OPENCV_FISHEYE",
                k.width_px,
                k.height_px,
                (k.fx_px, k.fy_px, k.cx_px, k.cy_px, d.k1, d.k2, d.k3, d.k4),
            )
        if d.k3 != 0.0:
            raise InvalidInputError(
                "COLMAP export: k3 needs FULL_OPENCV; not supported by Cal3DS2 either"
            )
        if d.is_zero:
            return cls(
                camera_id, "PINHOLE", k.width_px, k.height_px, (k.fx_px, k.fy_px, k.cx_px, k.cy_px)
            )
        return cls(
            camera_id,
            "OPENCV",
            k.width_px,
            k.height_px,
            (k.fx_px, k.fy_px, k.cx_px, k.cy_px, d.k1, d.k2, d.p1, d.p2),
        )


@dataclass(frozen=True)
class ColmapImage:
    """A registered image: ``qvec (4,)`` / ``tvec (3,)`` = cam_from_world; keypoints
    ``xys_px (M, 2)`` internal convention; ``point3d_ids (M,)`` (−1 = no 3D point)."""

    image_id: int
    qvec: F64
    tvec: F64
    camera_id: int
    name: str
    xys_px: F64
    point3d_ids: NDArray[np.int64]

    @property
    def cam_from_world_rotation(self) -> F64:
        return rotation_from_quaternion(self.qvec)

    @property
    def world_from_cam_rotation(self) -> F64:
        return self.cam_from_world_rotation.T

    @property
    def centre(self) -> F64:
        return -self.cam_from_world_rotation.T @ self.tvec


@dataclass(frozen=True)
class ColmapModel:
    """A COLMAP reconstruction. Points: ``point_ids (J,)``, ``points_xyz (J, 3)`` (model frame),
    ``point_rgb (J, 3)`` uint8, ``point_error_px (J,)``; tracks are implied by the images'
    ``point3d_ids`` (and written back from them)."""

    cameras: dict[int, ColmapCamera]
    images: tuple[ColmapImage, ...]
    point_ids: NDArray[np.int64]
    points_xyz: F64
    point_rgb: NDArray[np.uint8]
    point_error_px: F64

    def observations(self) -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
        """All keypoints with a 3D point: ``image_index (K,)`` (into ``images``), ``point_index
        (K,)`` (into ``point_ids``) and ``uv_px (K, 2)`` (internal convention)."""
        index = {int(p): j for j, p in enumerate(self.point_ids.tolist())}
        ii, jj, uv = [], [], []
        for i, im in enumerate(self.images):
            has = im.point3d_ids >= 0
            ids = im.point3d_ids[has]
            js = np.array([index.get(int(p), -1) for p in ids], dtype=np.int64)
            ok = js >= 0
            ii.append(np.full(int(ok.sum()), i, np.int64))
            jj.append(js[ok])
            uv.append(im.xys_px[has][ok])
        if not ii:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2))
        return np.concatenate(ii), np.concatenate(jj), np.concatenate(uv)


def _text_lines(path: Path) -> list[str]:
    """The file's lines as text-mode reading numbers them (``\n``, ``\r\n`` or ``\r`` ends)."""
    text = read_text_file(path, "COLMAP model file")
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    return lines[:-1] if lines and not lines[-1] else lines  # the last line's end starts none


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    for n, line in enumerate(_text_lines(path), start=1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield n, s


def _num(path: Path, n: int, field: str, text: str, kind: type = float):
    try:
        v = parse_number(text, kind)
    except ValueError as exc:
        raise FileFormatError(
            number_error(text, exc, kind.__name__), path=path, line=n, field=field
        ) from None
    if kind is float and not np.isfinite(v):
        raise FileFormatError(f"value must be finite, got {text!r}", path=path, line=n, field=field)
    return v


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _first_time(seen: dict[int, int], key: int, path: Path, line: int, field: str) -> None:
    """Record ``key`` (an id column ``field``) as seen on ``line``; a second one is a named error
    pointing at the first."""
    if key in seen:
        raise FileFormatError(
            f"duplicate {field} {key} (first on line {seen[key]})",
            path=path,
            line=line,
            field=field,
        )
    seen[key] = line


def _read_cameras(path: Path) -> dict[int, ColmapCamera]:
    cams: dict[int, ColmapCamera] = {}
    for n, s in _lines(path):
        tok = s.split()
        if len(tok) < 4:
            raise FileFormatError(
                f"expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...', got {len(tok)} fields",
                path=path,
                line=n,
            )
        cid = _num(path, n, "CAMERA_ID", tok[0], int)
        model = tok[1]
        if model not in _NPARAMS:
            raise UnsupportedFormatError(
                f"camera model {model!r} not supported; expected one of {sorted(_NPARAMS)}{closest_key_hint(model, _NPARAMS)}",
                path=path,
                line=n,
                field="MODEL",
            )
        params = [_num(path, n, f"PARAMS[{q}]", t) for q, t in enumerate(tok[4:])]
        if len(params) != _NPARAMS[model]:
            raise FileFormatError(
                f"{model} needs {_NPARAMS[model]} params, got {len(params)}",
                path=path,
                line=n,
                field="PARAMS",
            )
        # Principal point: COLMAP (0.5, 0.5)-centre → internal.
        pp = (1, 2) if model in _SINGLE_FOCAL else (2, 3)
        for q in pp:
            params[q] -= COLMAP_PIXEL_OFFSET
        if cid in cams:
            raise FileFormatError(
                f"duplicate CAMERA_ID {cid}", path=path, line=n, field="CAMERA_ID"
            )
        cam = ColmapCamera(
            cid,
            model,
            _num(path, n, "WIDTH", tok[2], int),
            _num(path, n, "HEIGHT", tok[3], int),
            tuple(params),
        )
        try:
            cam.intrinsics()  # positive focal lengths and sizes, finite distortion
        except UnsupportedFormatError:
            pass  # valid COLMAP, refused where it is converted (parts_from_colmap)
        except InvalidInputError as exc:
            raise FileFormatError(
                f"camera {cid} ({model}): {exc}", path=path, line=n, field="PARAMS"
            ) from None
        cams[cid] = cam
    return cams


def _looks_like_image_line(tok: list[str]) -> bool:
    """``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (a POINTS2D line has numbers only)."""
    if len(tok) < 10:
        return False
    try:
        int(tok[0]), [float(t) for t in tok[1:8]], int(tok[8])
    except ValueError:
        return False
    try:
        float(tok[9])
    except ValueError:
        return True  # a NAME where a POINTS2D line has its next X
    return False


def _read_images(path: Path, cameras: dict[int, ColmapCamera]) -> tuple[ColmapImage, ...]:
    out: list[ColmapImage] = []
    ids: dict[int, int] = {}
    names: dict[str, int] = {}
    it = _lines_with_blank(path)
    for n, s in it:
        tok = s.split()
        if len(tok) < 10:
            raise FileFormatError(
                "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'", path=path, line=n
            )
        iid = _num(path, n, "IMAGE_ID", tok[0], int)
        _first_time(ids, iid, path, n, "IMAGE_ID")
        q = np.array(
            [_num(path, n, f, t) for f, t in zip(("QW", "QX", "QY", "QZ"), tok[1:5], strict=True)]
        )
        t = np.array(
            [_num(path, n, f, v) for f, v in zip(("TX", "TY", "TZ"), tok[5:8], strict=True)]
        )
        cid = _num(path, n, "CAMERA_ID", tok[8], int)
        if cid not in cameras:
            raise FileFormatError(f"unknown CAMERA_ID {cid}", path=path, line=n, field="CAMERA_ID")
        if not 0.5 < np.linalg.norm(q) < 1.5:
            raise FileFormatError(
                f"quaternion norm {np.linalg.norm(q):.3g} is not ~1", path=path, line=n, field="QW"
            )
        name = " ".join(tok[9:])
        if name in names:
            raise FileFormatError(
                f"duplicate image NAME {name!r} (first on line {names[name]}, IMAGE_ID "
                f"{out[list(names).index(name)].image_id}): one image file is one image",
                path=path, line=n, field="NAME",
            )  # fmt: skip
        names[name] = n
        truncated = (
            f"image {iid} {name!r} (line {n}) has no POINTS2D line: images.txt holds two lines per "
            "image (an image without keypoints has an empty second line); a truncated or edited file?"
        )
        try:
            n2, s2 = next(it)
        except StopIteration:
            raise FileFormatError(truncated, path=path, line=n + 1) from None
        tok2 = s2.split()
        if _looks_like_image_line(tok2):
            raise FileFormatError(
                f"{truncated} Line {n2} is the next image's first line", path=path, line=n2
            )
        if len(tok2) % 3:
            raise FileFormatError(
                f"POINTS2D needs triplets 'X Y POINT3D_ID', got {len(tok2)} values",
                path=path,
                line=n2,
                field="POINTS2D",
            )
        try:
            arr = np.array([parse_number(t) for t in tok2], dtype=float).reshape(-1, 3)
        except ValueError as exc:
            bad_tok = next(t for t in tok2 if "_" in t or not _is_float(t))
            raise FileFormatError(
                f"POINTS2D values must be numbers, got {bad_tok!r} (value {tok2.index(bad_tok)})"
                + (f": {exc}" if "underscore" in str(exc) else ""),
                path=path, line=n2, field="POINTS2D",
            ) from None  # fmt: skip
        if not np.isfinite(arr[:, :2]).all():
            raise FileFormatError(
                "POINTS2D X, Y must be finite", path=path, line=n2, field="POINTS2D"
            )
        pid = arr[:, 2]
        bad = ~np.isfinite(pid) | (pid != np.round(pid)) | (pid < -1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise FileFormatError(
                f"POINTS2D entry {k}: POINT3D_ID {tok2[3 * k + 2]!r} is not an id (an integer "
                "≥ 0, or -1 for no 3D point)",
                path=path, line=n2, field="POINTS2D",
            )  # fmt: skip
        _check_keypoints_in_image(path, n2, arr[:, :2], pid, cameras[cid], name)
        out.append(
            ColmapImage(
                iid, q, t, cid, name, arr[:, :2] - COLMAP_PIXEL_OFFSET, pid.astype(np.int64)
            )
        )
    return tuple(out)


def _check_keypoints_in_image(path: Path, n: int, xy: F64, pid: F64, cam: ColmapCamera, name: str) -> None:  # fmt: skip
    """Refuse a keypoint with a 3D point (``xy (M, 2)``, COLMAP's convention: pixel corner at 0,
    so the image is X ``[0, W]``, Y ``[0, H]``) more than :data:`KEYPOINT_OUTSIDE_IMAGES` image
    widths / heights outside its camera's image. Nearer ones are kept (an undistorted model's
    border keypoints lie outside its cropped image: see the module docstring). Before: a keypoint
    at X 99999 of a 4000 px wide camera was adjusted as a tie observation (exit 0, every GCP
    rejected by the robust solve)."""
    w, h = cam.width_px, cam.height_px
    f = KEYPOINT_OUTSIDE_IMAGES
    for q, (axis, size) in enumerate((("X", w), ("Y", h))):
        out = (pid >= 0) & ((xy[:, q] < -f * size) | (xy[:, q] > (1 + f) * size))
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise FileFormatError(
                f"{axis} {xy[k, q]:.10g} far outside image ({w} x {h}) of camera {cam.camera_id}: "
                f"keypoint {k} of image {name!r}, POINT3D_ID {int(pid[k])} ({int(out.sum())} such on "
                f"this line; COLMAP keypoints lie in X 0..{w}, Y 0..{h}, pixel corner at 0, those of "
                f"an undistorted model somewhat outside, not beyond X {-f * w:g}..{(1 + f) * w:g}, "
                f"Y {-f * h:g}..{(1 + f) * h:g}): a corrupt or edited model, or the wrong cameras.txt?",
                path=path, line=n, field="POINTS2D",
            )  # fmt: skip


def _log_keypoints_outside(path: Path, images: tuple[ColmapImage, ...], cameras: dict[int, ColmapCamera]) -> None:  # fmt: skip
    """One logged line: how many keypoints with a 3D point lie outside their camera's image (and
    how far at most); kept, see the module docstring."""
    count, n_img, far, distorted = 0, 0, 0.0, False
    for im in images:
        cam = cameras[im.camera_id]
        xy = im.xys_px[im.point3d_ids >= 0] + COLMAP_PIXEL_OFFSET  # COLMAP's: image [0, W] x [0, H]
        d = np.maximum(-xy, xy - np.array([cam.width_px, cam.height_px])).max(axis=1, initial=0.0)
        m = d > 0
        if m.any():
            count += int(m.sum())
            n_img += 1
            far = max(far, float(d.max()))
            distorted |= cam.model not in _PINHOLE_MODELS
    if count:
        log.log(
            logging.WARNING if distorted else logging.INFO,
            "%s: %d keypoints of %d images lie outside their camera's image (up to %.4g px), kept "
            "as observations (%s)",
            path, count, n_img, far,
            "a camera with distortion, whose keypoints come from its own image: an edited model?"
            if distorted
            else "an undistorted model's cropped image leaves its border keypoints outside",
        )  # fmt: skip


def _lines_with_blank(path: Path) -> Iterator[tuple[int, str]]:
    """Image records are two lines; an image without keypoints has an empty second line."""
    lines = list(enumerate(_text_lines(path), start=1))
    body = [(n, ln.strip()) for n, ln in lines if not ln.strip().startswith("#")]
    # Drop trailing empties only; keep an empty POINTS2D line after a header line.
    i = 0
    while i < len(body):
        n, s = body[i]
        if not s:
            i += 1
            continue
        yield n, s
        if i + 1 < len(body):
            yield body[i + 1]
            i += 2
        else:
            i += 1


def _read_points(path: Path) -> tuple[NDArray[np.int64], F64, NDArray[np.uint8], F64]:
    ids, xyz, rgb, err = [], [], [], []
    first: dict[int, int] = {}
    for n, s in _lines(path):
        tok = s.split()
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise FileFormatError(
                "expected 'POINT3D_ID X Y Z R G B ERROR TRACK[] (IMAGE_ID POINT2D_IDX)...'",
                path=path,
                line=n,
            )
        pid = _num(path, n, "POINT3D_ID", tok[0], int)
        _first_time(first, pid, path, n, "POINT3D_ID")
        ids.append(pid)
        xyz.append([_num(path, n, f, t) for f, t in zip("XYZ", tok[1:4], strict=True)])
        rgb.append([_num(path, n, f, t, int) for f, t in zip("RGB", tok[4:7], strict=True)])
        e = tok[7]
        err.append(float("nan") if e.lower() == "nan" else _num(path, n, "ERROR", e))
    return (
        np.array(ids, np.int64),
        np.array(xyz, float).reshape(-1, 3),
        np.clip(np.array(rgb, int).reshape(-1, 3), 0, 255).astype(np.uint8),
        np.array(err, float),
    )


def read_colmap_text(directory: str | Path) -> ColmapModel:
    """Read ``cameras.txt``, ``images.txt``, ``points3D.txt`` from ``directory``."""
    d = Path(directory)
    if d.is_file():
        raise FileFormatError(
            "is a file, not a folder (expected the folder holding cameras.txt, images.txt and "
            "points3D.txt)",
            path=d,
        )
    for f in ("cameras.txt", "images.txt", "points3D.txt"):
        if not (d / f).is_file():
            binary = (d / f).with_suffix(".bin")
            hint = (
                f" ({binary.name} is there: a binary model, which blockgraph does not read; convert it "
                f"with `colmap model_converter --input_path {d} --output_path {d} --output_type TXT`)"
                if binary.is_file()
                else ""
            )
            raise FileFormatError(f"COLMAP text model is missing {f}{hint}", path=d / f)
    cams = _read_cameras(d / "cameras.txt")
    images = _read_images(d / "images.txt", cams)
    _log_keypoints_outside(d / "images.txt", images, cams)
    ids, xyz, rgb, err = _read_points(d / "points3D.txt")
    dangling = [(im, (im.point3d_ids >= 0) & ~np.isin(im.point3d_ids, ids)) for im in images]
    dangling = [(im, m) for im, m in dangling if m.any()]
    if dangling:
        im0, m0 = dangling[0]
        log.warning(
            "%s: %d keypoints of %d images name a POINT3D_ID that %s does not hold (left out of "
            "the observations), e.g. %d in image %r: an inconsistent model?",
            d / "images.txt", sum(int(m.sum()) for _, m in dangling), len(dangling),
            d / "points3D.txt", int(im0.point3d_ids[m0][0]), im0.name,
        )  # fmt: skip
    return ColmapModel(cams, images, ids, xyz, rgb, err)


def _g(v: float) -> str:
    return repr(float(v))


def write_colmap_text(model: ColmapModel, directory: str | Path) -> None:
    """Write ``model`` as COLMAP text (coordinates converted back to COLMAP's pixel convention)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(model.cameras)}",
    ]
    for cid in sorted(model.cameras):
        c = model.cameras[cid]
        p = list(c.params)
        pp = (1, 2) if c.model in _SINGLE_FOCAL else (2, 3)
        for q in pp:
            p[q] += COLMAP_PIXEL_OFFSET
        lines.append(
            " ".join([str(cid), c.model, str(c.width_px), str(c.height_px)] + [_g(v) for v in p])
        )
    (d / "cameras.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")

    tracks: dict[int, list[tuple[int, int]]] = {}
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(model.images)}",
    ]
    for im in model.images:
        lines.append(
            " ".join(
                [str(im.image_id)]
                + [_g(v) for v in im.qvec]
                + [_g(v) for v in im.tvec]
                + [str(im.camera_id), im.name]
            )
        )
        xy = im.xys_px + COLMAP_PIXEL_OFFSET
        lines.append(
            " ".join(
                f"{_g(x)} {_g(y)} {int(p)}" for (x, y), p in zip(xy, im.point3d_ids, strict=True)
            )
        )
        for idx, p in enumerate(im.point3d_ids.tolist()):
            if p >= 0:
                tracks.setdefault(p, []).append((im.image_id, idx))
    (d / "images.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")

    lines = [
        "# 3D point list with one line of data per point:",
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
        f"# Number of points: {len(model.point_ids)}",
    ]
    for pid, xyz, rgb, e in zip(
        model.point_ids.tolist(),
        model.points_xyz,
        model.point_rgb,
        model.point_error_px,
        strict=True,
    ):
        tr = " ".join(f"{a} {b}" for a, b in tracks.get(pid, []))
        lines.append(
            " ".join([str(pid)] + [_g(v) for v in xyz] + [str(int(v)) for v in rgb] + [_g(e)])
            + (" " + tr if tr else "")
        )
    (d / "points3D.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


def parts_from_colmap(model: ColmapModel) -> FrameModelParts:
    """Convert a :class:`ColmapModel` into :class:`FrameModelParts` (point names ``"<POINT3D_ID>"``)."""
    cam_ids = sorted(model.cameras)
    cam_pos = {c: n for n, c in enumerate(cam_ids)}
    ii, jj, uv = model.observations()
    return FrameModelParts(
        tuple(im.name for im in model.images),
        tuple(model.cameras[c].intrinsics() for c in cam_ids),
        np.array([cam_pos[im.camera_id] for im in model.images], np.int64),
        np.array([im.world_from_cam_rotation for im in model.images]).reshape(-1, 3, 3),
        np.array([im.centre for im in model.images]).reshape(-1, 3),
        tuple(str(p) for p in model.point_ids.tolist()),
        model.points_xyz,
        ii,
        jj,
        uv,
    )


def colmap_from_parts(
    parts: FrameModelParts, point_rgb: NDArray[np.uint8] | None = None
) -> ColmapModel:
    """A COLMAP model of ``parts``: camera ids 1..C, image ids 1..I, point ids 1..J; each
    observation becomes one keypoint with its 3D point id."""
    cams = {c + 1: ColmapCamera.from_intrinsics(c + 1, k) for c, k in enumerate(parts.cameras)}
    images = []
    for i, name in enumerate(parts.image_names):
        ks = np.flatnonzero(parts.obs_image == i)
        r_cw = parts.world_from_cam_rotation[i].T
        images.append(
            ColmapImage(
                i + 1,
                quaternion_from_rotation(r_cw),
                -r_cw @ parts.centre[i],
                int(parts.camera_index[i]) + 1,
                name,
                parts.obs_uv_px[ks],
                parts.obs_point[ks].astype(np.int64) + 1,
            )
        )
    n = len(parts.point_names)
    rgb = np.full((n, 3), 128, np.uint8) if point_rgb is None else np.asarray(point_rgb, np.uint8)
    return ColmapModel(
        cams,
        tuple(images),
        np.arange(1, n + 1, dtype=np.int64),
        parts.points_xyz,
        rgb,
        np.full(n, -1.0),
    )

"""OpenSfM files: ``reconstruction.json``, ``tracks.csv`` and ``ground_control_points.json``.

Conventions converted here (docs/conventions.md):

* image coordinates are normalised — origin at the image centre, divided by ``max(w, h)``, y
  down — so ``col = x · max(w, h) + w/2 − 0.5`` and ``row = y · max(w, h) + h/2 − 0.5``;
  normalised focal lengths and principal-point offsets scale the same way;
* shot poses are ``cam_from_world``: axis-angle ``rotation`` and ``translation``; blockgraph keeps
  ``world_from_cam`` and the centre ``−Rᵀ t``;
* the reconstruction frame is the topocentric ENU frame of ``reference_lla`` (latitude,
  longitude, altitude), i.e. a :class:`~blockgraph.frames.geodesy.LocalFrame`;
* GCP ``position`` (latitude, longitude, altitude) is read as EPSG:4979 (x = lon, y = lat,
  z = altitude, which OpenSfM uses as given; it is usually the GPS altitude).

Camera models: ``perspective`` (focal, k1, k2), ``simple_radial``, ``radial`` and ``brown``
(focal_x/y, c_x/y, k1, k2, p1, p2; k3 must be 0 for GTSAM Cal3DS2).

A reconstruction must be georeferenced: its ``reference_lla`` (or, as older OpenSfM versions
wrote it, a ``reference_lla.json`` beside it) is the origin of its frame, which blockgraph takes
as given. Every shot's camera, rotation and translation, every point's coordinates and every
tracks.csv row are checked; errors name the file, the shot, point or line, and the field.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import (
    FileFormatError,
    InvalidInputError,
    UnsupportedFormatError,
    closest_key_hint,
)
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.frame_assembly import (
    FrameModelParts,
    keypoint_slack_px,
    mark_outside_image,
    match_image_names,
    name_hint,
    no_image_match_message,
)
from blockgraph.graphs.observations import PointRole
from blockgraph.io.odm_gcp import GcpList
from blockgraph.io.tables import (
    check_geographic,
    check_height,
    number_error,
    parse_number,
    read_text_file,
)
from blockgraph.sensors.frame import BrownDistortion, FrameIntrinsics

__all__ = [
    "OpenSfmReconstruction",
    "read_opensfm_reconstruction",
    "read_opensfm_tracks",
    "read_opensfm_gcps",
    "pixels_from_normalised",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
#: the tracks.csv versions OpenSfM writes and reads (v0: no version line)
TRACKS_VERSIONS = (0, 1, 2, 3)
_TRACKS_HEADER = "OPENSFM_TRACKS_VERSION"


def pixels_from_normalised(xy: F64, width_px: int, height_px: int) -> F64:
    """OpenSfM normalised ``(N, 2)`` → internal ``uv_px (N, 2)``."""
    s = float(max(width_px, height_px))
    return np.asarray(xy, float) * s + np.array([width_px / 2.0 - 0.5, height_px / 2.0 - 0.5])


def _rotation_from_axis_angle(w: F64) -> F64:
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * k @ k


def _camera(path: Path, cid: str, c: dict) -> FrameIntrinsics:
    try:
        w, h = int(c["width"]), int(c["height"])
        s = float(max(w, h))
        t = c.get("projection_type", "perspective")
        if t in ("perspective", "simple_radial", "radial"):
            fx = float(c["focal"] if "focal" in c else c["focal_x"]) * s
            fy = (
                float(c["focal_y"]) * s  # present: checked just below
                if t == "radial" and "focal_y" in c
                else fx
            )
            cx = float(c.get("c_x", 0.0)) * s + w / 2 - 0.5
            cy = float(c.get("c_y", 0.0)) * s + h / 2 - 0.5
            return FrameIntrinsics(
                w,
                h,
                fx,
                fy,
                cx,
                cy,
                BrownDistortion(k1=float(c.get("k1", 0.0)), k2=float(c.get("k2", 0.0))),
            )
        if t == "brown":
            if float(c.get("k3", 0.0)) != 0.0:
                raise UnsupportedFormatError(
                    f"camera {cid!r}: brown k3={c['k3']} is not supported by GTSAM Cal3DS2",
                    path=path,
                    field="k3",
                )
            d = BrownDistortion(
                k1=float(c["k1"]), k2=float(c["k2"]), p1=float(c["p1"]), p2=float(c["p2"])
            )
            return FrameIntrinsics(
                w,
                h,
                float(c["focal_x"]) * s,
                float(c["focal_y"]) * s,
                float(c["c_x"]) * s + w / 2 - 0.5,
                float(c["c_y"]) * s + h / 2 - 0.5,
                d,
            )
    except KeyError as exc:
        raise FileFormatError(
            f"camera {cid!r} lacks {exc.args[0]!r}", path=path, field=f"cameras.{cid}.{exc.args[0]}"
        ) from None
    except FileFormatError:
        raise
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):  # FrameIntrinsics: e.g. a zero focal length
            raise FileFormatError(
                f"camera {cid!r}: {exc}", path=path, field=f"cameras.{cid}"
            ) from None
        raise FileFormatError(
            f"camera {cid!r}: a value is not a number ({exc})", path=path, field=f"cameras.{cid}"
        ) from None
    raise UnsupportedFormatError(
        f"camera {cid!r}: projection_type {t!r} not supported", path=path, field="projection_type"
    )


@dataclass(frozen=True)
class OpenSfmReconstruction:
    """A reconstruction as :class:`FrameModelParts` (frame ``frame``, observations empty until
    tracks are attached), with the shots' GPS: ``gps_enu (I, 3)`` (NaN when absent) and
    ``gps_dop_m (I,)``."""

    parts: FrameModelParts
    frame: LocalFrame
    gps_enu: F64
    gps_dop_m: F64

    def image_sizes(self) -> dict[str, tuple[int, int]]:
        p = self.parts
        return {
            n: (p.cameras[c].width_px, p.cameras[c].height_px)
            for n, c in zip(p.image_names, p.camera_index.tolist(), strict=True)
        }

    def with_tracks(
        self, images: tuple[str, ...], track_ids: tuple[str, ...], uv_px: F64
    ) -> OpenSfmReconstruction:
        """Attach observations of reconstructed points (others are dropped)."""
        p = self.parts
        ii = {n: i for i, n in enumerate(p.image_names)}
        jj = {n: j for j, n in enumerate(p.point_names)}
        keep = np.array(
            [im in ii and t in jj for im, t in zip(images, track_ids, strict=True)], bool
        )
        oi = np.array([ii[im] for im, k in zip(images, keep, strict=True) if k], np.int64)
        oj = np.array([jj[t] for t, k in zip(track_ids, keep, strict=True) if k], np.int64)
        parts = FrameModelParts(
            p.image_names, p.cameras, p.camera_index, p.world_from_cam_rotation, p.centre, p.point_names, p.points_xyz,
            oi, oj, np.asarray(uv_px, float)[keep].reshape(-1, 2),
        )  # fmt: skip
        return OpenSfmReconstruction(parts, self.frame, self.gps_enu, self.gps_dop_m)


def _load_json(path: Path, what: str = "JSON file"):
    text = read_text_file(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None


def _vector(path: Path, what: str, field: str, value: object, n: int = 3) -> F64:
    """``value`` as ``n`` finite numbers, or a :class:`FileFormatError` naming ``what``/``field``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (n,) or not np.isfinite(v).all():
        raise FileFormatError(
            f"{what}: {field} must be {n} finite numbers, got {value!r}", path=path, field=field
        )
    return v


def _reference_frame(path: Path, r: dict) -> LocalFrame:
    """The reconstruction's ENU frame: ``reference_lla`` in it, else ``reference_lla.json``."""
    src, field = path, "reference_lla"
    ref = r.get("reference_lla")
    if ref is None:
        side = path.with_name("reference_lla.json")
        if not side.is_file():
            raise FileFormatError(
                "reconstruction lacks 'reference_lla' (the latitude, longitude and altitude of the "
                "origin of its frame) and no reference_lla.json lies beside it: without it the "
                "model cannot be placed on the Earth (run OpenSfM with GPS or GCPs)",
                path=path, field="reference_lla",
            )  # fmt: skip
        src, field, ref = side, "", _load_json(side, "OpenSfM reference_lla.json")
    vals = []
    for key in ("latitude", "longitude", "altitude"):
        f = f"{field}.{key}" if field else key
        if not isinstance(ref, dict) or key not in ref:
            raise FileFormatError(f"{field or 'reference'} lacks {key!r}", path=src, field=f)
        try:
            v = float(ref[key])
        except (TypeError, ValueError):
            v = float("nan")
        if not np.isfinite(v):
            raise FileFormatError(f"expected a finite number, got {ref[key]!r}", path=src, field=f)
        vals.append(v)
    lat, lon, alt = vals
    if not -90.0 <= lat <= 90.0:
        raise FileFormatError(
            f"latitude {lat} outside [-90, 90]", path=src, field=f"{field}.latitude" if field else "latitude"
        )  # fmt: skip
    if not -180.0 <= lon <= 180.0:
        raise FileFormatError(
            f"longitude {lon} outside [-180, 180]", path=src, field=f"{field}.longitude" if field else "longitude"
        )  # fmt: skip
    try:
        return LocalFrame(lon, lat, alt)
    except InvalidInputError as exc:
        raise FileFormatError(str(exc), path=src, field=field or None) from None


def read_opensfm_reconstruction(path: str | Path, index: int = 0) -> OpenSfmReconstruction:
    """Read reconstruction ``index`` of an OpenSfM ``reconstruction.json``."""
    p = Path(path)
    data = _load_json(p, "OpenSfM reconstruction")
    if not isinstance(data, list) or not data:
        raise FileFormatError("expected a non-empty list of reconstructions", path=p)
    if index >= len(data):
        raise FileFormatError(f"reconstruction {index} requested, file has {len(data)}", path=p)
    r = data[index]
    if not isinstance(r, dict):
        raise FileFormatError(f"reconstruction {index} is not a JSON object", path=p)
    for key in ("cameras", "shots", "points"):
        if key not in r:
            raise FileFormatError(f"reconstruction lacks {key!r}", path=p, field=key)
        if not isinstance(r[key], dict):
            raise FileFormatError(
                f"{key!r} must be an object keyed by id, got {type(r[key]).__name__}",
                path=p, field=key,
            )  # fmt: skip
    frame = _reference_frame(p, r)
    cam_ids = sorted(r["cameras"])
    cams = tuple(_camera(p, cid, r["cameras"][cid]) for cid in cam_ids)
    cam_pos = {c: q for q, c in enumerate(cam_ids)}
    names = tuple(sorted(r["shots"]))
    rots, cens, cidx, gps, dop = [], [], [], [], []
    for name in names:
        s = r["shots"][name]
        what, key = f"shot {name!r}", f"shots.{name}"
        if not isinstance(s, dict):
            raise FileFormatError(f"{what} is not a JSON object", path=p, field=key)
        for f in ("camera", "rotation", "translation"):
            if f not in s:
                raise FileFormatError(f"{what} lacks {f!r}", path=p, field=f"{key}.{f}")
        cam = s["camera"]
        if not isinstance(cam, str) or cam not in cam_pos:
            raise FileFormatError(
                f"{what}: camera {cam!r} is not one of the reconstruction's cameras "
                f"{cam_ids[:5]}{closest_key_hint(str(cam), cam_ids)}",
                path=p, field=f"{key}.camera",
            )  # fmt: skip
        r_cw = _rotation_from_axis_angle(_vector(p, what, f"{key}.rotation", s["rotation"]))
        t = _vector(p, what, f"{key}.translation", s["translation"])
        cidx.append(cam_pos[cam])
        rots.append(r_cw.T)
        cens.append(-r_cw.T @ t)
        g = s.get("gps_position")
        gps.append(np.full(3, np.nan) if g is None else _vector(p, what, f"{key}.gps_position", g))
        d = s.get("gps_dop")
        if d is None:
            dop.append(np.nan)
        else:
            dv = _vector(p, what, f"{key}.gps_dop", [d], 1)[0]
            if dv <= 0:
                raise FileFormatError(
                    f"{what}: gps_dop must be positive, got {d!r}", path=p, field=f"{key}.gps_dop"
                )
            dop.append(dv)
    pnames = tuple(sorted(r["points"], key=lambda x: (len(x), x)))
    coords = [r["points"][k].get("coordinates") if isinstance(r["points"][k], dict) else None for k in pnames]  # fmt: skip
    xyz = np.array(
        [_vector(p, f"point {k!r}", f"points.{k}.coordinates", c) for k, c in zip(pnames, coords, strict=True)],
        float,
    ).reshape(-1, 3)  # fmt: skip
    parts = FrameModelParts(
        names, cams, np.array(cidx, np.int64), np.array(rots).reshape(-1, 3, 3), np.array(cens).reshape(-1, 3), pnames, xyz,
        np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
    )  # fmt: skip
    return OpenSfmReconstruction(parts, frame, np.array(gps, float).reshape(-1, 3), np.array(dop))


def read_opensfm_tracks(
    path: str | Path, image_sizes: dict[str, tuple[int, int]]
) -> tuple[tuple[str, ...], tuple[str, ...], F64]:
    """Read ``tracks.csv`` (v0–v3, tab separated): ``(images (K,), track_ids (K,), uv_px (K, 2))``.

    A file without the ``OPENSFM_TRACKS_VERSION_vN`` line is read as version 0, as OpenSfM does,
    with a logged warning; an unknown version is refused. Rows of images not in ``image_sizes``
    (images OpenSfM did not reconstruct) are skipped with a logged warning giving their count; a
    file none of whose rows names an image of ``image_sizes`` is refused. A keypoint outside its
    image (normalised coordinates lie within ±0.5) is refused with its line, and so is a file
    without rows.
    """
    p = Path(path)
    lines = read_text_file(p, "OpenSfM tracks file").splitlines()
    start = 0
    if lines and lines[0].startswith(_TRACKS_HEADER):
        tail = lines[0][len(_TRACKS_HEADER) :].strip()
        version = int(tail[2:]) if tail.startswith("_v") and tail[2:].isdigit() else None
        if version not in TRACKS_VERSIONS:
            raise FileFormatError(
                f"unknown tracks version {lines[0].strip()!r}; expected {_TRACKS_HEADER}_v0 … _v3",
                path=p, line=1,
            )  # fmt: skip
        start = 1
    elif any(ln.strip() for ln in lines):
        log.warning(
            "%s: no %s_vN line: read as a version-0 file (older OpenSfM)", p, _TRACKS_HEADER
        )
    ims, tids, xy = [], [], []
    skipped: dict[str, int] = {}
    n_rows = 0
    for n, line in enumerate(lines[start:], start=start + 1):
        if not line.strip():
            continue
        n_rows += 1
        tok = line.split("\t")
        if len(tok) < 5:
            raise FileFormatError(
                f"expected >= 5 tab-separated fields (image, track, feature, x, y, ...), got {len(tok)}",
                path=p, line=n,
            )  # fmt: skip
        if tok[0] not in image_sizes:
            skipped.setdefault(tok[0], n)
            continue
        coords = []
        for field, text in (("x", tok[3]), ("y", tok[4])):
            try:
                v = parse_number(text)
            except ValueError as exc:
                raise FileFormatError(
                    number_error(text, exc, "a finite normalised coordinate"),
                    path=p, line=n, field=field,
                ) from None  # fmt: skip
            if not np.isfinite(v):
                raise FileFormatError(
                    f"expected a finite normalised coordinate, got {text!r}",
                    path=p, line=n, field=field,
                )  # fmt: skip
            coords.append(v)
        w, h = image_sizes[tok[0]]
        uv = pixels_from_normalised(np.array([coords]), w, h)[0]
        tol = keypoint_slack_px(w, h)  # px: rounding of the normalisation, and some slack
        for q, (field, size) in enumerate((("x", w), ("y", h))):
            if not -0.5 - tol <= uv[q] <= size - 0.5 + tol:
                raise FileFormatError(
                    f"normalised {field} = {coords[q]} puts the keypoint at {('col', 'row')[q]} "
                    f"{uv[q]:.1f} px, outside image {tok[0]!r} ({w} x {h} px): OpenSfM normalised "
                    "coordinates are centred on the image and divided by its larger side (within ±0.5)",
                    path=p, line=n, field=field,
                )  # fmt: skip
        ims.append(tok[0])
        tids.append(tok[1])
        xy.append(uv)
    if not n_rows:  # (before: "3 images have no usable observation", the file not named)
        raise FileFormatError(
            f"no tracks: the file holds no rows ({'only its version line' if start else 'it is empty'}; "
            "expected tab-separated 'image, track, feature, x, y, ...' rows, one per keypoint of a track)",
            path=p, line=start or None,
        )  # fmt: skip
    if skipped:
        first = min(skipped, key=skipped.__getitem__)
        if not ims:
            raise FileFormatError(
                f"none of the {n_rows} rows names an image of the reconstruction (e.g. {first!r}, "
                f"line {skipped[first]}{closest_key_hint(first, image_sizes)}; the reconstruction "
                f"has {sorted(image_sizes)[:5]})",
                path=p,
            )
        log.warning(
            "%s: rows of %d image(s) not in the reconstruction are skipped (not reconstructed, or "
            "misnamed), e.g. %r on line %d%s",
            p, len(skipped), first, skipped[first], closest_key_hint(first, image_sizes),
        )  # fmt: skip
    return tuple(ims), tuple(tids), np.array(xy, float).reshape(-1, 2)


def _json_number(path: Path, field: str, value: object) -> float:
    """``value`` as a finite number (not a string, a boolean, NaN or infinity), or a
    :class:`FileFormatError` naming ``field`` (a JSON path)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise FileFormatError(f"expected a finite number, got {value!r}", path=path, field=field)
    return float(value)


def _gcp_position(path: Path, where: str, pos: object) -> list[float] | None:
    """``[lon, lat, alt]`` of the ``position`` at ``where`` (``points[3]``), checked; None when it
    has no ``altitude`` (OpenSfM's horizontal-only control; latitude and longitude still checked)."""
    if not isinstance(pos, dict):
        raise FileFormatError(
            f"expected an object with latitude, longitude, altitude, got {pos!r}",
            path=path, field=f"{where}.position",
        )  # fmt: skip
    vals = {}
    for key in ("latitude", "longitude", "altitude"):
        if key not in pos:
            if key == "altitude":
                continue
            raise FileFormatError(
                f"position lacks {key!r} (a GCP needs latitude, longitude and altitude)",
                path=path, field=f"{where}.position.{key}",
            )  # fmt: skip
        vals[key] = _json_number(path, f"{where}.position.{key}", pos[key])
    check_geographic(vals["longitude"], vals["latitude"], path=path, line=None,
                     fields=(f"{where}.position.longitude", f"{where}.position.latitude"),
                     hint="latitude and longitude swapped?")  # fmt: skip
    if "altitude" not in vals:
        return None
    check_height(vals["altitude"], path=path, line=None, field=f"{where}.position.altitude")
    return [vals["longitude"], vals["latitude"], vals["altitude"]]


def _listed(items: list[str], n: int = 5) -> str:
    return ", ".join(items[:n]) + (f" and {len(items) - n} more" if len(items) > n else "")


def read_opensfm_gcps(path: str | Path, image_sizes: dict[str, tuple[int, int]]) -> GcpList:
    """Read ``ground_control_points.json`` as a :class:`GcpList` in EPSG:4979.

    Every field is checked, errors naming the JSON path (``points[3].observations[1].projection``):
    ``points`` a non-empty list of objects; ``id`` a string or integer, unique; ``position`` an
    object with finite ``latitude`` (in [-90, 90]), ``longitude`` (in [-180, 180]) and
    ``altitude`` (a plausible height); ``observations`` a list of objects with a ``shot_id``
    string and a ``projection`` of 2 finite normalised coordinates inside the image (±0.5, and
    :data:`~blockgraph.graphs.frame_assembly.MARK_SLACK_PX`).

    As OpenSfM's own reader, which takes ``altitude`` as optional and warns about a second mark of
    one point in one shot: points without a position, or with one without ``altitude``
    (OpenSfM's horizontal-only control: blockgraph's frame blocks take GCPs with all three
    coordinates only), are not control: skipped with a logged warning naming them and their JSON
    path; a file where no point has a full position is refused. A second mark of one point in one
    shot is left out, the first kept, with a logged warning naming both JSON paths. Observations in shots not in ``image_sizes`` are dropped with a logged warning, and a
    file none of whose observations is in one is refused (a shot named with a folder prefix
    matches its photo by file name, :func:`~blockgraph.graphs.frame_assembly.match_image_names`).
    """
    p = Path(path)
    data = _load_json(p, "OpenSfM GCP file")
    if not isinstance(data, dict):
        raise FileFormatError(
            f"expected a JSON object with 'points', got a {type(data).__name__}", path=p
        )
    points = data.get("points")
    if points is None:
        raise FileFormatError(
            "no GCPs in the file: it has no 'points' (an OpenSfM ground_control_points.json is "
            '{"points": [{"id": ..., "position": {...}, "observations": [...]}, ...]})',
            path=p, field="points",
        )  # fmt: skip
    if not isinstance(points, list):
        raise FileFormatError(
            f"'points' must be a list of GCPs, got {type(points).__name__}", path=p, field="points"
        )
    if not points:
        raise FileFormatError("no GCPs in the file ('points' is empty)", path=p, field="points")
    names: list[str] = []
    first: dict[str, str] = {}
    xyz: list[list[float]] = []
    obs_point: list[int] = []
    obs_shot: list[str] = []
    obs_xy: list[list[float]] = []
    obs_field: list[str] = []
    no_position: list[str] = []
    no_altitude: list[str] = []
    for q, pt in enumerate(points):
        where = f"points[{q}]"
        if not isinstance(pt, dict):
            raise FileFormatError(f"expected a GCP object, got {pt!r}", path=p, field=where)
        pid = pt.get("id", q)
        if isinstance(pid, bool) or not isinstance(pid, (str, int)) or not str(pid).strip():
            raise FileFormatError(
                f"expected a GCP id (a string or integer), got {pid!r}", path=p, field=f"{where}.id"
            )
        name = str(pid).strip()
        if name in first:
            raise FileFormatError(
                f"duplicate GCP id {name!r} (also {first[name]})", path=p, field=f"{where}.id"
            )
        first[name] = where
        pos = pt.get("position")
        if pos is None:
            no_position.append(name)
            continue
        lla = _gcp_position(p, where, pos)
        if lla is None:
            no_altitude.append(f"{name!r} ({where}.position)")
            continue
        xyz.append(lla)
        names.append(name)
        if "observations" not in pt:
            raise FileFormatError(
                f"GCP {name!r} has no 'observations' (a list of its marks: shot_id, projection)",
                path=p, field=f"{where}.observations",
            )  # fmt: skip
        obs = pt["observations"]
        if not isinstance(obs, list):
            raise FileFormatError(
                f"expected a list of marks (shot_id, projection), got {obs!r}",
                path=p, field=f"{where}.observations",
            )  # fmt: skip
        for k, ob in enumerate(obs):
            at = f"{where}.observations[{k}]"
            if not isinstance(ob, dict):
                raise FileFormatError(
                    f"expected a mark object (shot_id, projection), got {ob!r}", path=p, field=at
                )
            for key in ("shot_id", "projection"):
                if key not in ob:
                    raise FileFormatError(
                        f"mark lacks {key!r} (a mark is {{\"shot_id\": image, \"projection\": [x, y]}})",
                        path=p, field=f"{at}.{key}",
                    )  # fmt: skip
            shot = ob.get("shot_id")
            if not isinstance(shot, str) or not shot.strip():
                raise FileFormatError(
                    f"expected the shot's image name, got {shot!r}", path=p, field=f"{at}.shot_id"
                )
            proj = ob.get("projection")
            if not isinstance(proj, list) or len(proj) != 2:
                raise FileFormatError(
                    f"expected the normalised mark [x, y], got {proj!r}",
                    path=p, field=f"{at}.projection",
                )  # fmt: skip
            xy = [_json_number(p, f"{at}.projection[{c}]", v) for c, v in enumerate(proj)]
            obs_point.append(len(names) - 1)
            obs_shot.append(shot)
            obs_xy.append(xy)
            obs_field.append(at)
    if not names:
        raise FileFormatError(
            f"no GCPs in the file: none of its {len(points)} points has a position (latitude, "
            "longitude, altitude); points without one are not control"
            + (f" ({len(no_altitude)} have one without altitude, OpenSfM's horizontal-only "
               "control, which blockgraph's frame blocks do not take)" if no_altitude else ""),
            path=p, field="points",
        )  # fmt: skip
    if no_position:
        log.warning(
            "%s: %d of %d points have no position and are not control (skipped): %s",
            p, len(no_position), len(points), ", ".join(map(repr, no_position[:5]))
            + (", ..." if len(no_position) > 5 else ""),
        )  # fmt: skip
    if no_altitude:
        log.warning(
            "%s: %d of %d points have a position without altitude (OpenSfM's horizontal-only "
            "control; blockgraph's frame blocks take GCPs with all three coordinates) and are not "
            "control (skipped): %s",
            p, len(no_altitude), len(points), _listed(no_altitude),
        )  # fmt: skip
    matched, _ = match_image_names(obs_shot, list(image_sizes))
    shots = [matched.get(s, s) for s in obs_shot]
    keep = [k for k, s in enumerate(shots) if s in image_sizes]
    first_mark: dict[tuple[int, str], int] = {}
    repeated: list[str] = []
    for k in keep:
        k0 = first_mark.setdefault((obs_point[k], shots[k]), k)
        if k0 != k:
            repeated.append(f"{obs_field[k]} (GCP {names[obs_point[k]]!r} in {shots[k]!r}, first {obs_field[k0]})")  # fmt: skip
    if repeated:
        log.warning(
            "%s: %d repeated marks of a GCP in one shot are left out (the first kept): %s",
            p, len(repeated), _listed(repeated),
        )  # fmt: skip
        keep = sorted(first_mark.values())
    dropped = [s for s in dict.fromkeys(obs_shot) if matched.get(s, s) not in image_sizes]
    if obs_shot and not keep:  # (before: a GcpList without marks, "GCPs: 0 pts" and exit 0)
        raise FileFormatError(
            no_image_match_message("GCP observations", obs_shot, sorted(image_sizes), "is in"),
            path=p, field="points",
        )  # fmt: skip
    if dropped:
        log.warning(
            "%s: %d of %d GCP observations are in shots not in the model (left out): %s",
            p, len(obs_shot) - len(keep), len(obs_shot), _name_hints(dropped, list(image_sizes)),
        )  # fmt: skip
    uv = []
    for k in keep:
        w, h = image_sizes[shots[k]]
        col, row = pixels_from_normalised(np.array([obs_xy[k]]), w, h)[0]
        outside = mark_outside_image(shots[k], float(col), float(row), w, h)
        if outside is not None:
            raise FileFormatError(
                f"normalised mark {obs_xy[k]}: {outside}; OpenSfM normalised coordinates are centred "
                "on the image and divided by its larger side (within ±0.5)",
                path=p, field=f"{obs_field[k]}.projection",
            )  # fmt: skip
        uv.append([col, row])
    n = len(names)
    return GcpList(
        "EPSG:4979", tuple(names), (PointRole.GCP,) * n, np.array(xyz, float).reshape(-1, 3), np.full(n, np.nan), np.full(n, np.nan),
        np.array([obs_point[k] for k in keep], np.int64), tuple(shots[k] for k in keep), np.array(uv, float).reshape(-1, 2), p,
        obs_field=tuple(obs_field[k] for k in keep),
    )  # fmt: skip


def _name_hints(names: list[str], valid: list[str]) -> str:
    """``'a' (did you mean 'A.jpg'?), 'b', ...`` for the first few ``names`` (near misses only,
    :func:`~blockgraph.graphs.frame_assembly.name_hint`)."""
    out = []
    for nm in names[:5]:
        h = name_hint(nm, valid)
        out.append(f"{nm!r} (did you mean {h}?)" if h else repr(nm))
    return ", ".join(out) + (f" and {len(names) - 5} more" if len(names) > 5 else "")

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
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.graphs.observations import PointRole
from blockgraph.io.odm_gcp import GcpList
from blockgraph.sensors.frame import BrownDistortion, FrameIntrinsics

__all__ = [
    "OpenSfmReconstruction",
    "read_opensfm_reconstruction",
    "read_opensfm_tracks",
    "read_opensfm_gcps",
    "pixels_from_normalised",
]

F64 = NDArray[np.float64]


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
            f"camera {cid!r} lacks {exc.args[0]!r}", path=path, field=str(exc.args[0])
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


def _load_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FileFormatError(f"cannot read: {exc.strerror}", path=path) from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None


def read_opensfm_reconstruction(path: str | Path, index: int = 0) -> OpenSfmReconstruction:
    """Read reconstruction ``index`` of an OpenSfM ``reconstruction.json``."""
    p = Path(path)
    data = _load_json(p)
    if not isinstance(data, list) or not data:
        raise FileFormatError("expected a non-empty list of reconstructions", path=p)
    if index >= len(data):
        raise FileFormatError(f"reconstruction {index} requested, file has {len(data)}", path=p)
    r = data[index]
    for key in ("cameras", "shots", "points"):
        if key not in r:
            raise FileFormatError(f"reconstruction lacks {key!r}", path=p, field=key)
    ref = r.get("reference_lla", {"latitude": 0.0, "longitude": 0.0, "altitude": 0.0})
    frame = LocalFrame(float(ref["longitude"]), float(ref["latitude"]), float(ref["altitude"]))
    cam_ids = sorted(r["cameras"])
    cams = tuple(_camera(p, cid, r["cameras"][cid]) for cid in cam_ids)
    names = tuple(sorted(r["shots"]))
    rots, cens, cidx, gps, dop = [], [], [], [], []
    for name in names:
        s = r["shots"][name]
        try:
            r_cw = _rotation_from_axis_angle(np.asarray(s["rotation"], float))
            t = np.asarray(s["translation"], float)
            cidx.append(cam_ids.index(s["camera"]))
        except (KeyError, ValueError) as exc:
            raise FileFormatError(
                f"shot {name!r}: bad or missing {exc}", path=p, field=f"shots.{name}"
            ) from None
        rots.append(r_cw.T)
        cens.append(-r_cw.T @ t)
        gps.append(s.get("gps_position", [np.nan] * 3))
        dop.append(float(s.get("gps_dop", np.nan)))
    pnames = tuple(sorted(r["points"], key=lambda x: (len(x), x)))
    xyz = np.array([r["points"][k]["coordinates"] for k in pnames], float).reshape(-1, 3)
    parts = FrameModelParts(
        names, cams, np.array(cidx, np.int64), np.array(rots).reshape(-1, 3, 3), np.array(cens).reshape(-1, 3), pnames, xyz,
        np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
    )  # fmt: skip
    return OpenSfmReconstruction(parts, frame, np.array(gps, float).reshape(-1, 3), np.array(dop))


def read_opensfm_tracks(
    path: str | Path, image_sizes: dict[str, tuple[int, int]]
) -> tuple[tuple[str, ...], tuple[str, ...], F64]:
    """Read ``tracks.csv`` (v0–v3, tab separated): ``(images (K,), track_ids (K,), uv_px (K, 2))``.
    Rows of images not in ``image_sizes`` are skipped."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise FileFormatError(f"cannot read: {exc.strerror}", path=p) from None
    start = 1 if lines and lines[0].startswith("OPENSFM_TRACKS_VERSION") else 0
    ims, tids, xy = [], [], []
    for n, line in enumerate(lines[start:], start=start + 1):
        if not line.strip():
            continue
        tok = line.split("\t")
        if len(tok) < 5:
            raise FileFormatError(
                f"expected >= 5 tab-separated fields, got {len(tok)}", path=p, line=n
            )
        if tok[0] not in image_sizes:
            continue
        try:
            x, y = float(tok[3]), float(tok[4])
        except ValueError:
            raise FileFormatError(
                f"bad coordinates {tok[3:5]}", path=p, line=n, field="x"
            ) from None
        w, h = image_sizes[tok[0]]
        ims.append(tok[0])
        tids.append(tok[1])
        xy.append(pixels_from_normalised(np.array([[x, y]]), w, h)[0])
    return tuple(ims), tuple(tids), np.array(xy, float).reshape(-1, 2)


def read_opensfm_gcps(path: str | Path, image_sizes: dict[str, tuple[int, int]]) -> GcpList:
    """Read ``ground_control_points.json`` as a :class:`GcpList` in EPSG:4979; points without a
    position are skipped (they are not control); observations in unknown images are dropped."""
    p = Path(path)
    data = _load_json(p)
    names, xyz, obs_point, obs_image, uv = [], [], [], [], []
    for q, pt in enumerate(data.get("points", [])):
        pos = pt.get("position")
        if not pos:
            continue
        try:
            xyz.append([float(pos["longitude"]), float(pos["latitude"]), float(pos["altitude"])])
        except KeyError as exc:
            raise FileFormatError(
                f"point {pt.get('id', q)!r}: position lacks {exc.args[0]!r}",
                path=p,
                field=f"points[{q}].position",
            ) from None
        names.append(str(pt.get("id", q)))
        for ob in pt.get("observations", []):
            shot = ob.get("shot_id")
            if shot not in image_sizes:
                continue
            w, h = image_sizes[shot]
            obs_point.append(len(names) - 1)
            obs_image.append(shot)
            uv.append(pixels_from_normalised(np.asarray(ob["projection"], float)[None], w, h)[0])
    n = len(names)
    return GcpList(
        "EPSG:4979", tuple(names), (PointRole.GCP,) * n, np.array(xyz, float).reshape(-1, 3), np.full(n, np.nan), np.full(n, np.nan),
        np.array(obs_point, np.int64), tuple(obs_image), np.array(uv, float).reshape(-1, 2), p,
    )  # fmt: skip

"""Initial orientation of an image set from automatic tie points (a compact incremental SfM).

Steps: EXIF (size, focal length, GPS) → SIFT → pairs (GPS proximity, else all) → ratio-test
matches verified by the essential matrix (RANSAC) → least-squares sub-pixel refinement → union-find
tracks → two-view start (``recoverPose``) → resection of further images (``solvePnPRansac``, on
the model's points and the narrow-baseline tracks too weak for it)
with triangulation of new tracks and a robust (Huber) GTSAM bundle adjustment after each step
(built-in factors; gauge fixed by the first pose and the second centre).

The result is a model in an arbitrary frame (:class:`~blockgraph.graphs.frame_assembly.FrameModelParts`),
which the adjustment pipeline brings into the map frame with a Helmert from GPS or GCPs.
"""

from __future__ import annotations

import logging
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cv2
import gtsam
import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import (
    FileFormatError,
    InvalidInputError,
    UnderconstrainedError,
    closest_key_hint,
)
from blockgraph.factors.frame import (
    CalibrationModel,
    RobustLoss,
    calibration_from_intrinsics,
    intrinsics_vector,
    project_points,
    projection_factor,
    robust_noise,
)
from blockgraph.features.matching import (
    Verification,
    match_descriptors,
    pairs_from_positions,
    refine_subpixel,
    verify_pair,
)
from blockgraph.features.progress import Progress, ProgressLine, reporting_to
from blockgraph.features.sift import detect_sift, read_gray
from blockgraph.features.tracks import Tracks, build_tracks
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.sensors.frame import FrameIntrinsics

__all__ = [
    "TiePointOptions",
    "IncrementalModel",
    "match_images",
    "reconstruct",
    "parts_from_images",
    "IMAGE_SUFFIXES",
]

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")


@dataclass(frozen=True)
class TiePointOptions:
    """Matching options: SIFT size/count, ratio, verification model and threshold, sub-pixel
    refinement, GPS-neighbour pairs ``pairs_k``, minimum verified matches per pair."""

    max_features: int = 6000
    max_size_px: int = 2000
    ratio: float = 0.8
    verification: Verification = Verification.ESSENTIAL_RANSAC
    threshold_px: float = 2.0
    subpixel: bool = True
    pairs_k: int = 8
    min_matches: int = 30


def match_images(
    grays: list[NDArray[np.uint8]],
    names: list[str],
    cameras: list[FrameIntrinsics],
    positions_enu: F64 | None,
    options: TiePointOptions = TiePointOptions(),
    progress: ProgressLine | None = None,
) -> tuple[Tracks, list[tuple[int, int, int]]]:
    """SIFT + pairwise verified matches + tracks. Returns the tracks and ``(i, i2, n_inliers)``.

    ``progress``: receives the progress lines of the feature extraction, the matching and the
    sub-pixel refinement (default: the context's, :func:`~blockgraph.features.progress.reporting_to`).
    """
    feats = []
    bar = Progress("features", len(grays), "photos", progress)
    for q, (g, nm) in enumerate(zip(grays, names, strict=True)):
        feats.append(detect_sift(g, nm, options.max_features, options.max_size_px))
        log.info("SIFT %d/%d %s: %d features", q + 1, len(grays), nm, len(feats[-1]))
        bar.update(q + 1)
    bar.finish(f"{sum(len(f) for f in feats)} keypoints")
    n = len(feats)
    pos = np.full((n, 3), np.nan) if positions_enu is None else positions_enu
    pairs = pairs_from_positions(pos, k=options.pairs_k)
    matches: list[tuple[int, int, NDArray[np.int64]]] = []
    stats = []
    uv_all = [f.uv_px.copy() for f in feats]
    step = max(1, len(pairs) // 10)
    log.info("matching %d image pairs (%d images)", len(pairs), n)
    bar = Progress("matching", len(pairs), "photo pairs", progress)
    for q, (i, i2) in enumerate(pairs):
        if q and q % step == 0:
            log.info("matched %d of %d pairs (%d verified)", q, len(pairs), len(matches))
        if q:
            bar.update(q, f"{len(matches)} verified")
        idx = match_descriptors(feats[i], feats[i2], options.ratio)
        if len(idx) < options.min_matches:
            continue
        uv1, uv2 = feats[i].uv_px[idx[:, 0]], feats[i2].uv_px[idx[:, 1]]
        inl, _ = verify_pair(
            uv1,
            uv2,
            options.verification,
            cameras[i].camera_matrix,
            cameras[i2].camera_matrix,
            options.threshold_px,
        )
        if inl.sum() < options.min_matches:
            continue
        idx = idx[inl]
        matches.append((i, i2, idx))
        stats.append((i, i2, int(len(idx))))
    # (the lines above stop one step short of the end: "matched 14 of 15 pairs")
    log.info("matched %d of %d pairs (%d verified)", len(pairs), len(pairs), len(matches))
    bar.finish(f"{len(matches)} verified")
    tracks = build_tracks([len(f) for f in feats], matches, uv_all, min_length=2)
    if options.subpixel and tracks.track.size:
        # Refine every observation against the track's first (reference) observation.
        uv = tracks.uv_px.copy()
        first = np.r_[True, tracks.track[1:] != tracks.track[:-1]]
        ref_of = np.maximum.accumulate(np.where(first, np.arange(tracks.track.size), 0))
        bar = Progress("sub-pixel refinement", n, "photos", progress)
        for i2 in range(n):
            bar.update(i2)
            sel = np.flatnonzero((tracks.image == i2) & ~first)
            for i in np.unique(tracks.image[ref_of[sel]]).tolist():
                s2 = sel[tracks.image[ref_of[sel]] == i]
                new, ok = refine_subpixel(
                    grays[i], grays[i2], tracks.uv_px[ref_of[s2]], tracks.uv_px[s2]
                )
                keep = ok & (np.linalg.norm(new - tracks.uv_px[s2], axis=1) < 1.5)
                uv[s2[keep]] = new[keep]
        bar.finish(f"{tracks.n_tracks} tracks")
        tracks = Tracks(tracks.track, tracks.image, tracks.keypoint, uv)
    return tracks, stats


@dataclass(frozen=True)
class IncrementalModel:
    """Registered images (indices), their poses and the triangulated tracks (model frame)."""

    registered: NDArray[np.int64]
    world_from_cam_rotation: F64
    centre: F64
    track_xyz: F64  # (T, 3), NaN where not triangulated


def _normalised(cam: FrameIntrinsics, uv: F64) -> F64:
    xd = (uv[:, 0] - cam.cx_px) / cam.fx_px
    yd = (uv[:, 1] - cam.cy_px) / cam.fy_px
    x, y = cam.distortion.undistort(xd, yd)
    return np.column_stack([x, y])


def _triangulate(
    tracks: Tracks,
    reg: NDArray[np.bool_],
    rot: F64,
    cen: F64,
    cameras: list[FrameIntrinsics],
    min_angle_deg: float = 1.5,
) -> F64:
    sel = reg[tracks.image]
    k = np.flatnonzero(sel)
    t, i = tracks.track[k], tracks.image[k]
    d = np.empty((k.size, 3))
    for c in set(i.tolist()):
        s = i == c
        xy = _normalised(cameras[c], tracks.uv_px[k[s]])
        d[s] = np.column_stack([xy, np.ones(len(xy))])
    d = np.einsum("kab,kb->ka", rot[i], d)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    nt = tracks.n_tracks
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = np.zeros((nt, 3, 3))
    b = np.zeros((nt, 3))
    np.add.at(a, t, proj)
    np.add.at(b, t, np.einsum("kab,kb->ka", proj, cen[i]))
    cnt = np.bincount(t, minlength=nt)
    out = np.full((nt, 3), np.nan)
    good = np.flatnonzero(cnt >= 2)
    good = good[np.linalg.cond(a[good]) < 1e6] if good.size else good
    if good.size:
        out[good] = np.linalg.solve(a[good], b[good][:, :, None])[:, :, 0]
    # Triangulation angle: max angle between rays of a track (approximate by spread of directions).
    dmean = np.zeros((nt, 3))
    np.add.at(dmean, t, d)
    spread = 1.0 - np.linalg.norm(dmean, axis=1) / np.maximum(cnt, 1)
    out[spread < (1 - np.cos(np.deg2rad(min_angle_deg))) / 4] = np.nan
    # In front of every camera.
    ok = np.isfinite(out[t]).all(axis=1)
    depth = np.einsum("kab,ka->kb", rot[i], out[t] - cen[i])[:, 2]
    behind = np.unique(t[ok & (depth <= 0)])
    out[behind] = np.nan
    return out


def _resection_points(
    tracks: Tracks,
    reg: NDArray[np.bool_],
    rot: F64,
    cen: F64,
    xyz: F64,
    cameras: list[FrameIntrinsics],
    max_error_px: float = 4.0,
) -> F64:
    """The model's points ``xyz`` plus, for resection only, the tracks it leaves out for their
    small triangulation angle: seen by two or more registered images, well conditioned and
    reprojecting within ``max_error_px`` in every registered view. An image taken next to the
    registered ones sees most of its 3D tie points in their narrow-baseline tracks; a point's
    depth error (σ/θ relative, for σ the rays' angular noise and θ their angle) moves its
    projection in a view at an angle θ' from them by about σ·θ'/θ, small for such a neighbour:
    these points fix its pose although they are too weak for the model (and are not put in it).
    Found on the Lund walk-around: 16.jpg saw 110 tracks with two registered rays, 22 of them at
    the model's 1.5 deg, and PnP kept 9 of those (10 needed) or 11, as the keypoints moved by
    0.25 px; with the narrow ones 79 of 102."""
    low = _triangulate(tracks, reg, rot, cen, cameras, min_angle_deg=0.0)
    low[np.isfinite(xyz).all(axis=1)] = np.nan
    k = np.flatnonzero(reg[tracks.image] & np.isfinite(low[tracks.track]).all(axis=1))
    if k.size:
        q = np.array([intrinsics_vector(cameras[i]) for i in tracks.image[k]])
        uv, depth = project_points(
            rot[tracks.image[k]], cen[tracks.image[k]], low[tracks.track[k]], q
        )
        err = np.linalg.norm(uv - tracks.uv_px[k], axis=1)
        low[np.unique(tracks.track[k][~(err < max_error_px) | ~(depth > 0)])] = np.nan
    return np.where(np.isfinite(xyz), xyz, low)


def _bundle(
    tracks: Tracks,
    reg_idx: NDArray[np.int64],
    rot: F64,
    cen: F64,
    xyz: F64,
    cameras: list[FrameIntrinsics],
    gauge: tuple[int, int],
    iterations: int = 30,
) -> tuple[F64, F64, F64]:
    """Huber BA of the registered images and triangulated tracks (gauge: pose of ``gauge[0]``
    fixed, centre of ``gauge[1]`` fixed)."""
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    noise = robust_noise(gtsam.noiseModel.Isotropic.Sigma(2, 1.0), RobustLoss.HUBER, 1.345)
    reg = np.zeros(len(rot), bool)
    reg[reg_idx] = True
    k = np.flatnonzero(reg[tracks.image] & np.isfinite(xyz[tracks.track]).all(axis=1))
    cals = [calibration_from_intrinsics(c, CalibrationModel.BROWN) for c in cameras]
    for kk in k.tolist():
        i, t = int(tracks.image[kk]), int(tracks.track[kk])
        graph.add(
            projection_factor(
                tracks.uv_px[kk], noise, gtsam.symbol("x", i), gtsam.symbol("p", t), cals[i]
            )
        )
    for i in reg_idx.tolist():
        values.insert(gtsam.symbol("x", i), gtsam.Pose3(gtsam.Rot3(rot[i]), cen[i]))
    for t in np.unique(tracks.track[k]).tolist():
        values.insert(gtsam.symbol("p", t), xyz[t])
    g0, g1 = gauge
    graph.add(
        gtsam.PriorFactorPose3(
            gtsam.symbol("x", g0),
            gtsam.Pose3(gtsam.Rot3(rot[g0]), cen[g0]),
            gtsam.noiseModel.Isotropic.Sigma(6, 1e-6),
        )
    )
    graph.add(
        gtsam.PoseTranslationPrior3D(
            gtsam.symbol("x", g1),
            gtsam.Pose3(gtsam.Rot3(rot[g1]), cen[g1]),
            gtsam.noiseModel.Isotropic.Sigma(3, 1e-6),
        )
    )
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    res = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    rot, cen, xyz = rot.copy(), cen.copy(), xyz.copy()
    for i in reg_idx.tolist():
        p = res.atPose3(gtsam.symbol("x", i))
        rot[i], cen[i] = p.rotation().matrix(), p.translation()
    for t in np.unique(tracks.track[k]).tolist():
        xyz[t] = res.atPoint3(gtsam.symbol("p", t))
    # Drop tracks with a large reprojection error.
    q = np.array([intrinsics_vector(cameras[i]) for i in tracks.image[k]])
    uv, depth = project_points(rot[tracks.image[k]], cen[tracks.image[k]], xyz[tracks.track[k]], q)
    err = np.linalg.norm(uv - tracks.uv_px[k], axis=1)
    bad = np.unique(tracks.track[k][~(err < 4.0) | ~(depth > 0)])
    xyz[bad] = np.nan
    return rot, cen, xyz


def reconstruct(
    tracks: Tracks,
    cameras: list[FrameIntrinsics],
    pair_stats: list[tuple[int, int, int]],
    min_inliers: int = 20,
    min_pnp_inliers: int = 10,
    progress: ProgressLine | None = None,
) -> IncrementalModel:
    """Incremental reconstruction from ``tracks``; raises if no initial pair works.

    ``min_inliers``: triangulated points needed for the two-view start; ``min_pnp_inliers``:
    RANSAC inliers needed to resect a further image (low, because the bundle adjustment after each
    step and the final robust adjustment check it). The next image is the one seeing most
    resection points (:func:`_resection_points`: the model's, and the narrow-baseline tracks too
    weak for it); one that fails is tried again once another image is registered.
    ``progress``: receives a line as the images are registered (default: the context's,
    :func:`~blockgraph.features.progress.reporting_to`)."""
    n = len(cameras)
    if not pair_stats:
        raise UnderconstrainedError("no image pair has enough verified matches", ["tie points"])
    rot = np.tile(np.eye(3), (n, 1, 1))
    cen = np.zeros((n, 3))
    best = None
    for i, i2, _ in sorted(pair_stats, key=lambda s: -s[2])[:6]:
        common = np.intersect1d(tracks.track[tracks.image == i], tracks.track[tracks.image == i2])
        k1 = np.flatnonzero(tracks.image == i)[np.isin(tracks.track[tracks.image == i], common)]
        k2 = np.flatnonzero(tracks.image == i2)[np.isin(tracks.track[tracks.image == i2], common)]
        k1 = k1[np.argsort(tracks.track[k1])]
        k2 = k2[np.argsort(tracks.track[k2])]
        n1, n2 = (
            _normalised(cameras[i], tracks.uv_px[k1]),
            _normalised(cameras[i2], tracks.uv_px[k2]),
        )
        if len(n1) < 8:
            continue
        f = cameras[i].fx_px
        e, mask = cv2.findEssentialMat(n1, n2, np.eye(3), cv2.RANSAC, 0.999, 2.0 / f)
        if e is None or e.shape != (3, 3):
            continue
        n_in, r, t, mask2 = cv2.recoverPose(e, n1, n2, np.eye(3), mask=mask)
        r0, c0 = np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3))
        r0[i2] = r.T
        c0[i2] = (-r.T @ t).ravel()
        reg = np.zeros(n, bool)
        reg[[i, i2]] = True
        xyz = _triangulate(tracks, reg, r0, c0, cameras, min_angle_deg=2.0)
        score = int(np.isfinite(xyz).all(axis=1).sum())
        if best is None or score > best[0]:
            best = (score, i, i2, r0, c0, xyz)
    if best is None or best[0] < min_inliers:
        raise UnderconstrainedError(
            "no image pair gives a well-conditioned two-view start", ["tie points"]
        )
    _, i0, i1, rot, cen, xyz = best
    registered = [i0, i1]
    bar = Progress("orientation", n, "photos registered", progress)
    rot, cen, xyz = _bundle(tracks, np.array(registered), rot, cen, xyz, cameras, (i0, i1))
    bar.update(len(registered))
    failed: set[int] = set()
    while len(registered) + len(failed) < n:
        reg = np.zeros(n, bool)
        reg[registered] = True
        xyz_res = _resection_points(tracks, reg, rot, cen, xyz, cameras)
        has3d = np.isfinite(xyz_res[tracks.track]).all(axis=1)
        cand = [
            (int(((tracks.image == i) & has3d).sum()), i)
            for i in range(n)
            if i not in registered and i not in failed
        ]
        cnt, i = max(cand)
        if cnt < min_pnp_inliers:
            break
        k = np.flatnonzero((tracks.image == i) & has3d)
        obj = xyz_res[tracks.track[k]]
        img = _normalised(cameras[i], tracks.uv_px[k])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj,
            img,
            np.eye(3),
            None,
            reprojectionError=4.0 / cameras[i].fx_px,
            confidence=0.999,
            iterationsCount=2000,
        )
        if not ok or inl is None or len(inl) < min_pnp_inliers:
            failed.add(i)
            continue
        failed.clear()  # the model grew: images that failed may now see enough points
        r_cw, _ = cv2.Rodrigues(rvec)
        rot[i] = r_cw.T
        cen[i] = (-r_cw.T @ tvec).ravel()
        registered.append(i)
        reg = np.zeros(n, bool)
        reg[registered] = True
        new = _triangulate(tracks, reg, rot, cen, cameras)
        xyz = np.where(np.isfinite(xyz), xyz, new)
        rot, cen, xyz = _bundle(tracks, np.array(registered), rot, cen, xyz, cameras, (i0, i1))
        # Re-triangulate tracks dropped earlier (more rays now) and keep the bundle's points.
        again = _triangulate(tracks, reg, rot, cen, cameras)
        xyz = np.where(np.isfinite(xyz), xyz, again)
        bar.update(len(registered))
    bar.finish(done=len(registered))
    if failed or len(registered) < n:  # parts_from_images names them
        log.info("%d of %d images could not be registered", n - len(registered), n)
    return IncrementalModel(np.array(sorted(registered), np.int64), rot, cen, xyz)


def parts_from_images(
    image_dir: str | Path,
    gps_csv: Path | None = None,
    gps_crs: str = "EPSG:4979",
    geoid_undulation_m: float | None = None,
    focal_px: float | None = None,
    options: TiePointOptions = TiePointOptions(),
    progress: ProgressLine | None = None,
) -> tuple[FrameModelParts, F64, dict[str, Any]]:
    """Images → (model in an arbitrary frame, GPS ``lonlath (I, 3)`` per registered image, info).

    ``progress``: receives progress lines of the reading, feature extraction, matching and
    orientation of the photos (:class:`~blockgraph.features.progress.Progress`); None: the
    context's (:func:`~blockgraph.features.progress.reporting_to`), by default none."""
    with reporting_to(progress) if progress is not None else nullcontext():
        return _parts_from_images(
            image_dir, gps_csv, gps_crs, geoid_undulation_m, focal_px, options
        )


def _parts_from_images(
    image_dir: str | Path,
    gps_csv: Path | None,
    gps_crs: str,
    geoid_undulation_m: float | None,
    focal_px: float | None,
    options: TiePointOptions,
) -> tuple[FrameModelParts, F64, dict[str, Any]]:
    from blockgraph.frames.map_crs import geodetic_from_map
    from blockgraph.io.exif import read_exif

    d = Path(image_dir)
    paths = (
        sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if d.is_dir() else []
    )
    if len(paths) < 2:
        raise InvalidInputError(f"{d}: need at least 2 images with suffix {IMAGE_SUFFIXES}")
    exifs = [read_exif(p) for p in paths]
    names = [p.name for p in paths]
    cameras = []
    for e in exifs:
        f = focal_px if focal_px is not None else e.focal_px
        if not np.isfinite(f):
            raise InvalidInputError(f"{e.name}: no focal length in EXIF; pass --focal-px")
        cameras.append(FrameIntrinsics.ideal(e.width_px, e.height_px, float(f)))
    llh = np.full((len(paths), 3), np.nan)
    if gps_csv is not None:
        from blockgraph.io.gps_csv import read_gps_csv

        table = read_gps_csv(gps_csv, gps_crs)
        g = geodetic_from_map(table.xyz_map, table.crs, geoid_undulation_m)
        for q, nm in enumerate(table.images):
            if nm in names:
                llh[names.index(nm)] = g[q]
        unknown = [nm for nm in table.images if nm not in names]
        if unknown:
            log.warning(
                "%d of %d GPS rows in %s name no image in %s (left out), e.g. %r%s",
                len(unknown), len(table.images), gps_csv, d, unknown[0], closest_key_hint(unknown[0], names),
            )  # fmt: skip
    else:
        for i, e in enumerate(exifs):
            if e.has_gps:
                llh[i] = geodetic_from_map(
                    np.array([[e.lon_deg, e.lat_deg, e.alt_m]]), gps_crs, geoid_undulation_m
                )[0]
    pos = None
    ok = np.isfinite(llh).all(axis=1)
    if ok.sum() >= 2:
        frame = LocalFrame(
            float(llh[ok, 0].mean()), float(llh[ok, 1].mean()), float(llh[ok, 2].mean())
        )
        pos = np.full((len(paths), 3), np.nan)
        pos[ok] = frame.enu_from_geodetic(llh[ok, 0], llh[ok, 1], llh[ok, 2])
    grays = []
    bar = Progress("reading", len(paths), "photos")
    for q, p in enumerate(paths):
        grays.append(read_gray(p))
        bar.update(q + 1)
    bar.finish()
    for e, gray, p in zip(exifs, grays, paths, strict=True):
        if gray.shape != (e.height_px, e.width_px):
            raise FileFormatError(
                f"decoded {gray.shape[1]} x {gray.shape[0]} px, but its header (EXIF Orientation "
                f"{e.orientation} applied) says {e.width_px} x {e.height_px}",
                path=p,
            )
    tracks, stats = match_images(grays, names, cameras, pos, options)
    model = reconstruct(tracks, cameras, stats)
    reg = model.registered
    unregistered = [names[i] for i in sorted(set(range(len(paths))) - set(reg.tolist()))]
    if unregistered:
        log.warning(
            "%d of %d images could not be registered (too few tie points with the others), left out: %s",
            len(unregistered), len(paths), ", ".join(unregistered),
        )  # fmt: skip
    # track_xyz is (T, 3), so this is a (T,) mask, not a scalar
    tri = cast(NDArray[np.bool_], np.isfinite(model.track_xyz).all(axis=1))
    k = np.flatnonzero(np.isin(tracks.image, reg) & tri[tracks.track])
    tids = np.unique(tracks.track[k])
    t_new = np.full(tracks.n_tracks, -1, np.int64)
    t_new[tids] = np.arange(tids.size)
    i_new = np.full(len(paths), -1, np.int64)
    i_new[reg] = np.arange(reg.size)
    uniq: dict[tuple[int, int, float], int] = {}
    cam_index = []
    cams_out: list[FrameIntrinsics] = []
    for i in reg.tolist():
        c = cameras[i]
        key = (c.width_px, c.height_px, c.fx_px)
        if key not in uniq:
            uniq[key] = len(cams_out)
            cams_out.append(c)
        cam_index.append(uniq[key])
    parts = FrameModelParts(
        tuple(names[i] for i in reg), tuple(cams_out), np.array(cam_index, np.int64), model.world_from_cam_rotation[reg],
        model.centre[reg], tuple(str(t) for t in tids.tolist()), model.track_xyz[tids], i_new[tracks.image[k]],
        t_new[tracks.track[k]], tracks.uv_px[k],
    )  # fmt: skip
    info = {
        "n_images": len(paths), "n_registered": int(reg.size), "n_pairs": len(stats), "n_tracks": int(tids.size),
        "n_observations": int(k.size), "unregistered": unregistered, "pairs": [{"i": names[a], "j": names[b], "inliers": m} for a, b, m in stats],
    }  # fmt: skip
    return parts, llh[reg], info

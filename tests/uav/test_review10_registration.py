"""Registration of images taken close together (review 10).

Found when SIFT's +0.25 px keypoint bias was removed: the Lund walk-around registered 24, 15, 15
and 24 of its 29 photos with all keypoints shifted by 0.0, 0.1, 0.25 and 0.4 px. An image was
resected only from the model's points, those triangulated at 1.5 deg or more; a photo taken next
to the registered ones sees most of its 3D tie points in their narrow-baseline tracks (Lund 16.jpg:
110 tracks with two registered rays, 22 of them at 1.5 deg, of which PnP kept 9 < 10, or 11 by
a hair), and those few wide ones are the long tracks, where a wrong match lands. Now resection
also uses the narrow tracks that reproject within 4 px in every registered view (only for the
pose: they do not enter the model): Lund 29 of 29 at every shift.
"""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.features.initialise import _resection_points, _triangulate, reconstruct
from blockgraph.features.tracks import Tracks
from blockgraph.sensors.frame import FrameIntrinsics

CAM = FrameIntrinsics.ideal(1024, 768, 1000.0)


def _walk(seed: int = 0, step_m: float = 0.15, n_narrow: int = 20, shift_px: float = 0.0):
    """Sideways walk along a scene 12-28 m away: three photos 1.2 m apart (the two-view start),
    then ``n_narrow`` photos ``step_m`` apart (0.43 deg at 20 m); tracks of 2-6 consecutive
    photos (so a narrow track spans at most 1.7 deg), 0.5 px noise, every keypoint shifted by
    ``shift_px``. Returns the tracks, cameras, pair statistics and the true centres."""
    rng = np.random.default_rng(seed)
    xs = np.r_[0.0, 1.2, 2.4, 2.4 + step_m * np.arange(1, n_narrow + 1)]
    cen = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    n = len(xs)
    tr: list[int] = []
    im: list[int] = []
    uv: list[np.ndarray] = []
    starts = np.r_[np.zeros(300, int), np.ones(300, int), rng.integers(0, n - 1, 150 * n)]
    for s in starts.tolist():
        ln = int(min(rng.integers(2, 7), n - s))
        mid = cen[s + ln // 2]
        z = 20.0 + rng.uniform(-8, 8)
        p = np.array([mid[0] + (rng.uniform(50, 974) - 511.5) * z / 1000, (rng.uniform(50, 718) - 383.5) * z / 1000, z])  # fmt: skip
        c = cen[s : s + ln]
        u = (p[0] - c[:, 0]) / p[2] * 1000 + 511.5
        v = (p[1] - c[:, 1]) / p[2] * 1000 + 383.5
        if ln < 2 or not ((u > 5) & (u < 1018) & (v > 5) & (v < 762)).all():
            continue
        t = tr[-1] + 1 if tr else 0
        tr += [t] * ln
        im += list(range(s, s + ln))
        uv += list(np.column_stack([u, v]) + rng.normal(0, 0.5, (ln, 2)) + shift_px)
    tracks = Tracks(np.array(tr), np.array(im), np.arange(len(tr)), np.array(uv))
    stats = []
    for a in range(n):
        for b in range(a + 1, n):
            k = np.intersect1d(tracks.track[tracks.image == a], tracks.track[tracks.image == b])
            if k.size >= 30:
                stats.append((a, b, int(k.size)))
    return tracks, [CAM] * n, stats, cen


@pytest.mark.parametrize("shift_px", [0.0, 0.1, 0.25, 0.4])
def test_narrow_baseline_walk_registers_every_photo(shift_px):
    """Before: 7 of 23 (the three wide photos and four narrow ones, then no image had 10 PnP
    inliers among the wide-angle points). Now all 23, at every keypoint shift, with the true
    relative geometry (centres within 2 % of the walk, rotations within 1 deg)."""
    tracks, cams, stats, cen = _walk(shift_px=shift_px)
    m = reconstruct(tracks, cams, stats)
    assert m.registered.tolist() == list(range(len(cams)))
    # similarity from the model to the truth (Umeyama) on the centres
    a, b = m.centre, cen
    am, bm = a - a.mean(axis=0), b - b.mean(axis=0)
    u, s, vt = np.linalg.svd(bm.T @ am)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    scale = np.trace(np.diag(s) @ d) / (am**2).sum()
    err = np.linalg.norm(scale * am @ r.T - bm, axis=1)
    assert err.max() < 0.02 * np.ptp(cen[:, 0])  # measured 0.02-0.06 m of 5.4 m
    # the true cameras are parallel: each one's rotation from the first (measured ≤ 0.46 deg)
    rel = np.einsum("nab,ab->n", m.world_from_cam_rotation, m.world_from_cam_rotation[0])
    assert np.degrees(np.arccos(np.clip((rel - 1) / 2, -1, 1))).max() < 1.0


def test_narrow_tracks_are_for_resection_only():
    """The model keeps only points triangulated at 1.5 deg or more; the resection points add the
    narrower tracks that reproject within 4 px, and leave out a track with a wrong match."""
    tracks, cams, _, cen = _walk()
    n = len(cams)
    reg = np.zeros(n, bool)
    reg[3:11] = True  # eight narrow photos
    rot = np.tile(np.eye(3), (n, 1, 1))
    model = _triangulate(tracks, reg, rot, cen, cams)
    # a wrong match in a registered view of a narrow track
    narrow = np.flatnonzero(~np.isfinite(model).all(axis=1))
    seen = np.bincount(tracks.track[reg[tracks.image]], minlength=tracks.n_tracks)
    t_bad = int(narrow[seen[narrow] >= 3][0])
    uv = tracks.uv_px.copy()
    uv[np.flatnonzero((tracks.track == t_bad) & reg[tracks.image])[1]] += [0.0, 30.0]
    bad = Tracks(tracks.track, tracks.image, tracks.keypoint, uv)
    res = _resection_points(bad, reg, rot, cen, model, cams)
    kept = np.isfinite(model).all(axis=1)
    np.testing.assert_array_equal(res[kept], model[kept])
    added = np.isfinite(res).all(axis=1) & ~kept
    assert added.sum() > kept.sum()  # most tracks of a narrow walk
    assert not np.isfinite(res[t_bad]).any()
    assert np.all(seen[added] >= 2)

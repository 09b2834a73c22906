"""Automatic tie points: matching accuracy on a synthetic warped texture, tracks, pairs."""

from __future__ import annotations

import cv2
import numpy as np

from blockgraph.features.matching import (
    Verification,
    match_descriptors,
    pairs_from_positions,
    refine_subpixel,
    verify_pair,
)
from blockgraph.features.sift import detect_sift
from blockgraph.features.tracks import build_tracks


def _texture(rng, h=600, w=800):
    img = np.zeros((h, w), np.float32)
    for s in (3, 9, 27):
        n = rng.normal(0, 1, (h // s + 2, w // s + 2)).astype(np.float32)
        img += cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC) * s
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return img.astype(np.uint8)


def _warp_points(hmat, uv):
    x = np.column_stack([uv, np.ones(len(uv))]) @ hmat.T
    return x[:, :2] / x[:, 2:]


def test_sift_matching_verification_and_subpixel():
    rng = np.random.default_rng(0)
    img1 = _texture(rng)
    # A mild projective warp; cv2.warpPerspective maps pixel centres (0-based) as we do.
    hmat = np.array([[0.97, 0.05, 12.3], [-0.04, 0.99, -7.6], [2e-5, -1e-5, 1.0]])
    img2 = cv2.warpPerspective(img1, hmat, (800, 600), flags=cv2.INTER_CUBIC)
    f1, f2 = detect_sift(img1, "a"), detect_sift(img2, "b")
    assert len(f1) > 500 and len(f2) > 500
    idx = match_descriptors(f1, f2, ratio=0.8)
    uv1, uv2 = f1.uv_px[idx[:, 0]], f2.uv_px[idx[:, 1]]
    inl, fmat = verify_pair(uv1, uv2, Verification.FUNDAMENTAL_LMEDS, threshold_px=1.5)
    assert inl.sum() > 300 and fmat.shape == (3, 3)
    err = np.linalg.norm(uv2[inl] - _warp_points(hmat, uv1[inl]), axis=1)
    assert np.median(err) < 0.5
    refined, ok = refine_subpixel(img1, img2, uv1[inl], uv2[inl])
    err_ref = np.linalg.norm(refined[ok] - _warp_points(hmat, uv1[inl][ok]), axis=1)
    assert ok.mean() > 0.9
    # Translation-only LSM window: under a 4 % scale/rotation warp it stays at SIFT's level.
    assert np.median(err_ref) < 0.15
    # Gross mismatches are rejected by the verification.
    bad = np.linalg.norm(uv2 - _warp_points(hmat, uv1), axis=1) > 5
    assert not (inl & bad).any()


def test_least_squares_refinement_beats_sift_on_translation():
    """Near-translation pairs (nadir UAV sequences): LK refinement 0.09 -> ~0.04 px median."""
    rng = np.random.default_rng(0)
    img1 = _texture(rng)
    hmat = np.array([[1.0, 0.0, 3.37], [0.0, 1.0, -2.61], [0.0, 0.0, 1.0]])
    img2 = cv2.warpPerspective(img1, hmat, (800, 600), flags=cv2.INTER_CUBIC)
    f1, f2 = detect_sift(img1), detect_sift(img2)
    idx = match_descriptors(f1, f2)
    uv1, uv2 = f1.uv_px[idx[:, 0]], f2.uv_px[idx[:, 1]]
    inl, _ = verify_pair(uv1, uv2, Verification.FUNDAMENTAL_RANSAC, threshold_px=1.5)
    err = np.linalg.norm(uv2[inl] - _warp_points(hmat, uv1[inl]), axis=1)
    refined, ok = refine_subpixel(img1, img2, uv1[inl], uv2[inl])
    err_ref = np.linalg.norm(refined[ok] - _warp_points(hmat, uv1[inl][ok]), axis=1)
    assert np.median(err_ref) < 0.6 * np.median(err[ok])


def test_tracks_union_find_drops_inconsistent():
    uv = [np.arange(10.0).reshape(5, 2) + 100 * i for i in range(3)]
    matches = [
        (0, 1, np.array([[0, 0], [1, 1], [2, 2]])),
        (1, 2, np.array([[0, 0], [1, 1], [3, 3]])),
        # keypoints 2 and 4 of image 2 both join track of image-0 keypoint 2 -> inconsistent
        (0, 2, np.array([[2, 4], [0, 0]])),
        (1, 2, np.array([[2, 2]])),
    ]
    t = build_tracks([5, 5, 5], matches, uv)
    lengths = np.bincount(t.track)
    assert sorted(lengths.tolist()) == [2, 3, 3]  # (0:0,1:0,2:0), (0:1,1:1,2:1), (1:3,2:3)
    for k in range(t.track.size):
        np.testing.assert_array_equal(t.uv_px[k], uv[t.image[k]][t.keypoint[k]])
    assert not np.isin(4, t.keypoint[t.image == 2])


def test_pairs_from_positions():
    pos = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [1000, 0, 0], [np.nan] * 3])
    pairs = pairs_from_positions(pos, k=1)
    assert (0, 1) in pairs and (1, 2) in pairs and (2, 3) in pairs
    assert all((q, 4) in pairs for q in range(4))  # no position: paired with everything


def test_refinement_of_images_of_different_sizes():
    """Two crops of a stereo pair differ in size (Ventoux: 500 x 500 and 495 x 498 px); OpenCV 5's
    calcOpticalFlowPyrLK refuses that (an assertion in lkpyramid.cpp: refine=True failed on every
    real pair). The images are padded to a common size; the refined points still recover the
    known shift, and a window reaching the padding is not accepted."""
    rng = np.random.default_rng(2)
    img1 = _texture(rng, 500, 500)
    shift = np.array([3.37, -2.61])
    hmat = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]], [0.0, 0.0, 1.0]])
    img2 = cv2.warpPerspective(img1, hmat, (500, 500), flags=cv2.INTER_CUBIC)[:495, :498]
    uv1 = rng.uniform(30, 460, size=(200, 2))
    truth = uv1 + shift
    start = truth + rng.uniform(-0.4, 0.4, size=truth.shape)
    near_edge = np.array([[495.0, 250.0]])  # its window in img2 reaches past column 497
    refined, ok = refine_subpixel(
        img1, img2, np.vstack([uv1, near_edge - shift]), np.vstack([start, near_edge])
    )
    assert ok[:-1].mean() > 0.9 and not ok[-1]
    err = np.linalg.norm(refined[:-1][ok[:-1]] - truth[ok[:-1]], axis=1)
    assert np.median(err) < 0.05


def test_sift_keypoints_sit_on_the_blob_centres():
    """OpenCV's SIFT without precise upscaling puts keypoints +0.25 px right and down of the
    blob centre (found in review: 0.23 px on real images); blockgraph's convention is 0-based
    pixel centres, so a keypoint must sit on its blob, as a hand-measured GCP mark does."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:600, 0:600].astype(float)
    img = np.zeros((600, 600))
    centres = rng.uniform(20, 580, size=(300, 2))
    for c, s in zip(centres, rng.uniform(2.0, 4.0, 300), strict=True):
        img += 200 * np.exp(-((xx - c[0]) ** 2 + (yy - c[1]) ** 2) / (2 * s * s))
    f = detect_sift(np.clip(img + 20, 0, 255).astype(np.uint8), max_features=2000)
    d = np.linalg.norm(f.uv_px[:, None, :] - centres[None], axis=2)
    near = d.min(axis=1) < 1.0
    assert near.sum() > 200
    off = f.uv_px[near] - centres[d.argmin(axis=1)[near]]
    assert np.all(np.abs(np.median(off, axis=0)) < 0.02)  # measured < 0.002 px (0.25 before)

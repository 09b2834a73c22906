"""Pairwise matching: ratio test, mutual check, geometric verification, sub-pixel refinement.

* candidate pairs from GPS proximity (:func:`pairs_from_positions`) or all pairs;
* exact nearest neighbours (OpenCV brute force, L2), Lowe's ratio test and a mutual-consistency
  check;
* geometric verification: the essential matrix (RANSAC, with known intrinsics) or the
  fundamental matrix (LMedS, as in the seed paper, or RANSAC);
* optional sub-pixel refinement of the second point by least-squares (Lucas–Kanade) matching
  of a small window (:func:`refine_subpixel`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.features.sift import Features

__all__ = [
    "Verification",
    "PairMatches",
    "pairs_from_positions",
    "match_descriptors",
    "verify_pair",
    "refine_subpixel",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class Verification(Enum):
    """Geometric model for verification."""

    ESSENTIAL_RANSAC = "essential-ransac"
    FUNDAMENTAL_LMEDS = "fundamental-lmeds"
    FUNDAMENTAL_RANSAC = "fundamental-ransac"


@dataclass(frozen=True)
class PairMatches:
    """Verified matches between images ``i < i2``: keypoint indices ``idx (M, 2)``, refined
    ``uv2_px (M, 2)`` (second image), and the verifying model ``(3, 3)``."""

    i: int
    i2: int
    idx: I64
    uv2_px: F64
    model: F64


def pairs_from_positions(
    positions: F64, k: int = 8, max_distance_m: float | None = None
) -> list[tuple[int, int]]:
    """Pairs ``(i, i2)``, ``i < i2``, of each image with its ``k`` nearest neighbours by position
    ``(I, 3)``; NaN rows pair with everything."""
    p = np.asarray(positions, float)
    n = len(p)
    ok = np.isfinite(p).all(axis=1)
    pairs: set[tuple[int, int]] = set()
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    for i in range(n):
        if not ok[i]:
            pairs.update((min(i, q), max(i, q)) for q in range(n) if q != i)
            continue
        order = [q for q in np.argsort(d[i]) if q != i and ok[q]]
        for q in order[:k]:
            if max_distance_m is None or d[i, q] <= max_distance_m:
                pairs.add((min(i, int(q)), max(i, int(q))))
    return sorted(pairs)


def match_descriptors(a: Features, b: Features, ratio: float = 0.8, mutual: bool = True) -> I64:
    """Indices ``(M, 2)`` of ratio-test (and mutually consistent) nearest-neighbour matches."""
    if not 0 < ratio < 1:
        raise InvalidInputError(f"ratio must be in (0, 1), got {ratio}")
    if len(a) < 2 or len(b) < 2:
        return np.zeros((0, 2), np.int64)
    # Exact brute-force L2 matching: deterministic (FLANN's randomised trees depend on OpenCV's
    # global RNG state) and, for a few thousand features per image, as fast.
    bf = cv2.BFMatcher(cv2.NORM_L2)
    ab = bf.knnMatch(a.descriptors, b.descriptors, k=2)
    fwd = np.array(
        [
            [m[0].queryIdx, m[0].trainIdx]
            for m in ab
            if len(m) == 2 and m[0].distance < ratio * m[1].distance
        ],
        np.int64,
    ).reshape(-1, 2)
    if not mutual or not len(fwd):
        return fwd
    ba = bf.knnMatch(b.descriptors, a.descriptors, k=1)
    back = np.full(len(b), -1, np.int64)
    for m in ba:
        if m:
            back[m[0].queryIdx] = m[0].trainIdx
    return fwd[back[fwd[:, 1]] == fwd[:, 0]]


def verify_pair(
    uv1_px: F64,
    uv2_px: F64,
    method: Verification = Verification.ESSENTIAL_RANSAC,
    camera_matrix1: F64 | None = None,
    camera_matrix2: F64 | None = None,
    threshold_px: float = 2.0,
    confidence: float = 0.999,
) -> tuple[NDArray[np.bool_], F64]:
    """Inlier mask ``(M,)`` and the 3×3 model. Essential verification works in normalised
    coordinates (pixels undistorted only by ``K``; pass undistorted pixels for strong lenses)."""
    m = len(uv1_px)
    if m < 8:
        return np.zeros(m, bool), np.full((3, 3), np.nan)
    if method is Verification.ESSENTIAL_RANSAC:
        if camera_matrix1 is None or camera_matrix2 is None:
            raise InvalidInputError("essential-matrix verification needs both camera matrices")
        n1 = cv2.undistortPoints(uv1_px.reshape(-1, 1, 2), camera_matrix1, None).reshape(-1, 2)
        n2 = cv2.undistortPoints(uv2_px.reshape(-1, 1, 2), camera_matrix2, None).reshape(-1, 2)
        f = 0.5 * (camera_matrix1[0, 0] + camera_matrix2[0, 0])
        e, mask = cv2.findEssentialMat(n1, n2, np.eye(3), cv2.RANSAC, confidence, threshold_px / f)
        if e is None or e.shape != (3, 3):
            return np.zeros(m, bool), np.full((3, 3), np.nan)
        return mask.reshape(-1).astype(bool), np.asarray(e, dtype=float)
    flag = cv2.FM_LMEDS if method is Verification.FUNDAMENTAL_LMEDS else cv2.FM_RANSAC
    f_mat, mask = cv2.findFundamentalMat(uv1_px, uv2_px, flag, threshold_px, confidence)
    if f_mat is None or f_mat.shape != (3, 3) or mask is None:
        return np.zeros(m, bool), np.full((3, 3), np.nan)
    inl = mask.reshape(-1).astype(bool)
    if method is Verification.FUNDAMENTAL_LMEDS:
        # LMedS keeps no threshold: apply one on the Sampson distance.
        x1 = np.column_stack([uv1_px, np.ones(m)])
        x2 = np.column_stack([uv2_px, np.ones(m)])
        fx1 = x1 @ f_mat.T
        ftx2 = x2 @ f_mat
        num = np.einsum("ij,ij->i", x2, fx1) ** 2
        den = fx1[:, 0] ** 2 + fx1[:, 1] ** 2 + ftx2[:, 0] ** 2 + ftx2[:, 1] ** 2
        inl = num / np.maximum(den, 1e-300) < threshold_px**2
    return inl, np.asarray(f_mat, dtype=float)


def refine_subpixel(
    gray1: NDArray[np.uint8],
    gray2: NDArray[np.uint8],
    uv1_px: F64,
    uv2_px: F64,
    half_window_px: int = 7,
    max_shift_px: float = 1.5,
    max_error: float = 20.0,
) -> tuple[F64, NDArray[np.bool_]]:
    """Refine ``uv2_px (M, 2)`` to sub-pixel precision by least-squares (Lucas–Kanade) matching of
    a ``(2w+1)²`` window around ``uv1_px``, started at ``uv2_px`` (OpenCV ``calcOpticalFlowPyrLK``,
    one pyramid level). Returns the refined points and a mask of refinements accepted (converged,
    moved ≤ ``max_shift_px``, mean absolute grey residual ≤ ``max_error``). Images of different
    sizes (two crops of a stereo pair) are padded on the right and bottom to a common size,
    which OpenCV ≥ 5 requires of ``calcOpticalFlowPyrLK`` (before: an assertion in
    lkpyramid.cpp on every real pair); a window that reaches the padding is not accepted."""
    if len(uv1_px) == 0:
        return uv2_px.copy(), np.zeros(0, bool)
    shape1, shape2 = gray1.shape[:2], gray2.shape[:2]
    if shape1 != shape2:
        common = (max(shape1[0], shape2[0]), max(shape1[1], shape2[1]))

        def pad(g: NDArray[np.uint8]) -> NDArray[np.uint8]:
            extra = [(0, common[0] - g.shape[0]), (0, common[1] - g.shape[1])]
            return np.pad(g, extra + [(0, 0)] * (g.ndim - 2), mode="edge")

        gray1, gray2 = pad(gray1), pad(gray2)
    p1 = np.ascontiguousarray(uv1_px, dtype=np.float32).reshape(-1, 1, 2)
    p2 = np.ascontiguousarray(uv2_px, dtype=np.float32).reshape(-1, 1, 2)
    win = (2 * half_window_px + 1, 2 * half_window_px + 1)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
    out, status, err = cv2.calcOpticalFlowPyrLK(
        gray1,
        gray2,
        p1,
        p2.copy(),
        winSize=win,
        maxLevel=0,
        criteria=crit,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    refined: F64 = np.asarray(out, dtype=float).reshape(-1, 2)
    ok = (status.reshape(-1) == 1) & (err.reshape(-1) <= max_error)
    ok &= np.linalg.norm(refined - uv2_px, axis=1) <= max_shift_px

    def inside(uv: F64, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        # the window clear of the padding: the right and bottom beyond the image's own extent
        # (the top and left edges are treated as for two images of one size: by OpenCV)
        h, w = shape[0], shape[1]
        return (uv[:, 0] <= w - 1 - half_window_px) & (uv[:, 1] <= h - 1 - half_window_px)

    if shape1 != shape2:
        ok &= inside(np.asarray(uv1_px, float), shape1) & inside(refined, shape2)
    # OpenCV's LK uses pixel-centre coordinates like ours; no offset.
    return np.where(ok[:, None], refined, uv2_px), ok

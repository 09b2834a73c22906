"""Tie points between satellite image crops: stretch, SIFT, ratio test, affine-epipolar RANSAC.

Reuses the frame-camera building blocks of :mod:`blockgraph.features` (SIFT detection, FLANN
ratio + mutual matching, union-find tracks) and adds what satellite pairs need:

* **12-bit input**: Pléiades/SPOT crops are uint16 (0..4095) or float; :func:`stretch_to_uint8`
  maps them to 8 bits by a robust percentile stretch (default 0.5 %–99.5 %) before SIFT.
* **Verification by the affine fundamental matrix** (Hartley & Zisserman, alg. 14.1). Over a
  crop, a pushbroom sensor is very close to an affine camera, and a pair of affine cameras has an
  epipolar constraint that is *linear* in the four coordinates::

      n · (col_b, row_b, col_a, row_a) + e = 0          |n| = 1

  so the residual ``n · x + e`` is the exact geometric (Gold Standard) distance of a match from
  the model in px, whatever the relief (parallax runs along the epipolar lines and is not
  penalised). RANSAC on 4-point samples (numpy, seeded), then total-least-squares refits on the
  inliers. A general fundamental matrix (7 dof, OpenCV) is offered as an alternative; a global
  homography/affinity is not, because relief moves points by tens of px off any 2-D transform
  (Mont Ventoux: ±130 px per 200 m of height).
* optional NCC sub-pixel refinement of the second point (:func:`blockgraph.features.matching.refine_subpixel`).

Pixel convention: OpenCV keypoint coordinates put the centre of the top-left pixel at (0, 0),
which is blockgraph's internal convention (0-based, pixel centre, (col, row)); returned
coordinates are those of the arrays passed in (crop pixels). Map crop pixels to full-scene
pixels with :meth:`blockgraph.io.image.ImageCrop.full_from_crop` when the RPC is that of the
full scene.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.features.matching import match_descriptors, refine_subpixel
from blockgraph.features.sift import Features, detect_sift
from blockgraph.features.tracks import Tracks, build_tracks

logger = logging.getLogger(__name__)

__all__ = [
    "SatelliteVerification",
    "SatelliteMatchOptions",
    "stretch_to_uint8",
    "detect_satellite_features",
    "affine_epipolar_ransac",
    "match_image_pair",
    "match_image_set",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]


class SatelliteVerification(Enum):
    """Geometric model used to reject wrong matches."""

    AFFINE_EPIPOLAR = "affine-epipolar"  #: affine fundamental matrix, 4 dof (default)
    FUNDAMENTAL = "fundamental"  #: general fundamental matrix, 7 dof (OpenCV RANSAC)


@dataclass(frozen=True)
class SatelliteMatchOptions:
    """Options of :func:`match_image_pair`.

    * ``max_keypoints``: SIFT keypoints kept per image (strongest first);
    * ``ratio``: Lowe's ratio; ``mutual``: keep only mutual nearest neighbours;
    * ``threshold_px``: inlier distance to the epipolar model (px, geometric distance in the
      4-D match space for :attr:`SatelliteVerification.AFFINE_EPIPOLAR`);
    * ``ransac_iterations``, ``seed``: RANSAC samples and its random generator seed;
    * ``stretch_percent``: low/high percentiles of the 8-bit stretch;
    * ``refine``: NCC sub-pixel refinement of the second image's point (``half_window_px``).
    """

    max_keypoints: int = 4000
    ratio: float = 0.8
    mutual: bool = True
    verification: SatelliteVerification = SatelliteVerification.AFFINE_EPIPOLAR
    threshold_px: float = 1.0
    ransac_iterations: int = 2000
    seed: int = 0
    stretch_percent: tuple[float, float] = (0.5, 99.5)
    refine: bool = False
    half_window_px: int = 7
    min_matches: int = 8

    def __post_init__(self) -> None:
        if self.max_keypoints < 8:
            raise InvalidInputError(f"max_keypoints must be >= 8, got {self.max_keypoints}")
        if not 0.0 < self.ratio < 1.0:
            raise InvalidInputError(f"ratio must be in (0, 1), got {self.ratio}")
        if not self.threshold_px > 0:
            raise InvalidInputError(f"threshold_px must be positive, got {self.threshold_px}")
        if self.ransac_iterations < 1:
            raise InvalidInputError(f"ransac_iterations must be >= 1, got {self.ransac_iterations}")
        lo, hi = self.stretch_percent
        if not 0.0 <= lo < hi <= 100.0:
            raise InvalidInputError(
                f"stretch_percent must satisfy 0 <= low < high <= 100, got {self.stretch_percent}"
            )
        if not isinstance(self.verification, SatelliteVerification):
            raise InvalidInputError(
                f"verification must be a SatelliteVerification, got {self.verification!r}"
            )


def stretch_to_uint8(
    image: ArrayLike, percent: tuple[float, float] = (0.5, 99.5)
) -> NDArray[np.uint8]:
    """Linear stretch of a 2-D image between two percentiles of its finite values to 0..255.

    Non-finite pixels become 0. A constant image raises :class:`InvalidInputError`.
    """
    a = np.asarray(image, dtype=np.float64)
    if a.ndim != 2:
        raise InvalidInputError(f"expected a 2-D image, got shape {a.shape}")
    finite = np.isfinite(a)
    if not finite.any():
        raise InvalidInputError("image has no finite pixel")
    lo, hi = np.percentile(a[finite], percent)
    if not hi > lo:
        raise InvalidInputError(
            f"image is constant between the {percent[0]} and {percent[1]} percentiles ({lo}): nothing to match"
        )
    out = np.clip((np.where(finite, a, lo) - lo) * (255.0 / (hi - lo)), 0.0, 255.0)
    return np.rint(out).astype(np.uint8)


def detect_satellite_features(
    image: ArrayLike, options: SatelliteMatchOptions | None = None, name: str = ""
) -> tuple[Features, NDArray[np.uint8]]:
    """SIFT features of a (12-bit or float) satellite crop and the 8-bit image they came from."""
    opts = options or SatelliteMatchOptions()
    gray = stretch_to_uint8(image, opts.stretch_percent)
    # No down-scaling: satellite crops are small and their full resolution is the point.
    feats = detect_sift(
        gray, name=name, max_features=opts.max_keypoints, max_size_px=max(gray.shape)
    )
    return feats, gray


def affine_epipolar_ransac(
    uv_a: ArrayLike,
    uv_b: ArrayLike,
    threshold_px: float = 1.0,
    iterations: int = 2000,
    seed: int = 0,
) -> tuple[B, F64]:
    """RANSAC for the affine epipolar constraint ``n · (col_b, row_b, col_a, row_a) + e = 0``.

    ``uv_a, uv_b (M, 2)``. Returns the inlier mask ``(M,)`` and ``(n0, n1, n2, n3, e)`` with
    ``|n| = 1`` in the coordinates given (px), so ``|n · x + e|`` is each match's distance from
    the model. The affine fundamental matrix is ``[[0, 0, n0], [0, 0, n1], [n2, n3, e]]``
    (``x_b^T F x_a = 0``). Fewer than 5 matches: no inliers, NaN model.
    """
    a = np.asarray(uv_a, dtype=float)
    b = np.asarray(uv_b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise InvalidInputError(f"uv_a and uv_b must both be (M, 2), got {a.shape} and {b.shape}")
    m = a.shape[0]
    if m < 5:
        return np.zeros(m, dtype=bool), np.full(5, np.nan)
    x = np.column_stack([b, a])
    mean = x.mean(axis=0)
    xc = x - mean  # centred px: distances stay in px, conditioning is good
    rng = np.random.default_rng(seed)
    # Batched minimal fits: the hyperplane through 4 points is the null vector of [x, 1] (4×5).
    # (samples with a repeated index are degenerate and simply score low)
    samples = rng.integers(0, m, (iterations, 4))
    sx = xc[samples]  # (S, 4, 4)
    mat = np.concatenate([sx, np.ones((iterations, 4, 1))], axis=2)  # (S, 4, 5)
    _, _, vt = np.linalg.svd(mat)
    h = vt[:, -1, :]  # (S, 5)
    norm = np.linalg.norm(h[:, :4], axis=1)
    good = norm > 1e-12
    h = h[good] / norm[good, None]
    if h.size == 0:
        return np.zeros(m, dtype=bool), np.full(5, np.nan)
    counts = np.concatenate(
        [
            (np.abs(xc @ hs[:, :4].T + hs[:, 4]) < threshold_px).sum(axis=0)
            for hs in np.array_split(h, max(1, len(h) // 256))
        ]
    )
    best = h[int(np.argmax(counts))]
    inl = np.abs(xc @ best[:4] + best[4]) < threshold_px
    # Total-least-squares refits on the inliers (Gold Standard for the affine F), to a fixed point.
    for _ in range(10):
        if inl.sum() < 5:
            break
        c = xc[inl].mean(axis=0)
        _, _, v = np.linalg.svd(xc[inl] - c, full_matrices=False)
        n = v[-1]
        best = np.concatenate([n, [-float(n @ c)]])
        new = np.abs(xc @ best[:4] + best[4]) < threshold_px
        if np.array_equal(new, inl):
            break
        inl = new
    # Back to uncentred coordinates: n · (x - mean) + e' = n · x + (e' - n · mean).
    model = np.concatenate([best[:4], [best[4] - float(best[:4] @ mean)]])
    return inl, model


def _verify(uv_a: F64, uv_b: F64, opts: SatelliteMatchOptions) -> B:
    if len(uv_a) < opts.min_matches:
        return np.zeros(len(uv_a), dtype=bool)
    if opts.verification is SatelliteVerification.AFFINE_EPIPOLAR:
        inl, _ = affine_epipolar_ransac(
            uv_a, uv_b, opts.threshold_px, opts.ransac_iterations, opts.seed
        )
        return inl
    cv2.setRNGSeed(opts.seed)
    f_mat, mask = cv2.findFundamentalMat(uv_a, uv_b, cv2.FM_RANSAC, opts.threshold_px, 0.9999)
    if f_mat is None or mask is None or f_mat.shape != (3, 3):
        return np.zeros(len(uv_a), dtype=bool)
    return mask.reshape(-1).astype(bool)


def _match_features(
    fa: Features,
    fb: Features,
    ga: NDArray[np.uint8],
    gb: NDArray[np.uint8],
    opts: SatelliteMatchOptions,
) -> tuple[I64, F64]:
    """Verified keypoint index pairs ``(M, 2)`` and the (refined) second points ``(M, 2)``."""
    cv2.setRNGSeed(opts.seed)  # FLANN's randomised KD-trees draw from OpenCV's global RNG
    idx = match_descriptors(fa, fb, ratio=opts.ratio, mutual=opts.mutual)
    uv_a, uv_b = fa.uv_px[idx[:, 0]], fb.uv_px[idx[:, 1]]
    if opts.refine and len(idx):
        uv_b_ref, ok = refine_subpixel(ga, gb, uv_a, uv_b, half_window_px=opts.half_window_px)
        idx, uv_a, uv_b = idx[ok], uv_a[ok], uv_b_ref[ok]
    inl = _verify(uv_a, uv_b, opts)
    logger.info(
        "%s-%s: %d/%d keypoints, %d ratio/mutual matches, %d verified",
        fa.name, fb.name, len(fa), len(fb), len(idx), int(inl.sum()),
    )  # fmt: skip
    return idx[inl], uv_b[inl]


def match_image_pair(
    img_a: ArrayLike, img_b: ArrayLike, options: SatelliteMatchOptions | None = None
) -> tuple[F64, F64]:
    """Verified tie points between two satellite crops.

    ``img_a, img_b``: 2-D arrays (uint16 12-bit, float, or uint8). Returns ``uv_a (M, 2)`` and
    ``uv_b (M, 2)``: (col, row) in each array's pixels, internal convention (0-based, the centre
    of the top-left pixel at (0, 0) — OpenCV's keypoint convention, so no offset is applied).
    """
    opts = options or SatelliteMatchOptions()
    fa, ga = detect_satellite_features(img_a, opts, "a")
    fb, gb = detect_satellite_features(img_b, opts, "b")
    idx, uv_b = _match_features(fa, fb, ga, gb, opts)
    return fa.uv_px[idx[:, 0]].copy(), uv_b.copy()


def match_image_set(
    images: Sequence[ArrayLike],
    options: SatelliteMatchOptions | None = None,
    pairs: Sequence[tuple[int, int]] | None = None,
    min_track_length: int = 2,
) -> Tracks:
    """Multi-image tracks over all pairs (or ``pairs``) of ``images``, in each array's pixels.

    Features are detected once per image; every pair is matched and verified as in
    :func:`match_image_pair`; :func:`blockgraph.features.tracks.build_tracks` joins the matches
    and drops tracks with two keypoints in one image. With ``refine`` the refined second point
    of a pair is not carried into tracks (a keypoint has one position per image), so tracks use
    the keypoint positions.
    """
    opts = options or SatelliteMatchOptions()
    n = len(images)
    if n < 2:
        raise InvalidInputError(f"match_image_set needs at least two images, got {n}")
    det = [detect_satellite_features(im, opts, str(i)) for i, im in enumerate(images)]
    if pairs is None:
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    matches = []
    for i, j in pairs:
        if not (0 <= i < n and 0 <= j < n and i != j):
            raise InvalidInputError(f"pair ({i}, {j}) is not a pair of distinct images 0..{n - 1}")
        idx, _ = _match_features(det[i][0], det[j][0], det[i][1], det[j][1], opts)
        matches.append((i, j, idx))
    return build_tracks(
        [len(f) for f, _ in det], matches, [f.uv_px for f, _ in det], min_length=min_track_length
    )

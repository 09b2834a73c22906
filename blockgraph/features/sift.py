"""SIFT keypoints and descriptors (OpenCV), in the internal pixel convention.

OpenCV keypoint coordinates put the first pixel centre at (0, 0) — the internal convention — so
no offset is applied; only the optional down-scaling for speed is undone
(``uv = (uv_small + 0.5) · s − 0.5``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import cv2
import numpy as np
from cv2.utils import logging as cv_logging
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, InvalidInputError

__all__ = ["Features", "read_gray", "detect_sift", "opencv_errors_only"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Features:
    """Keypoints of one image: ``uv_px (N, 2)`` (internal convention, full resolution),
    ``scale_px (N,)`` (SIFT size), ``descriptors (N, 128)`` float32 (RootSIFT-normalised)."""

    name: str
    width_px: int
    height_px: int
    uv_px: F64
    scale_px: F64
    descriptors: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.uv_px)


@contextmanager
def opencv_errors_only() -> Iterator[None]:
    """OpenCV's C++ log at ERROR level for the body (restored after): its decoders' warnings,
    e.g. libtiff's ``TIFF_Warning ... Unknown field with tag 42112`` once per DJI TIFF, are
    not the user's business."""
    old = cv_logging.getLogLevel()
    cv_logging.setLogLevel(min(old, cv_logging.LOG_LEVEL_ERROR))
    try:
        yield
    finally:
        cv_logging.setLogLevel(old)


def read_gray(path: str | Path) -> NDArray[np.uint8]:
    """The image as 8-bit grey, as displayed (OpenCV applies EXIF Orientation, as
    :func:`blockgraph.io.exif.read_exif` does for the size); raises :class:`FileFormatError` if
    OpenCV cannot read it. OpenCV's decoder warnings are kept off the console
    (:func:`opencv_errors_only`)."""
    with opencv_errors_only():
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise FileFormatError("OpenCV cannot read this image", path=path)
    # IMREAD_GRAYSCALE (without IMREAD_ANYDEPTH) always decodes to 8-bit
    return cast(NDArray[np.uint8], img)


#: the offset (px) of OpenCV SIFT's keypoints from their blob centres with its default, not
#: precise, upscaling of the first octave (see :func:`detect_sift`)
SIFT_UPSCALE_OFFSET_PX = 0.25


def detect_sift(
    gray: NDArray[np.uint8],
    name: str = "",
    max_features: int = 8000,
    max_size_px: int = 2400,
    root_sift: bool = True,
) -> Features:
    """SIFT on ``gray`` (down-scaled so that its larger side is ≤ ``max_size_px``)."""
    if gray.ndim != 2:
        raise InvalidInputError(f"detect_sift expects a 2-D grey image, got shape {gray.shape}")
    h, w = gray.shape
    s = max(1.0, max(h, w) / float(max_size_px))
    small = (
        cv2.resize(gray, (round(w / s), round(h / s)), interpolation=cv2.INTER_AREA)
        if s > 1
        else gray
    )
    # opencv-python's stub omits the SIFT_create alias that cv2 exports at runtime
    sift = cv2.SIFT_create(nfeatures=max_features)  # type: ignore[attr-defined]
    kps, desc = sift.detectAndCompute(small, None)
    if desc is None or not kps:
        return Features(name, w, h, np.zeros((0, 2)), np.zeros(0), np.zeros((0, 128), np.float32))
    # OpenCV's SIFT doubles the image for its first octave mapping pixel x to 2x + 0.5 and halves
    # the keypoints at the end: every keypoint sits SIFT_UPSCALE_OFFSET_PX right and down of its
    # blob (measured on Gaussian blobs: +0.2497, +0.2493 px in octave 0, as in the others), a
    # bias that hand-measured GCP marks do not share. Removed here; enable_precise_upscale=True
    # would avoid it but detects other keypoints (the real UAV blocks' tests lost registrations)
    pt = np.array([k.pt for k in kps], float) - SIFT_UPSCALE_OFFSET_PX
    uv = (pt + 0.5) * s - 0.5
    size = np.array([k.size for k in kps], float) * s
    d = desc.astype(np.float32)
    if root_sift:  # Arandjelović & Zisserman: L1-normalise, square root (Hellinger kernel)
        d /= np.maximum(d.sum(axis=1, keepdims=True), 1e-12)
        d = np.sqrt(d)
    return Features(name, w, h, uv, size, d)

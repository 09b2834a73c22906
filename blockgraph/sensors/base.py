"""The one protocol every sensor model (RPC, pushbroom, frame camera) implements.

Image coordinates are always in the internal convention: ``(col, row)``, 0-based, pixel centre
(see :mod:`blockgraph.frames.pixel`). Ground coordinates are geodetic ``(lon_deg, lat_deg, h_m)``
on the model's ellipsoid (WGS84 unless the model says otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]

__all__ = ["SensorModel", "ImageExtent", "as_float_arrays"]


@dataclass(frozen=True)
class ImageExtent:
    """The image domain in internal pixel coordinates and the model's height range."""

    col_min: float
    col_max: float
    row_min: float
    row_max: float
    h_min_m: float
    h_max_m: float

    def __post_init__(self) -> None:
        vals = [self.col_min, self.col_max, self.row_min, self.row_max, self.h_min_m, self.h_max_m]
        if not np.isfinite(vals).all():
            raise InvalidInputError(f"ImageExtent values must be finite, got {vals}")
        if (
            self.col_max <= self.col_min
            or self.row_max <= self.row_min
            or self.h_max_m < self.h_min_m
        ):
            raise InvalidInputError(f"ImageExtent is empty: {self}")

    @property
    def width_px(self) -> float:
        return self.col_max - self.col_min

    @property
    def height_px(self) -> float:
        return self.row_max - self.row_min


@runtime_checkable
class SensorModel(Protocol):
    """Ground ↔ image mapping of one image."""

    @property
    def name(self) -> str:
        """The image's name (read-only: models are frozen dataclasses)."""
        ...

    def image_from_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64]:
        """Project N ground points; returns ``(col, row)`` arrays (NaN where the model is invalid)."""
        ...

    def ground_from_image(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike) -> tuple[F64, F64]:
        """Localise N image points at ellipsoidal heights; returns ``(lon_deg, lat_deg)``."""
        ...

    def extent(self) -> ImageExtent:
        """Image domain and height range over which the model is meant to be used."""
        ...


def as_float_arrays(*arrays: ArrayLike) -> tuple[F64, ...]:
    """Broadcast inputs to common 1-D float arrays (scalars become length-1)."""
    out = np.broadcast_arrays(*[np.atleast_1d(np.asarray(a, dtype=float)) for a in arrays])
    if out[0].ndim != 1:
        raise InvalidInputError(f"expected 1-D coordinate arrays, got shape {out[0].shape}")
    return tuple(np.ascontiguousarray(a) for a in out)

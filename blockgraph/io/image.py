"""Sensor-geometry image crops (GeoTIFF) as arrays, with their pixel offset into the full scene.

Test crops of satellite scenes (CNES shareloc, s2p) are cut from a full scene whose RPC maps
*full-scene* pixels (shareloc) or were given an RPC of the crop itself (s2p). shareloc stores
where a crop lies in its scene in the GeoTIFF "geotransform", which here is not a map transform
but a pixel transform in GDAL's corner convention::

    X_corner = c0 + a · x_corner          Y_corner = r0 + e · y_corner

(``x_corner = 0`` is the left edge of the crop's first pixel; a downsampled crop has ``a, e > 1``).
In blockgraph's internal convention (0-based pixel centre, ``corner = centre + 0.5`` on both
sides) this becomes, for a crop pixel centre ``(col, row)``::

    col_full = c0 + a · (col + 0.5) - 0.5          row_full = r0 + e · (row + 0.5) - 0.5

A file without a geotransform (GDAL's identity) gives the identity: crop pixels are the RPC's
pixels (the s2p case). Map-projected images (a CRS, or rotation terms) are not sensor crops and
raise :class:`~blockgraph.errors.UnsupportedFormatError`.

rasterio is imported lazily (the ``[raster]`` extra), as for RPCs in GeoTIFF tags.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import FileFormatError, InvalidInputError, UnsupportedFormatError
from blockgraph.io.rpc.geotiff import import_rasterio

logger = logging.getLogger(__name__)

__all__ = ["ImageCrop", "read_image_crop"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ImageCrop:
    """One band of an image crop and where its pixels lie in the full scene.

    ``pixels (H, W)``: the raster as read (dtype of the file, e.g. uint16 12-bit DN or float32);
    ``col_origin_px, row_origin_px, col_step_px, row_step_px``: the geotransform terms
    ``c0, r0, a, e`` of the module docstring (identity: 0, 0, 1, 1).
    """

    path: Path
    pixels: NDArray
    col_origin_px: float
    row_origin_px: float
    col_step_px: float
    row_step_px: float

    def __post_init__(self) -> None:
        if self.pixels.ndim != 2:
            raise InvalidInputError(
                f"ImageCrop {self.path}: expected a 2-D band, got shape {self.pixels.shape}"
            )
        vals = (self.col_origin_px, self.row_origin_px, self.col_step_px, self.row_step_px)
        if not np.all(np.isfinite(vals)) or self.col_step_px <= 0 or self.row_step_px <= 0:
            raise InvalidInputError(
                f"ImageCrop {self.path}: pixel transform must be finite with positive steps, got "
                f"origin ({self.col_origin_px}, {self.row_origin_px}), step ({self.col_step_px}, {self.row_step_px})"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the crop."""
        return (int(self.pixels.shape[0]), int(self.pixels.shape[1]))

    @property
    def is_identity(self) -> bool:
        """True when crop pixels are full-scene pixels (no offset, no resampling)."""
        return (self.col_origin_px, self.row_origin_px, self.col_step_px, self.row_step_px) == (
            0.0,
            0.0,
            1.0,
            1.0,
        )

    def full_from_crop(self, uv_px: ArrayLike) -> F64:
        """Full-scene pixel coordinates ``(N, 2)`` (col, row) of crop coordinates ``uv_px (N, 2)``.

        Both in the internal convention (0-based pixel centre).
        """
        uv = _as_uv(uv_px, self.path)
        out = np.empty_like(uv)
        out[:, 0] = self.col_origin_px + self.col_step_px * (uv[:, 0] + 0.5) - 0.5
        out[:, 1] = self.row_origin_px + self.row_step_px * (uv[:, 1] + 0.5) - 0.5
        return out

    def crop_from_full(self, uv_full_px: ArrayLike) -> F64:
        """Inverse of :meth:`full_from_crop`."""
        uv = _as_uv(uv_full_px, self.path)
        out = np.empty_like(uv)
        out[:, 0] = (uv[:, 0] + 0.5 - self.col_origin_px) / self.col_step_px - 0.5
        out[:, 1] = (uv[:, 1] + 0.5 - self.row_origin_px) / self.row_step_px - 0.5
        return out


def _as_uv(uv_px: ArrayLike, path: Path) -> F64:
    uv = np.asarray(uv_px, dtype=float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise InvalidInputError(f"ImageCrop {path}: expected uv_px of shape (N, 2), got {uv.shape}")
    return uv


def read_image_crop(path: str | Path, band: int = 1) -> ImageCrop:
    """Read band ``band`` (1-based, as GDAL) of a sensor-geometry GeoTIFF crop.

    Raises :class:`FileFormatError` when the file cannot be opened or lacks the band, and
    :class:`UnsupportedFormatError` for a map-projected image or without rasterio.
    """
    path = Path(path)
    if not path.is_file():
        raise FileFormatError("no such image file", path=path)
    rasterio = import_rasterio(path, "image crops")
    try:
        with warnings.catch_warnings():
            # sensor-geometry crops have no (map) georeferencing: expected here
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                if not 1 <= band <= src.count:
                    raise FileFormatError(
                        f"band {band} requested, the file has {src.count} band(s) (1-based)",
                        path=path,
                        field="band",
                    )
                crs = src.crs
                t = src.transform
                pixels = src.read(band)
    except rasterio.errors.RasterioError as exc:
        raise FileFormatError(f"cannot open as a raster: {exc}", path=path) from None
    if crs is not None:
        raise UnsupportedFormatError(
            f"map-projected image (CRS {crs}); expected a sensor-geometry crop whose geotransform "
            "is a pixel offset into the full scene",
            path=path,
            field="crs",
        )
    if t.b != 0.0 or t.d != 0.0:
        raise UnsupportedFormatError(
            f"geotransform with rotation terms ({t.b}, {t.d}); a crop's pixel transform is axis-aligned",
            path=path,
            field="geotransform",
        )
    if t.a <= 0.0 or t.e <= 0.0:
        raise UnsupportedFormatError(
            f"geotransform steps ({t.a}, {t.e}) must be positive for a pixel offset into the full scene",
            path=path,
            field="geotransform",
        )
    crop = ImageCrop(path, pixels, float(t.c), float(t.f), float(t.a), float(t.e))
    logger.debug(
        "%s: %s %s crop, full = (%g, %g) + (%g, %g)·(crop + 0.5) - 0.5",
        path, pixels.shape, pixels.dtype, t.c, t.f, t.a, t.e,
    )  # fmt: skip
    return crop

"""EXIF of camera images: GPS position and focal length, read with Pillow.

Pillow (already required by matplotlib, well kept, no native EXIF dependency) reads the
``GPSInfo`` IFD and the ``Exif`` IFD; this module turns them into typed values:

* GPS: ``lon_deg, lat_deg`` (signed from the N/S, E/W refs) and ``alt_m`` (GPSAltitude, negated
  when GPSAltitudeRef = 1). EXIF altitude is usually above mean sea level — the caller decides
  (``--gps-crs``); NaN when the image has no GPS.
* focal length in pixels: from ``FocalLengthIn35mmFilm`` (``f35 / 36 mm · max(w, h)``), else from
  ``FocalLength`` and ``FocalPlaneXResolution``; NaN when neither is present.
* size: of the photo **as displayed** — EXIF ``Orientation`` applied, width and height swapped
  for a camera held sideways (5–8) — the pixel grid OpenCV's ``imread`` decodes (features, the
  orientation prior) and the one OpenSfM / ODM mark GCPs in; ``orientation`` keeps the tag. A
  tag outside 1..8 (0, "undefined", is written by some cameras and tools) or unreadable is taken
  as 1 with a logged warning naming the file: OpenCV decodes such a photo as stored.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

from blockgraph.errors import FileFormatError

__all__ = ["ImageExif", "read_exif"]

_GPS_IFD = 0x8825
_EXIF_IFD = 0x8769
_ORIENTATION = 0x0112

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ImageExif:
    """EXIF values of one image (NaN where absent)."""

    name: str
    width_px: int
    height_px: int
    lon_deg: float
    lat_deg: float
    alt_m: float
    focal_mm: float
    focal_35mm: float
    focal_px: float
    orientation: int = 1  # EXIF Orientation (1: as stored; 5-8: a camera held sideways)

    @property
    def has_gps(self) -> bool:
        return (
            math.isfinite(self.lon_deg)
            and math.isfinite(self.lat_deg)
            and math.isfinite(self.alt_m)
        )


_warned: dict[str, set[str]] = {}  # folder -> its photos warned about
_WARN_FILES = 3


def _warn_orientation(p: Path, value: object) -> None:
    """Warn (once per file: its EXIF is read more than once) that ``p``'s Orientation tag is
    not 1..8 and is taken as 1: the first ``_WARN_FILES`` photos of a folder by name, then once,
    at the next one, that more follow (a survey whose camera writes 0 gave one line per photo).
    Counted per folder: another folder (another run in the same process) is warned about anew."""
    r = p.resolve()
    seen = _warned.setdefault(str(r.parent), set())
    if r.name in seen:
        return
    seen.add(r.name)
    n = len(seen)
    if n <= _WARN_FILES:
        log.warning(
            "%s: EXIF Orientation %r is not 1..8 (undefined or unreadable): taken as 1, the photo "
            "as stored (as OpenCV decodes it)",
            p,
            value,
        )
    elif n == _WARN_FILES + 1:
        log.warning("%s: more photos of %s have an EXIF Orientation outside 1..8 (taken as 1); not named further", p, r.parent)  # fmt: skip
    else:
        log.debug("%s: EXIF Orientation %r taken as 1", p, value)


def _dms(v) -> float:
    d, m, s = (float(x) for x in v)
    return d + m / 60.0 + s / 3600.0


def read_exif(path: str | Path) -> ImageExif:
    """Read size (as displayed), GPS and focal length of ``path`` (JPEG/TIFF)."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    try:
        with Image.open(p) as im:
            w, h = im.size
            exif = im.getexif()
    except (OSError, UnidentifiedImageError) as exc:
        raise FileFormatError(f"cannot read image EXIF: {exc}", path=p) from None
    try:
        orientation = int(exif.get(_ORIENTATION, 1))
    except (TypeError, ValueError):
        orientation = 0
    if not 1 <= orientation <= 8:
        # 0 ("undefined") is written by some cameras and tools; OpenCV decodes such a file (and
        # any value outside 1..8) as stored, so it is read as 1 (before: a FileFormatError)
        _warn_orientation(p, exif.get(_ORIENTATION))
        orientation = 1
    if orientation >= 5:  # transposed for display: OpenCV decodes it h x w
        w, h = h, w
    nan = float("nan")
    lon = lat = alt = nan
    gps = exif.get_ifd(_GPS_IFD)
    try:
        if 2 in gps and 4 in gps:
            lat = _dms(gps[2]) * (-1.0 if str(gps.get(1, "N")).upper().startswith("S") else 1.0)
            lon = _dms(gps[4]) * (-1.0 if str(gps.get(3, "E")).upper().startswith("W") else 1.0)
        if 6 in gps:
            ref = gps.get(5, 0)
            ref = ref[0] if isinstance(ref, bytes) and ref else ref
            alt = float(gps[6]) * (-1.0 if ref == 1 else 1.0)
    except (TypeError, ValueError, ZeroDivisionError) as exc:
        raise FileFormatError(f"malformed GPS EXIF: {exc}", path=p, field="GPSInfo") from None
    ex = exif.get_ifd(_EXIF_IFD)
    focal_mm = float(ex[0x920A]) if 0x920A in ex else nan
    f35 = float(ex[0xA405]) if ex.get(0xA405) else nan
    focal_px = nan
    if math.isfinite(f35) and f35 > 0:
        focal_px = f35 / 36.0 * max(w, h)
    elif math.isfinite(focal_mm) and 0xA20E in ex:
        unit = {2: 25.4, 3: 10.0, 4: 1.0}.get(int(ex.get(0xA210, 2)), 25.4)
        focal_px = focal_mm * float(ex[0xA20E]) / unit
    return ImageExif(p.name, int(w), int(h), lon, lat, alt, focal_mm, f35, focal_px, orientation)

"""The one internal pixel convention, and the offsets of vendor conventions to it.

Internal convention (used everywhere outside ``io/``): image coordinates are ``(col, row)``,
0-based, with integer values at pixel **centres** — the GDAL/rpcm RPC convention. The centre
of the top-left pixel is ``(0.0, 0.0)``; its top-left corner is ``(-0.5, -0.5)``.

Vendor conventions are converted in ``io/`` only. The readers apply their offsets themselves
(``io/rpc/xml_dimap.py`` and ``io/physical/dimap.py`` −1, ``io/colmap.py``
``COLMAP_PIXEL_OFFSET``, ``io/opensfm.py``); :class:`PixelConvention` and
:func:`offset_to_internal` name the offsets below for reference and are called by no reader:

=========================================  ==================================  ============
convention                                  first pixel centre                  to internal
=========================================  ==================================  ============
internal, GDAL RPC, rpcm, OSSIM .geom,      (0, 0)                              +0
OpenCV (``KeyPoint.pt``, optical flow)
DIMAP v1/v2 (Pleiades, SPOT 6/7)            (1, 1)                              −1
RPC/model
corner based (CNES localisation grids,      (0.5, 0.5)                          −0.5
read only by the tests; COLMAP text)
=========================================  ==================================  ============

See docs/conventions.md for every format.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["PixelConvention", "offset_to_internal"]


class PixelConvention(Enum):
    """Where the first pixel centre lies in a vendor's image coordinates."""

    CENTER_ZERO = "center-0"  #: internal: first pixel centre at 0 (GDAL, rpcm, OSSIM)
    CENTER_ONE = "center-1"  #: first pixel centre at 1 (DIMAP)
    CORNER_ZERO = "corner-0"  #: first pixel's top-left corner at 0, centre at 0.5 (CNES grids)


_OFFSETS = {
    PixelConvention.CENTER_ZERO: 0.0,
    PixelConvention.CENTER_ONE: -1.0,
    PixelConvention.CORNER_ZERO: -0.5,
}


def offset_to_internal(convention: PixelConvention) -> float:
    """The offset to *add* to a vendor coordinate to get the internal one (same for col and row)."""
    return _OFFSETS[convention]

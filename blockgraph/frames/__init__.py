"""Frames: geodesy (geodetic/ECEF/ENU), CRS handling (pyproj) and the pixel convention."""

from blockgraph.frames.geodesy import (
    WGS84,
    Ellipsoid,
    LocalFrame,
    ecef_from_geodetic,
    enu_rotation_from_ecef,
    geodetic_from_ecef,
    jacobian_ecef_from_geodetic,
    jacobian_geodetic_from_ecef,
)
from blockgraph.frames.pixel import PixelConvention, offset_to_internal

__all__ = [
    "WGS84",
    "Ellipsoid",
    "LocalFrame",
    "ecef_from_geodetic",
    "enu_rotation_from_ecef",
    "geodetic_from_ecef",
    "jacobian_ecef_from_geodetic",
    "jacobian_geodetic_from_ecef",
    "PixelConvention",
    "offset_to_internal",
]

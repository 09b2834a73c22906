"""Rigorous pushbroom (line-scanner) sensor model: numpy only, no files.

Pieces: :mod:`.time` (line times), :mod:`.ephemeris` (positions/velocities), :mod:`.attitude`
(quaternions or roll/pitch/yaw in the orbital frame), :mod:`.detector` (look directions),
:mod:`.correction` (adjustable offsets), :mod:`.model` (:class:`PushbroomModel`) and
:mod:`.synthetic` (models from orbit parameters). Conventions: docs/pushbroom.md.
"""

from blockgraph.sensors.pushbroom.attitude import (
    OrbitalAttitude,
    PolynomialQuaternionAttitude,
    QuaternionAttitude,
    orbital_frame_ecef,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_rpy,
)
from blockgraph.sensors.pushbroom.correction import PushbroomCorrection
from blockgraph.sensors.pushbroom.detector import (
    LinearArrayDetector,
    LookAnglePolynomialDetector,
    LookAngleTableDetector,
)
from blockgraph.sensors.pushbroom.ephemeris import Ephemeris, EphemerisInterpolation
from blockgraph.sensors.pushbroom.model import CameraPose, PushbroomModel, PushbroomProjection
from blockgraph.sensors.pushbroom.time import LinearLineTime, TabulatedLineTime

__all__ = [
    "CameraPose",
    "Ephemeris",
    "EphemerisInterpolation",
    "LinearArrayDetector",
    "LinearLineTime",
    "LookAnglePolynomialDetector",
    "LookAngleTableDetector",
    "OrbitalAttitude",
    "PolynomialQuaternionAttitude",
    "PushbroomCorrection",
    "PushbroomModel",
    "PushbroomProjection",
    "QuaternionAttitude",
    "TabulatedLineTime",
    "orbital_frame_ecef",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "rotation_from_rpy",
]

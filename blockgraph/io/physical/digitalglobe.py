"""DigitalGlobe / Maxar rigorous line-scan model from the IMD, EPH, ATT and GEO blocks of a DG XML.

Fields used (paths below ``<isd>``) and their meaning (the WorldView-1 samples match their own
RPB to ~0.01 px with these conventions):

* ``IMD/NUMROWS, NUMCOLUMNS`` — image size; DG Basic 1B pixels are 0-based pixel centres
  (the RPB's convention), i.e. the internal convention.
* ``IMD/IMAGE/FIRSTLINETIME``, ``AVGLINERATE`` (lines/s) and ``TLCTIME`` + ``TLCLISTList/TLCLIST``
  (pairs ``line, seconds after TLCTIME``): the line-time table; with two or more entries it is
  used (piecewise linear), otherwise ``t(row) = FIRSTLINETIME + row / AVGLINERATE``.
* ``EPH/STARTTIME``, ``TIMEINTERVAL``, ``EPHEMLISTList/EPHEMLIST``: ``index X Y Z VX VY VZ`` +
  6 covariances; ECEF m and m/s at ``STARTTIME + (index - 1) * TIMEINTERVAL``; cubic Hermite
  (the velocities are the ECEF derivatives here).
* ``ATT/STARTTIME``, ``TIMEINTERVAL``, ``ATTLISTList/ATTLIST``: ``index q1 q2 q3 q4`` + 10
  covariances; **scalar last** (q4); the rotation maps spacecraft-body vectors to ECEF. Slerp.
* ``GEO/PRINCIPAL_DISTANCE/PD`` (mm), ``GEO/DETECTOR_MOUNTING/BAND_P/DETECTOR_ARRAY``:
  ``DETORIGINX``, ``DETORIGINY``, ``DETPITCH`` (mm), ``DETROTANGLE`` (degrees, assumed; both
  samples have 0). Column ``c`` sits in the camera focal plane at
  ``(DETORIGINX + c p sin(rot), DETORIGINY - c p cos(rot))`` and looks along ``(x, y, PD)``.
* ``GEO/CAMERA_ATTITUDE/QCS1..QCS4`` — camera-to-body quaternion (scalar last),
  ``GEO/PERSPECTIVE_CENTER/CX, CY, CZ`` — lever arm in the body frame (m, assumed; zero here).
* ``GEO/OPTICAL_DISTORTION/POLYORDER`` — only "no distortion" (``-1``, or ``0`` with zero
  coefficients) is supported; anything else raises.

Mapping to blockgraph's camera frame (x along, y across with columns increasing, z boresight):
blockgraph = DG camera rotated 180° about z, so ``tan_along = -x/PD`` and ``tan_across = -y/PD``
(increasing with the column), and ``body_from_camera = R(QCS) @ diag(-1, -1, 1)``.
Times are seconds relative to FIRSTLINETIME (``epoch_utc``). Velocity aberration and atmospheric
refraction are not modelled (ASP disables them too when comparing with DG RPCs).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.frames.geodesy import WGS84
from blockgraph.io.physical._common import (
    UtcTime,
    XmlFile,
    build_or_raise,
    check_covers,
    check_increasing,
    check_smooth_ephemeris,
    check_unit_quaternions,
)
from blockgraph.sensors.pushbroom import (
    Ephemeris,
    EphemerisInterpolation,
    LinearLineTime,
    LookAnglePolynomialDetector,
    PushbroomModel,
    QuaternionAttitude,
    TabulatedLineTime,
    rotation_from_quaternion,
)

__all__ = ["is_dg_physical", "check_dg_blocks", "read_dg_physical"]

log = logging.getLogger(__name__)


_BLOCKS = ("IMD", "EPH", "ATT", "GEO")


def is_dg_physical(xml: XmlFile) -> bool:
    """True for a DG ``<isd>`` document with IMD, EPH, ATT and GEO blocks."""
    return xml.root.tag == "isd" and all(xml.has(b) for b in _BLOCKS)


def check_dg_blocks(xml: XmlFile) -> None:
    """For a DG ``<isd>`` document: raise naming the missing IMD/EPH/ATT/GEO blocks, if any.

    :class:`~blockgraph.errors.FileFormatError` (``field`` the first missing block) when the
    file has part of a rigorous model; :class:`~blockgraph.errors.UnsupportedFormatError` when it
    has none of EPH, ATT and GEO (an RPC-only delivery: read it with ``read_rpc``).
    """
    missing = [b for b in _BLOCKS if not xml.has(b)]
    if xml.root.tag != "isd" or not missing:
        return
    present = [c.tag for c in xml.root]
    what = (
        f"DigitalGlobe XML <isd> has no {', '.join(f'<{b}>' for b in missing)} block{'s' if len(missing) > 1 else ''} "
        f"(blocks present: {', '.join(present) or 'none'}); a rigorous model needs IMD (image size, line times), "
        "EPH (ephemeris), ATT (attitude) and GEO (camera)"
    )
    if all(b in missing for b in ("EPH", "ATT", "GEO")):
        raise UnsupportedFormatError(
            f"{what}: this looks like an RPC-only file (read it with read_rpc)",
            path=xml.path,
            field=missing[0],
        )
    raise FileFormatError(
        f"{what}: the file is truncated or incomplete", path=xml.path, field=missing[0]
    )


def _table(xml: XmlFile, field: str, width: int) -> np.ndarray:
    rows = xml.nodes(field, minimum=2)
    vals = []
    for k, r in enumerate(rows):
        try:
            v = [float(x) for x in (r.text or "").split()]
        except ValueError:
            raise FileFormatError(
                f"entry {k + 1}: expected numbers, got {(r.text or '')[:60]!r}",
                path=xml.path,
                field=field,
            ) from None
        if len(v) < width or not np.isfinite(v[:width]).all():
            raise FileFormatError(
                f"entry {k + 1}: expected at least {width} finite numbers, got {len(v)}",
                path=xml.path,
                field=field,
            )
        vals.append(v[:width])
    return np.array(vals)


def _sample_times(xml: XmlFile, block: str, index: np.ndarray, epoch: UtcTime) -> np.ndarray:
    """Times (s after ``epoch``) of 1-based sample indices of an EPH or ATT block."""
    start = xml.utc(f"{block}/STARTTIME")
    dt = xml.float(f"{block}/TIMEINTERVAL")
    if not dt > 0:
        raise FileFormatError(
            f"TIMEINTERVAL must be positive, got {dt}", path=xml.path, field=f"{block}/TIMEINTERVAL"
        )
    return start.seconds_since(epoch) + (index - 1.0) * dt


def read_dg_physical(
    path: str | Path, velocity_aberration: bool = True, atmospheric_refraction: bool = True
) -> PushbroomModel:
    """Read the rigorous model of a DigitalGlobe XML (IMD + EPH + ATT + GEO) into a :class:`PushbroomModel`."""
    xml = XmlFile(path)
    p = xml.path
    check_dg_blocks(xml)
    if not is_dg_physical(xml):
        raise UnsupportedFormatError(
            "not a DigitalGlobe XML with IMD, EPH, ATT and GEO blocks", path=p
        )
    n_rows = xml.int("IMD/NUMROWS")
    n_cols = xml.int("IMD/NUMCOLUMNS")
    if n_rows < 1 or n_cols < 1:
        raise FileFormatError(
            f"image size must be positive, got {n_cols} x {n_rows}", path=p, field="IMD/NUMROWS"
        )

    # Line times relative to FIRSTLINETIME.
    first = xml.utc("IMD/IMAGE/FIRSTLINETIME")
    rate = xml.float("IMD/IMAGE/AVGLINERATE")
    if not rate > 0:
        raise FileFormatError(
            f"AVGLINERATE must be positive, got {rate}", path=p, field="IMD/IMAGE/AVGLINERATE"
        )
    line_time: LinearLineTime | TabulatedLineTime = LinearLineTime(0.0, 1.0 / rate)
    tlc_field = "IMD/IMAGE/TLCLISTList/TLCLIST"
    if xml.has(tlc_field) and len(xml.nodes(tlc_field)) >= 2:
        tlc = _table(xml, tlc_field, 2)
        t_tlc = xml.utc("IMD/IMAGE/TLCTIME").seconds_since(first)
        check_increasing(tlc[:, 0], p, f"{tlc_field} (lines)")
        check_increasing(tlc[:, 1], p, f"{tlc_field} (times)")
        line_time = build_or_raise(
            p, tlc_field, lambda: TabulatedLineTime(tlc[:, 0], t_tlc + tlc[:, 1])
        )
        t_first = float(line_time.time_from_row(0.0))
        if abs(t_first) > 0.1 / rate:
            raise FileFormatError(
                f"the TLC table puts row 0 at {t_first:.9f} s from FIRSTLINETIME (more than 0.1 line)",
                path=p,
                field=tlc_field,
            )
    t_img = line_time.time_from_row(np.array([0.0, n_rows - 1.0]))  # row centres
    need = (float(t_img.min()), float(t_img.max()))

    # Ephemeris.
    eph = _table(xml, "EPH/EPHEMLISTList/EPHEMLIST", 7)
    eph_t = _sample_times(xml, "EPH", eph[:, 0], first)
    check_increasing(eph_t, p, "EPH/EPHEMLISTList/EPHEMLIST")
    check_smooth_ephemeris(eph_t, eph[:, 1:4], p, "EPH/EPHEMLISTList/EPHEMLIST")
    check_covers((eph_t[0], eph_t[-1]), need, p, "EPH/EPHEMLISTList/EPHEMLIST", "ephemeris")
    ephemeris = build_or_raise(
        p, "EPH", lambda: Ephemeris(eph_t, eph[:, 1:4], eph[:, 4:7], EphemerisInterpolation.HERMITE)
    )

    # Attitude: scalar last -> scalar first.
    att = _table(xml, "ATT/ATTLISTList/ATTLIST", 5)
    att_t = _sample_times(xml, "ATT", att[:, 0], first)
    q_wxyz = att[:, [4, 1, 2, 3]]
    check_increasing(att_t, p, "ATT/ATTLISTList/ATTLIST")
    check_unit_quaternions(q_wxyz, p, "ATT/ATTLISTList/ATTLIST")
    check_covers((att_t[0], att_t[-1]), need, p, "ATT/ATTLISTList/ATTLIST", "attitude")
    attitude = build_or_raise(p, "ATT", lambda: QuaternionAttitude(att_t, q_wxyz))

    # Camera geometry.
    pd_mm = xml.float("GEO/PRINCIPAL_DISTANCE/PD")
    arr = "GEO/DETECTOR_MOUNTING/BAND_P/DETECTOR_ARRAY"
    if not xml.has(arr):
        arr = "GEO/DETECTOR_MOUNTING//DETECTOR_ARRAY"
    ox, oy = xml.float(f"{arr}/DETORIGINX"), xml.float(f"{arr}/DETORIGINY")
    pitch = xml.float(f"{arr}/DETPITCH")
    rot = np.radians(xml.float(f"{arr}/DETROTANGLE")) if xml.has(f"{arr}/DETROTANGLE") else 0.0
    if not (pd_mm > 0 and pitch > 0):
        raise FileFormatError(
            f"PD and DETPITCH must be positive, got {pd_mm}, {pitch}", path=p, field="GEO"
        )
    order = (
        xml.int("GEO/OPTICAL_DISTORTION/POLYORDER")
        if xml.has("GEO/OPTICAL_DISTORTION/POLYORDER")
        else -1
    )
    if order >= 0:
        coeffs = [
            float(v)
            for tag in ("ALIST", "BLIST")
            for el in xml.root.findall(f"GEO/OPTICAL_DISTORTION/{tag}")
            for v in (el.text or "0").split()
        ]
        if order > 0 or any(c != 0.0 for c in coeffs):
            raise FileFormatError(
                f"optical distortion (POLYORDER {order}) is not supported",
                path=p,
                field="GEO/OPTICAL_DISTORTION",
            )
    detector = build_or_raise(
        p,
        arr,
        lambda: LookAnglePolynomialDetector(
            np.array([-ox, -pitch * np.sin(rot)]) / pd_mm,
            np.array([-oy, pitch * np.cos(rot)]) / pd_mm,
            col_ref=0.0,
            tangent=True,
        ),
    )
    qcs = (
        xml.floats("GEO/CAMERA_ATTITUDE/QCS1"),
        xml.floats("GEO/CAMERA_ATTITUDE/QCS2"),
        xml.floats("GEO/CAMERA_ATTITUDE/QCS3"),
        xml.floats("GEO/CAMERA_ATTITUDE/QCS4"),
    )
    q_cam = np.array([qcs[3][0], qcs[0][0], qcs[1][0], qcs[2][0]])
    check_unit_quaternions(q_cam[None, :], p, "GEO/CAMERA_ATTITUDE")
    body_from_camera = rotation_from_quaternion(q_cam / np.linalg.norm(q_cam))[0] @ np.diag(
        [-1.0, -1.0, 1.0]
    )
    lever = (
        np.array([xml.float(f"GEO/PERSPECTIVE_CENTER/{k}") for k in ("CX", "CY", "CZ")])
        if xml.has("GEO/PERSPECTIVE_CENTER")
        else np.zeros(3)
    )

    name = p.stem
    model = build_or_raise(
        p,
        "GEO",
        lambda: PushbroomModel(
            line_time,
            ephemeris,
            attitude,
            detector,
            n_cols,
            n_rows,
            body_from_camera=body_from_camera,
            lever_arm_body_m=lever,
            ellipsoid=WGS84,
            name=name,
            epoch_utc=first.text,
            velocity_aberration=velocity_aberration,
            atmospheric_refraction=atmospheric_refraction,
        ),
    )
    log.debug("read DG physical model %s: %d x %d px", p, n_cols, n_rows)
    return model

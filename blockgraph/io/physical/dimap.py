"""Pleiades DIMAP v1 physical model (``PHRDIMAP_*.XML``, profile PHR_SYSTEM_RECTIFIED / SENSOR).

Fields used (paths relative to the document root) and their meaning, as validated against the
CNES localisation grid shipped with one of the files (agreement ~1e-4 px):

* ``Raster_Dimensions/NROWS, NCOLS`` — image size.
* ``Geometric_Data/Sensor_Model_Characteristics/UTC_Sensor_Model_Range/START`` — UTC time of
  DIMAP row 1 (internal row 0); ``SENSOR_LINE_PERIOD`` (ms) — the constant line period of the
  (system-rectified) product: ``t(row) = START + row * period`` with the internal row.
* ``…/Sensor_Viewing_Model/Viewing_Directions/PsiX_Model, PsiY_Model`` — ``DEGREE`` and
  ``COEFFICIENTS`` (increasing powers) of polynomials of the 0-based retina column
  ``u = col + FIRST_COL - 1`` (``Position_In_Retina/FIRST_COL``); the look direction in the
  satellite frame is ``normalise(psiY, -psiX, 1)``: the psi values are used as **tangents**
  (reading them as angles shifts the image edges by ~1.3 px).
* ``…/Sensor_Attitudes/Polynomial_Models/Q0..Q3`` — cubic polynomials (``DEGREE``, ``COEFFICIENTS``)
  of ``(t - OFFSET) / SCALE`` with ``t`` in seconds since 00:00 UTC of the START day; ``Q0`` is the
  scalar; the quaternion maps satellite-frame vectors to ECEF (WGS84). Default attitude source.
* ``Data_Strip/Satellite_Attitudes/Corrected_Attitudes/WGS84_Attitudes_List/WGS84_Attitudes``
  (``UTC_TIME``, ``Q_VALUES`` = q0..q3, scalar first) — the sampled quaternions behind that
  polynomial (0.125 s); selectable with ``attitude_source=DimapAttitudeSource.CORRECTED_ATTITUDES``
  (slerp between samples; 0.5–2 m from the CNES grid, up to ~4 µrad from the polynomial).
* ``…/Sensor_Ephemeris/Point_List/Point`` (else ``Data_Strip/Ephemeris/Point_List/Point``):
  ``LOCATION_VALUES`` (ECEF m), ``UTC_TIME``; interpolated by 8-point Lagrange on positions.
  ``VELOCITY_VALUES`` are **not** the time derivative of the ECEF positions (they differ by
  ~450 m/s, an inertial velocity), so they are not used.

DIMAP pixels are 1-based (first pixel centre at (1, 1)); everything returned is internal
(0-based, pixel centre). Times are seconds relative to START (``epoch_utc``).
"""

from __future__ import annotations

import logging
from enum import Enum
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
    PolynomialQuaternionAttitude,
    PushbroomModel,
    QuaternionAttitude,
)
from blockgraph.sensors.pushbroom.detector import non_monotonic_col

__all__ = ["DimapAttitudeSource", "is_dimap_physical", "check_dimap_blocks", "read_dimap_physical"]

log = logging.getLogger(__name__)

_SMC = "Geometric_Data/Sensor_Model_Characteristics"
_VD = f"{_SMC}/Sensor_Viewing_Model/Viewing_Directions"
_ATT_POLY = f"{_SMC}/Sensor_Attitudes"
_EPH_SENSOR = f"{_SMC}/Sensor_Ephemeris/Point_List/Point"
_EPH_STRIP = "Data_Strip/Ephemeris/Point_List/Point"
_ATT_LIST = (
    "Data_Strip/Satellite_Attitudes/Corrected_Attitudes/WGS84_Attitudes_List/WGS84_Attitudes"
)


class DimapAttitudeSource(Enum):
    """Which attitude of a DIMAP v1 file to use."""

    POLYNOMIAL = (
        "polynomial"  #: Geometric_Data/…/Sensor_Attitudes cubic quaternion polynomials (CNES's)
    )
    CORRECTED_ATTITUDES = "corrected_attitudes"  #: Data_Strip/…/Corrected_Attitudes samples, slerp


def is_dimap_physical(xml: XmlFile) -> bool:
    """True for a DIMAP_PHR document that carries a sensor model (ephemeris, attitudes, viewing directions)."""
    fmt = xml.root.find("Metadata_Identification/METADATA_FORMAT")
    return fmt is not None and (fmt.text or "").strip() == "DIMAP_PHR" and xml.has(_VD)


#: The sensor-model parts of a DIMAP_PHR physical model (any one of the ephemeris paths).
_PARTS = (
    ("viewing directions", (_VD,)),
    ("attitude", (_ATT_POLY, _ATT_LIST)),
    ("ephemeris", (_EPH_SENSOR, _EPH_STRIP)),
    ("line period", (f"{_SMC}/SENSOR_LINE_PERIOD",)),
)


def check_dimap_blocks(xml: XmlFile) -> None:
    """For a DIMAP_PHR document: raise naming the missing parts of its sensor model, if any.

    :class:`~blockgraph.errors.UnsupportedFormatError` when it has no
    ``Geometric_Data/Sensor_Model_Characteristics`` at all (another DIMAP product file),
    :class:`~blockgraph.errors.FileFormatError` naming the first missing part otherwise.
    """
    fmt = xml.root.find("Metadata_Identification/METADATA_FORMAT")
    if fmt is None or (fmt.text or "").strip() != "DIMAP_PHR":
        return
    if not xml.has(_SMC):
        raise UnsupportedFormatError(
            f"DIMAP_PHR document without {_SMC}: not a physical sensor model "
            "(the PHRDIMAP_*.XML file of the product carries it)",
            path=xml.path,
            field=_SMC,
        )
    missing = [(what, paths) for what, paths in _PARTS if not any(xml.has(f) for f in paths)]
    if missing:
        names = "; ".join(f"{what} ({' or '.join(paths)})" for what, paths in missing)
        raise FileFormatError(
            f"DIMAP_PHR physical model is incomplete: missing {names}",
            path=xml.path,
            field=missing[0][1][0],
        )


def _poly(xml: XmlFile, field: str) -> np.ndarray:
    degree = xml.int(f"{field}/DEGREE")
    coeffs = xml.floats(f"{field}/COEFFICIENTS")
    if degree < 0 or coeffs.size != degree + 1:
        raise FileFormatError(
            f"DEGREE {degree} needs {degree + 1} coefficients, got {coeffs.size}",
            path=xml.path,
            field=f"{field}/COEFFICIENTS",
        )
    return coeffs


def read_dimap_physical(
    path: str | Path, attitude_source: DimapAttitudeSource = DimapAttitudeSource.POLYNOMIAL
) -> PushbroomModel:
    """Read a Pleiades DIMAP v1 physical model into a :class:`PushbroomModel` (internal pixels)."""
    xml = XmlFile(path)
    p = xml.path
    check_dimap_blocks(xml)
    if not is_dimap_physical(xml):
        raise UnsupportedFormatError(
            "not a DIMAP_PHR physical model (no Metadata_Identification/METADATA_FORMAT DIMAP_PHR with Viewing_Directions)",
            path=p,
        )
    if not isinstance(attitude_source, DimapAttitudeSource):
        raise FileFormatError(
            f"attitude_source must be a DimapAttitudeSource, got {attitude_source!r}", path=p
        )
    n_rows = xml.int("Raster_Dimensions/NROWS")
    n_cols = xml.int("Raster_Dimensions/NCOLS")
    if n_rows < 1 or n_cols < 1:
        raise FileFormatError(
            f"image size must be positive, got {n_cols} x {n_rows}",
            path=p,
            field="Raster_Dimensions",
        )
    start = xml.utc(f"{_SMC}/UTC_Sensor_Model_Range/START")
    end = xml.utc(f"{_SMC}/UTC_Sensor_Model_Range/END")
    period_s = xml.float(f"{_SMC}/SENSOR_LINE_PERIOD") * 1e-3
    if not period_s > 0:
        raise FileFormatError(
            f"line period must be positive, got {period_s * 1e3} ms",
            path=p,
            field=f"{_SMC}/SENSOR_LINE_PERIOD",
        )
    if end.seconds_since(start) <= 0:
        raise FileFormatError(
            f"END {end.text} is not after START {start.text}",
            path=p,
            field=f"{_SMC}/UTC_Sensor_Model_Range",
        )
    line_time = LinearLineTime(0.0, period_s)
    need = (0.0, (n_rows - 1.0) * period_s)  # times of the first and last row centres
    # The sensor model (attitude polynomial, ephemeris selection) is made for START..END; an
    # image running past END (a wrong NROWS or line period) would evaluate the attitude
    # polynomial far outside its fit. Measured END - t(last row): 0.0007 s / 0.00008 s (~10 / 1
    # lines) on the two Pleiades samples; allowed: 1 % of the range + 10 lines.
    model_range = end.seconds_since(start)
    if need[1] > 1.01 * model_range + 10 * period_s:
        raise FileFormatError(
            f"the image's {n_rows} rows x {period_s * 1e3:g} ms span {need[1]:.3f} s but the sensor model covers "
            f"START..END = {model_range:.3f} s ({model_range / period_s + 1:.0f} rows): "
            "check Raster_Dimensions/NROWS and SENSOR_LINE_PERIOD",
            path=p,
            field=f"{_SMC}/UTC_Sensor_Model_Range",
        )

    # Ephemeris: positions only (see module docstring about the velocities).
    eph_field = _EPH_SENSOR if xml.has(_EPH_SENSOR) else _EPH_STRIP
    points = xml.nodes(eph_field, minimum=2)
    eph_t = np.array([xml.utc("UTC_TIME", pt).seconds_since(start) for pt in points])
    eph_p = np.stack([xml.floats("LOCATION_VALUES", pt, count=3) for pt in points])
    check_increasing(eph_t, p, f"{eph_field}/UTC_TIME")
    check_smooth_ephemeris(eph_t, eph_p, p, f"{eph_field}/LOCATION_VALUES")
    check_covers((eph_t[0], eph_t[-1]), need, p, f"{eph_field}/UTC_TIME", "ephemeris")
    ephemeris = build_or_raise(
        p,
        eph_field,
        lambda: Ephemeris(eph_t, eph_p, None, EphemerisInterpolation.LAGRANGE, min(8, eph_t.size)),
    )

    # Attitude.
    attitude: PolynomialQuaternionAttitude | QuaternionAttitude
    if attitude_source is DimapAttitudeSource.POLYNOMIAL:
        coeffs = [_poly(xml, f"{_ATT_POLY}/Polynomial_Models/Q{k}") for k in range(4)]
        k_max = max(c.size for c in coeffs)
        c4 = np.zeros((4, k_max))
        for k, c in enumerate(coeffs):
            c4[k, : c.size] = c
        offset_s = xml.float(f"{_ATT_POLY}/OFFSET")
        scale_s = xml.float(f"{_ATT_POLY}/SCALE")
        if not scale_s > 0:
            raise FileFormatError(
                f"SCALE must be positive, got {scale_s}", path=p, field=f"{_ATT_POLY}/SCALE"
            )
        midnight: UtcTime = start.midnight()
        t_ref = offset_s - start.seconds_since(midnight)
        dur = need[1] - need[0]
        span = (need[0] - 0.5 * dur, need[1] + 0.5 * dur)
        # Unnormalised polynomial quaternions: check |q| over the image span.
        tau = (np.linspace(need[0], need[1], 64) - t_ref) / scale_s
        q = np.stack([np.polyval(c4[k, ::-1], tau) for k in range(4)], axis=1)
        check_unit_quaternions(q, p, f"{_ATT_POLY}/Polynomial_Models", tol=1e-4)
        attitude = build_or_raise(
            p, _ATT_POLY, lambda: PolynomialQuaternionAttitude(c4, t_ref, scale_s, span)
        )
    else:
        samples = xml.nodes(_ATT_LIST, minimum=2)
        att_t = np.array([xml.utc("UTC_TIME", s).seconds_since(start) for s in samples])
        att_q = np.stack([xml.floats("Q_VALUES", s, count=4) for s in samples])
        check_increasing(att_t, p, f"{_ATT_LIST}/UTC_TIME")
        check_unit_quaternions(att_q, p, f"{_ATT_LIST}/Q_VALUES")
        check_covers((att_t[0], att_t[-1]), need, p, f"{_ATT_LIST}/UTC_TIME", "attitude")
        attitude = build_or_raise(p, _ATT_LIST, lambda: QuaternionAttitude(att_t, att_q))

    # Detector: camera x (along) = psiY, y (across) = -psiX; psi used as tangents.
    first_col = (
        xml.int(f"{_SMC}/Sensor_Viewing_Model/Position_In_Retina/FIRST_COL")
        if xml.has(f"{_SMC}/Sensor_Viewing_Model/Position_In_Retina/FIRST_COL")
        else 1
    )
    psi_x = _poly(xml, f"{_VD}/PsiX_Model")
    psi_y = _poly(xml, f"{_VD}/PsiY_Model")
    detector = build_or_raise(
        p,
        f"{_VD}/PsiX_Model",
        lambda: LookAnglePolynomialDetector(
            psi_y, -psi_x, col_ref=-(first_col - 1.0), tangent=True
        ),
    )
    turn = non_monotonic_col(detector, n_cols)
    if turn is not None:
        raise FileFormatError(
            f"the across-track look angle PsiX is not monotonic over the {n_cols} columns: it turns near "
            f"column {turn + 1:.0f} (DIMAP, 1-based; retina column {turn + first_col - 1:.0f}), so two columns would see one "
            f"direction (coefficients {' '.join(f'{c:.6g}' for c in psi_x)})",
            path=p,
            field=f"{_VD}/PsiX_Model/COEFFICIENTS",
        )

    name = p.stem
    model = build_or_raise(
        p,
        "Geometric_Data",
        lambda: PushbroomModel(
            line_time,
            ephemeris,
            attitude,
            detector,
            n_cols,
            n_rows,
            ellipsoid=WGS84,
            name=name,
            epoch_utc=start.text,
        ),
    )
    log.debug(
        "read DIMAP physical model %s: %d x %d px, %d ephemeris points",
        p,
        n_cols,
        n_rows,
        eph_t.size,
    )
    return model

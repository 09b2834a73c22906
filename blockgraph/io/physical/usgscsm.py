"""USGS Astrogeology line-scanner ISD (``USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL`` JSON, as written by ALE).

Keys used and what blockgraph makes of them (times are ephemeris seconds, TDB past J2000, made
relative to ``center_ephemeris_time``):

* ``image_lines``, ``image_samples`` — size, whole numbers up to :data:`MAX_IMAGE_SIZE` px a
  side; ISD/CSM pixels have the first pixel centre at 0.5: internal = ISD - 0.5.
* ``line_scan_rate`` — ``[[start_line, start_time, integration_time], ...]``: the time of
  ISD line ``l`` in segment k is ``start_time_k + integration_time_k * (l - start_line_k + 0.5)``
  (usgscsm's exposure centre), i.e. internal row ``r`` at ``start_time + dt * (r + 1 - start_line)``.
* ``instrument_position`` (``positions`` km, ``ephemeris_times``) and ``body_rotation``
  (``quaternions``, ``ephemeris_times``, optional ``constant_rotation``): positions are in the
  inertial ``reference_frame`` (1 = J2000) and are rotated into the **body-fixed** frame with the
  slerp-interpolated body rotation; then interpolated by 8-point Lagrange (``interpolation_method``).
* ``instrument_pointing`` (``quaternions``, ``ephemeris_times``, ``constant_rotation``): quaternions
  are **scalar first** ``(w, x, y, z)``; ``R(q)`` maps J2000 vectors to the time-dependent frame and
  ``constant_rotation`` (3x3, row-major) from there to the sensor frame:
  ``sensor_from_j2000 = C @ R(q)``; ``body_fixed_from_sensor = body_from_j2000 @ sensor_from_j2000^T``.
* ``focal_length_model.focal_length`` (mm), ``focal2pixel_lines/samples``, ``detector_center``,
  ``starting_detector_line/sample``, ``detector_line/sample_summing`` (positive) — the usgscsm
  focal-plane map ``detSample = sample * summing + starting_sample`` (line term taken at detector
  line ``starting_detector_line``), focal-plane ``(x, y)`` mm from the inverse of the 2x2
  focal2pixel matrix.
* ``optical_distortion`` — ``radial`` (``(x, y) (1 - (k0 + k1 r^2 + k2 r^4))``: usgscsm's three
  coefficients, missing higher ones zero; more than three are refused, usgscsm has no term for
  them) and ``lrolrocnac`` (``y / (1 + k y^2)``) are removed per detector; other models raise.
* ``radii`` (km) — the body ellipsoid, named after the target body (:func:`body_name`); ``reference_height`` — the model's height range.

Look direction: the sensor frame is the SPICE instrument frame (boresight +z, towards the body),
and a focal-plane point ``(x, y)`` looks along ``(x, y, f)`` — blockgraph's camera frame directly
(x along-track = line direction, y across = sample direction). These conventions reproduce
usgscsm's own unit-test expectations (``ConstVelocityLineScanSensorModel`` Center and OffBody,
rebuilt in tests/io/test_physical_models.py) to 1e-8 m; for the real CTX and LRO NAC ISDs the
detector line is perpendicular to the ground track within 0.3°, the CTX footprint covers Jezero
crater, and the NAC looks 1.6° off nadir. Unlike usgscsm, times outside the position/pointing
tables are not extrapolated (NaN), and light-time/aberration corrections are not applied.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError
from blockgraph.frames.geodesy import Ellipsoid
from blockgraph.io.physical._common import (
    build_or_raise,
    check_covers,
    check_increasing,
    check_unit_quaternions,
)
from blockgraph.sensors.pushbroom import (
    Ephemeris,
    EphemerisInterpolation,
    LinearLineTime,
    LookAngleTableDetector,
    PushbroomModel,
    QuaternionAttitude,
    TabulatedLineTime,
    quaternion_from_rotation,
    rotation_from_quaternion,
)

__all__ = ["read_usgscsm_isd"]

log = logging.getLogger(__name__)

_TIME_TOL_S = 1e-6  # ISD tables end exactly at the image edges; allow rounding
#: the largest ``image_lines`` / ``image_samples`` read (px): real line scanners stay far below
#: (CTX 5000 samples, HiRISE 20,048; strips of some 10^5 lines); beyond it the detector table
#: alone would take terabytes (review: 1e12 samples gave a MemoryError of 7.28 TiB)
MAX_IMAGE_SIZE = 1_000_000


#: ISD keys that may name the target body (ALE writes none in the USGS line-scan ISD; others do)
TARGET_KEYS = ("name_target", "target_name", "target")
#: bodies known by their ISD radii (m): name, a, and the polar radii taken for it (a sphere of
#: the body's mean equatorial radius is common in ISIS-derived ISDs)
KNOWN_BODIES = (
    ("Mars", 3396190.0, (3376200.0, 3396190.0)),
    ("Moon", 1737400.0, (1737400.0,)),
    ("Earth", 6378137.0, (6356752.314245179,)),
)


def body_name(doc: dict[str, Any], a_m: float, b_m: float) -> str:
    """The name of the ISD's target body, for its ellipsoid (report.json ``images.*.ellipsoid``):
    its target name when the ISD has one (:data:`TARGET_KEYS`; an all-capitals name as
    ``Mars``), else the body whose radii these are (:data:`KNOWN_BODIES`, to 1 m), else
    ``"unknown body (a=… m, b=… m)"``. Never the spacecraft (``name_platform``)."""
    for key in TARGET_KEYS:
        v = doc.get(key)
        if isinstance(v, str) and v.strip():
            name = v.strip()
            return name.title() if name.isupper() else name
    for name, a, bs in KNOWN_BODIES:
        if abs(a_m - a) <= 1.0 and any(abs(b_m - b) <= 1.0 for b in bs):
            return name
    return f"unknown body (a={a_m:.1f} m, b={b_m:.1f} m)"


class _Isd:
    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.doc = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise FileFormatError(f"cannot read file: {exc}", path=path) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"not valid JSON: {exc}", path=path) from None
        if not isinstance(self.doc, dict):
            raise FileFormatError("the ISD must be a JSON object", path=path)

    def get(self, key: str) -> Any:
        node: Any = self.doc
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise FileFormatError("required key is missing", path=self.path, field=key)
            node = node[part]
        return node

    def has(self, key: str) -> bool:
        try:
            self.get(key)
        except FileFormatError:
            return False
        return True

    def array(self, key: str, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
        raw = self.get(key)
        try:
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise FileFormatError("expected numbers", path=self.path, field=key) from None
        if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or not np.isfinite(a).all():
            # (a single number, not a list: before, indexing it raised IndexError further on)
            got = f"the single number {raw!r}" if a.ndim == 0 else f"shape {a.shape}"
            raise FileFormatError(
                f"expected a list of finite numbers of shape (N, {', '.join(map(str, shape_tail))}), got {got}",
                path=self.path,
                field=key,
            )
        return a

    def number(self, key: str) -> float:
        v = self.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise FileFormatError(f"expected a finite number, got {v!r}", path=self.path, field=key)
        return float(v)

    def size(self, key: str, least: int) -> int:
        """A whole number of pixels in ``[least, MAX_IMAGE_SIZE]`` (before: 0.5 was truncated to
        0, 1e12 allocated terabytes)."""
        v = self.number(key)
        if v != int(v) or not least <= v <= MAX_IMAGE_SIZE:
            raise FileFormatError(
                f"expected a whole number of pixels from {least} to {MAX_IMAGE_SIZE:,}, got {self.get(key)!r}",
                path=self.path,
                field=key,
            )
        return int(v)

    def positive(self, key: str) -> float:
        v = self.number(key)
        if not v > 0:
            raise FileFormatError(
                f"must be positive, got {self.get(key)!r}", path=self.path, field=key
            )
        return v


def _rotation_table(isd: _Isd, key: str, t_center: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (s from centre) and matrices ``(M,3,3)`` ``C @ R(q)`` of a rotation table."""
    t = isd.array(f"{key}.ephemeris_times") - t_center
    q = isd.array(f"{key}.quaternions", (4,))
    if q.shape[0] != t.size:
        raise FileFormatError(
            f"{q.shape[0]} quaternions for {t.size} times",
            path=isd.path,
            field=f"{key}.quaternions",
        )
    check_increasing(t, isd.path, f"{key}.ephemeris_times")
    check_unit_quaternions(q, isd.path, f"{key}.quaternions")
    c: NDArray[np.float64] = np.eye(3)
    if isd.has(f"{key}.constant_rotation"):
        c = isd.array(f"{key}.constant_rotation").reshape(-1)
        if c.size != 9:
            raise FileFormatError(
                f"expected 9 values, got {c.size}", path=isd.path, field=f"{key}.constant_rotation"
            )
        c = c.reshape(3, 3)
        if np.abs(c @ c.T - np.eye(3)).max() > 1e-6:
            raise FileFormatError(
                "constant_rotation is not a rotation matrix",
                path=isd.path,
                field=f"{key}.constant_rotation",
            )
    return t, c @ rotation_from_quaternion(q / np.linalg.norm(q, axis=1, keepdims=True))


def _interp_rotations(times: np.ndarray, rots: np.ndarray, at: np.ndarray) -> np.ndarray:
    if times.size == 1:
        return np.repeat(rots, at.size, axis=0)
    att = QuaternionAttitude(times, quaternion_from_rotation(rots))
    return att.ecef_from_body(np.clip(at, times[0], times[-1]))


def _remove_distortion(isd: _Isd, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if not isd.has("optical_distortion"):
        return x, y
    dist = isd.get("optical_distortion")
    if not isinstance(dist, dict) or len(dist) != 1:
        raise FileFormatError(
            "expected exactly one distortion model", path=isd.path, field="optical_distortion"
        )
    (kind,) = dist
    if kind not in ("radial", "lrolrocnac"):
        raise FileFormatError(
            f"distortion model {kind!r} is not supported (radial, lrolrocnac)",
            path=isd.path,
            field="optical_distortion",
        )
    coeffs = isd.array(f"optical_distortion.{kind}.coefficients")
    if kind == "radial":
        if not 1 <= coeffs.size <= 3:
            # usgscsm's radial model has three terms (Distortion.cpp: opticalDistCoef[3]); before,
            # a fourth and later were dropped without a word
            raise FileFormatError(
                f"the radial model has 1 to 3 coefficients (k0 + k1 r^2 + k2 r^4, as usgscsm), got {coeffs.size}",
                path=isd.path,
                field=f"optical_distortion.{kind}.coefficients",
            )
        k = np.zeros(3)
        k[: coeffs.size] = coeffs
        rr = x * x + y * y
        dr = k[0] + rr * (k[1] + rr * k[2])
        return x * (1.0 - dr), y * (1.0 - dr)
    if coeffs.size != 1:  # lrolrocnac
        raise FileFormatError(
            f"lrolrocnac needs 1 coefficient, got {coeffs.size}",
            path=isd.path,
            field=f"optical_distortion.{kind}.coefficients",
        )
    return x, y / (1.0 + coeffs[0] * y * y)


def read_usgscsm_isd(path: str | Path) -> PushbroomModel:
    """Read a usgscsm line-scanner ISD into a :class:`PushbroomModel` on the body's ellipsoid."""
    p = Path(path)
    isd = _Isd(p)
    if isd.get("name_model") != "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL":
        raise FileFormatError(
            f"expected USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL, got {isd.get('name_model')!r}",
            path=p,
            field="name_model",
        )
    n_rows, n_cols = isd.size("image_lines", 1), isd.size("image_samples", 2)
    sample_summing = isd.positive("detector_sample_summing")  # (before: -1 was read)
    if isd.has("detector_line_summing"):
        # (it scales the line term, taken at the starting detector line: checked, not used)
        isd.positive("detector_line_summing")
    t_center = isd.number("center_ephemeris_time")

    # Line times.
    rates = isd.array("line_scan_rate", (3,))
    check_increasing(rates[:, 0], p, "line_scan_rate (start lines)")
    if np.any(rates[:, 2] <= 0):
        raise FileFormatError("integration times must be positive", path=p, field="line_scan_rate")
    line_time: LinearLineTime | TabulatedLineTime
    if rates.shape[0] == 1:
        line0, t0, dt = rates[0]
        line_time = build_or_raise(
            p, "line_scan_rate", lambda: LinearLineTime(t0 + dt * (1.0 - line0), dt)
        )
    else:
        rows = np.append(rates[:, 0] - 0.5, n_rows)
        times = np.append(
            rates[:, 1] + 0.5 * rates[:, 2],
            rates[-1, 1] + rates[-1, 2] * (n_rows + 1.0 - rates[-1, 0]),
        )
        line_time = build_or_raise(p, "line_scan_rate", lambda: TabulatedLineTime(rows, times))
    t_img = line_time.time_from_row(np.array([0.0, n_rows - 1.0]))  # row centres
    need = (
        float(t_img.min()) + _TIME_TOL_S,
        float(t_img.max()) - _TIME_TOL_S,
    )  # ISD tables end exactly at the first/last row: allow rounding

    # Body rotation and positions (km -> m, inertial -> body-fixed).
    tb, body_from_inertial = _rotation_table(isd, "body_rotation", t_center)
    tp = isd.array("instrument_position.ephemeris_times") - t_center
    pos_in = isd.array("instrument_position.positions", (3,)) * 1000.0
    if pos_in.shape[0] != tp.size:
        raise FileFormatError(
            f"{pos_in.shape[0]} positions for {tp.size} times",
            path=p,
            field="instrument_position.positions",
        )
    check_increasing(tp, p, "instrument_position.ephemeris_times")
    check_covers((tp[0], tp[-1]), need, p, "instrument_position.ephemeris_times", "ephemeris")
    pos_bf = np.einsum("nij,nj->ni", _interp_rotations(tb, body_from_inertial, tp), pos_in)
    n_lag = min(8, tp.size)
    ephemeris = build_or_raise(
        p,
        "instrument_position",
        lambda: Ephemeris(tp, pos_bf, None, EphemerisInterpolation.LAGRANGE, n_lag),
    )

    # Pointing -> body-fixed-from-sensor quaternions at the pointing times.
    ti, sensor_from_inertial = _rotation_table(isd, "instrument_pointing", t_center)
    check_covers((ti[0], ti[-1]), need, p, "instrument_pointing.ephemeris_times", "attitude")
    bf_from_sensor = _interp_rotations(tb, body_from_inertial, ti) @ np.swapaxes(
        sensor_from_inertial, 1, 2
    )
    attitude = build_or_raise(
        p,
        "instrument_pointing",
        lambda: QuaternionAttitude(ti, quaternion_from_rotation(bf_from_sensor)),
    )

    # Focal plane, per detector (internal column c = ISD sample - 0.5).
    f_mm = isd.number("focal_length_model.focal_length")
    if not f_mm > 0:
        raise FileFormatError(
            f"focal length must be positive, got {f_mm}",
            path=p,
            field="focal_length_model.focal_length",
        )
    it_l = isd.array("focal2pixel_lines")
    it_s = isd.array("focal2pixel_samples")
    if it_l.shape != (3,) or it_s.shape != (3,):
        raise FileFormatError(
            "focal2pixel_lines/samples must have 3 values", path=p, field="focal2pixel_lines"
        )
    det = np.array([[it_l[1], it_l[2]], [it_s[1], it_s[2]]])
    if abs(np.linalg.det(det)) < 1e-12:
        raise FileFormatError(
            "singular focal2pixel transformation", path=p, field="focal2pixel_lines"
        )
    cols = np.arange(-1.0, n_cols + 1.0)
    det_sample = (cols + 0.5) * sample_summing + isd.number("starting_detector_sample")
    det_line = np.full(cols.shape, isd.number("starting_detector_line"))
    t1 = det_line - isd.number("detector_center.line") - it_l[0]
    t2 = det_sample - isd.number("detector_center.sample") - it_s[0]
    xy = np.linalg.solve(det, np.stack([t1, t2]))
    ux, uy = _remove_distortion(isd, xy[0], xy[1])
    tan_across = uy / f_mm
    if not (np.all(np.diff(tan_across) > 0) or np.all(np.diff(tan_across) < 0)):
        raise FileFormatError(
            "the focal-plane map does not give monotonic look angles across the array",
            path=p,
            field="focal2pixel_samples",
        )
    detector = build_or_raise(
        p, "focal2pixel_samples", lambda: LookAngleTableDetector(cols, ux / f_mm, tan_across)
    )

    a_m, b_m = isd.number("radii.semimajor") * 1000.0, isd.number("radii.semiminor") * 1000.0
    ellipsoid = build_or_raise(
        p, "radii", lambda: Ellipsoid(a_m, b_m, body_name(isd.doc, a_m, b_m))
    )
    h_min = (
        isd.number("reference_height.minheight")
        if isd.has("reference_height.minheight")
        else -10000.0
    )
    h_max = (
        isd.number("reference_height.maxheight")
        if isd.has("reference_height.maxheight")
        else 10000.0
    )
    model = build_or_raise(
        p,
        "ISD",
        lambda: PushbroomModel(
            line_time,
            ephemeris,
            attitude,
            detector,
            n_cols,
            n_rows,
            ellipsoid=ellipsoid,
            h_min_m=h_min,
            h_max_m=h_max,
            name=p.stem,
            epoch_utc=f"ET {t_center!r} s past J2000 (TDB)",
        ),
    )
    log.debug("read usgscsm ISD %s: %d x %d px on %s", p, n_cols, n_rows, ellipsoid)
    return model

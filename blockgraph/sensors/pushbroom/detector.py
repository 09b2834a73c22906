"""Detector look directions in the camera frame, as functions of the (internal) column.

Camera frame: ``x`` along-track (the flight direction in the image: rows increase with time),
``y`` across-track (columns increase towards ``+y``), ``z`` the boresight towards the ground.
Every detector model gives, for a fractional column ``col``, the two *tangents*::

    tan_along  = x / z        tan_across = y / z        look_camera = normalise([tan_along, tan_across, 1])

and their derivatives in ``col``. The model inverts ``tan_across(col)`` by Newton iterations
(:func:`col_from_tan_across`); ``tan_across`` must be monotonic over the array.

Kinds:

* :class:`LinearArrayDetector` — a straight CCD line in the focal plane: focal length, detector
  pitch, count, the column of the principal point, and an along-track offset of the line;
* :class:`LookAnglePolynomialDetector` — angles (or tangents) as polynomials of the column
  (Pleiades DIMAP ``PsiX``/``PsiY``; the reader maps DIMAP's angles onto this frame);
* :class:`LookAngleTableDetector` — per-detector tangents interpolated linearly (DigitalGlobe
  GEO detector tables, usgscsm focal planes with distortion sampled at every detector).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]

__all__ = [
    "LinearArrayDetector",
    "LookAnglePolynomialDetector",
    "LookAngleTableDetector",
    "DetectorModel",
    "col_from_tan_across",
    "non_monotonic_col",
]


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {v}")
    return v


@dataclass(frozen=True)
class LinearArrayDetector:
    """A straight detector line: ``tan_across = (col - principal_col) * pitch_m / focal_length_m``.

    ``along_track_offset_m`` displaces the line along-track in the focal plane
    (``tan_along = along_track_offset_m / focal_length_m``). ``n_detectors`` is informative
    (the image width); columns outside ``[0, n_detectors-1]`` extrapolate the line.
    """

    focal_length_m: float
    pitch_m: float
    n_detectors: int
    principal_col: float | None = None
    along_track_offset_m: float = 0.0

    def __post_init__(self) -> None:
        f = _finite("LinearArrayDetector.focal_length_m", self.focal_length_m)
        p = _finite("LinearArrayDetector.pitch_m", self.pitch_m)
        if f <= 0 or p <= 0:
            raise InvalidInputError(
                f"LinearArrayDetector: focal_length_m and pitch_m must be positive, got {f}, {p}"
            )
        if int(self.n_detectors) != self.n_detectors or self.n_detectors < 2:
            raise InvalidInputError(
                f"LinearArrayDetector.n_detectors must be an integer >= 2, got {self.n_detectors}"
            )
        pc = (self.n_detectors - 1) / 2.0 if self.principal_col is None else self.principal_col
        object.__setattr__(self, "principal_col", _finite("LinearArrayDetector.principal_col", pc))
        object.__setattr__(
            self,
            "along_track_offset_m",
            _finite("LinearArrayDetector.along_track_offset_m", self.along_track_offset_m),
        )
        object.__setattr__(self, "n_detectors", int(self.n_detectors))

    def tangents(self, col: ArrayLike) -> tuple[F64, F64, F64, F64]:
        """``(tan_along, tan_across, d tan_along/d col, d tan_across/d col)``, each ``(N,)``."""
        c = np.asarray(col, dtype=float)
        k = self.pitch_m / self.focal_length_m
        return (
            np.full(c.shape, self.along_track_offset_m / self.focal_length_m),
            (c - float(self.principal_col)) * k,  # type: ignore[arg-type]  # set in __post_init__
            np.zeros(c.shape),
            np.full(c.shape, k),
        )


def _polyval_and_derivative(coeffs: F64, u: F64) -> tuple[F64, F64]:
    val = np.zeros_like(u)
    der = np.zeros_like(u)
    for c in coeffs[::-1]:
        der = der * u + val
        val = val * u + c
    return val, der


@dataclass(frozen=True)
class LookAnglePolynomialDetector:
    """Along/across look values as polynomials (increasing powers) of ``u = col - col_ref``.

    With ``tangent=False`` (default) the polynomials give angles in radians and
    ``tan_along = tan(angle_along(u))``; with ``tangent=True`` they give the tangents directly.
    """

    along_coeffs: F64
    across_coeffs: F64
    col_ref: float = 0.0
    tangent: bool = False

    def __post_init__(self) -> None:
        for name in ("along_coeffs", "across_coeffs"):
            c = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if c.ndim != 1 or c.size < 1 or not np.isfinite(c).all():
                raise InvalidInputError(
                    f"LookAnglePolynomialDetector.{name} must be a non-empty finite 1-D array, got {c!r}"
                )
            object.__setattr__(self, name, c)
        if self.across_coeffs.size < 2 or self.across_coeffs[1] == 0:
            raise InvalidInputError(
                "LookAnglePolynomialDetector.across_coeffs must have a non-zero linear term (look angles must vary along the array)"
            )
        object.__setattr__(
            self, "col_ref", _finite("LookAnglePolynomialDetector.col_ref", self.col_ref)
        )

    def tangents(self, col: ArrayLike) -> tuple[F64, F64, F64, F64]:
        u = np.asarray(col, dtype=float) - self.col_ref
        a, da = _polyval_and_derivative(self.along_coeffs, u)
        c, dc = _polyval_and_derivative(self.across_coeffs, u)
        if self.tangent:
            return a, c, da, dc
        ta, tc = np.tan(a), np.tan(c)
        return ta, tc, da * (1 + ta * ta), dc * (1 + tc * tc)


@dataclass(frozen=True)
class LookAngleTableDetector:
    """Tangents tabulated at columns ``cols (M,)`` (strictly increasing), linearly interpolated.

    Beyond the table the end segments are extrapolated linearly.
    """

    cols: F64
    tan_along: F64
    tan_across: F64

    def __post_init__(self) -> None:
        c = np.asarray(self.cols, dtype=float)
        a = np.asarray(self.tan_along, dtype=float)
        b = np.asarray(self.tan_across, dtype=float)
        if c.ndim != 1 or c.size < 2 or a.shape != c.shape or b.shape != c.shape:
            raise InvalidInputError(
                f"LookAngleTableDetector: cols, tan_along, tan_across must be 1-D of equal length >= 2, got {c.shape}, {a.shape}, {b.shape}"
            )
        if not (np.isfinite(c).all() and np.isfinite(a).all() and np.isfinite(b).all()):
            raise InvalidInputError(
                "LookAngleTableDetector: table values must be finite (missing look angles?)"
            )
        if np.any(np.diff(c) <= 0):
            raise InvalidInputError("LookAngleTableDetector.cols must be strictly increasing")
        d = np.diff(b)
        if not (np.all(d > 0) or np.all(d < 0)):
            raise InvalidInputError(
                "LookAngleTableDetector.tan_across must be strictly monotonic along the array"
            )
        object.__setattr__(self, "cols", c)
        object.__setattr__(self, "tan_along", a)
        object.__setattr__(self, "tan_across", b)

    def tangents(self, col: ArrayLike) -> tuple[F64, F64, F64, F64]:
        x = np.asarray(col, dtype=float)
        cs = self.cols
        k = np.clip(np.searchsorted(cs, x) - 1, 0, cs.size - 2)
        h = cs[k + 1] - cs[k]
        w = x - cs[k]
        sa = (self.tan_along[k + 1] - self.tan_along[k]) / h
        sc = (self.tan_across[k + 1] - self.tan_across[k]) / h
        return self.tan_along[k] + w * sa, self.tan_across[k] + w * sc, sa, sc


DetectorModel = LinearArrayDetector | LookAnglePolynomialDetector | LookAngleTableDetector


def non_monotonic_col(detector: DetectorModel, n_cols: int) -> float | None:
    """The first column of ``[-0.5, n_cols - 0.5]`` where ``tan_across`` stops being strictly
    monotonic (its derivative vanishes or changes sign), or ``None`` if it is monotonic there.

    Sampled at every column edge up to 4097 samples plus the derivative at each sample (a
    polynomial's turning point between samples flips one of the two signs). The inverse
    :func:`col_from_tan_across` needs monotonicity: otherwise two columns see one direction and
    Newton converges to either.
    """
    n = min(int(n_cols) + 1, 4097)
    cols = np.linspace(-0.5, n_cols - 0.5, n)
    _, tc, _, dtc = detector.tangents(cols)
    sign = np.sign(dtc[0]) if np.isfinite(dtc[0]) else 0.0  # the direction at the first column
    bad = (sign * dtc <= 0) | ~np.isfinite(dtc)
    bad[1:] |= sign * np.diff(tc) <= 0
    return float(cols[int(np.flatnonzero(bad)[0])]) if bad.any() else None


def col_from_tan_across(
    detector: DetectorModel,
    tan_across: ArrayLike,
    scale: float = 1.0,
    col_guess: ArrayLike | None = None,
    iterations: int = 8,
) -> F64:
    """Columns ``(N,)`` where ``scale * detector.tan_across(col) == tan_across`` (Newton).

    ``scale`` is the look-angle scale ``1 + s`` of a correction. NaN input gives NaN.
    """
    target = np.atleast_1d(np.asarray(tan_across, dtype=float))
    if col_guess is None:
        _, t0, _, d0 = detector.tangents(np.zeros(1))
        col = (target / scale - t0[0]) / d0[0]
    else:
        col = np.array(np.broadcast_to(np.asarray(col_guess, dtype=float), target.shape))
    for _ in range(iterations):
        _, tc, _, dtc = detector.tangents(col)
        step = (scale * tc - target) / (scale * dtc)
        col = col - step
        if np.all(~np.isfinite(step) | (np.abs(step) < 1e-11)):
            break
    return col

"""Line-time models: the acquisition time of every image row.

Times are float seconds relative to a model-wide epoch (``PushbroomModel.epoch_utc``); readers
choose the epoch near the image so that float64 keeps sub-nanosecond resolution. Rows are in
the internal convention (0-based, pixel centre): row ``r`` is exposed at ``time_from_row(r)``,
and a fractional row interpolates in time (the image is continuous in the along-track direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]

__all__ = ["LinearLineTime", "TabulatedLineTime", "LineTimeModel"]


@dataclass(frozen=True)
class LinearLineTime:
    """``t = time_ref_s + (row - row_ref) * line_period_s``: a constant line rate.

    ``line_period_s`` must be positive (rows increase with time); ``row_ref`` is usually 0.
    """

    time_ref_s: float
    line_period_s: float
    row_ref: float = 0.0

    def __post_init__(self) -> None:
        for name in ("time_ref_s", "line_period_s", "row_ref"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InvalidInputError(f"LinearLineTime.{name} must be finite, got {v}")
            object.__setattr__(self, name, v)
        if self.line_period_s <= 0:
            raise InvalidInputError(
                f"LinearLineTime.line_period_s must be positive, got {self.line_period_s}"
            )

    def time_from_row(self, row: ArrayLike) -> F64:
        """Time (s) of rows ``(N,)``."""
        return self.time_ref_s + (np.asarray(row, dtype=float) - self.row_ref) * self.line_period_s

    def row_from_time(self, time_s: ArrayLike) -> F64:
        """Fractional row of times ``(N,)``."""
        return (
            self.row_ref + (np.asarray(time_s, dtype=float) - self.time_ref_s) / self.line_period_s
        )

    def line_period_at(self, row: ArrayLike) -> F64:
        """d(time)/d(row) in s per row, shape of ``row``."""
        return np.full(np.shape(row), self.line_period_s)

    def shifted(self, row_offset: float) -> LinearLineTime:
        """The same clock for an image whose row 0 is this image's row ``row_offset``."""
        return LinearLineTime(float(self.time_from_row(row_offset)), self.line_period_s, 0.0)


@dataclass(frozen=True)
class TabulatedLineTime:
    """Piecewise-linear time of a table of rows (for line-rate changes within an image).

    ``rows (M,)`` strictly increasing, ``times_s (M,)`` strictly increasing; linear extrapolation
    with the end segments' rates beyond the table.
    """

    rows: F64
    times_s: F64

    def __post_init__(self) -> None:
        rows = np.asarray(self.rows, dtype=float)
        times = np.asarray(self.times_s, dtype=float)
        if rows.ndim != 1 or rows.shape != times.shape or rows.size < 2:
            raise InvalidInputError(
                f"TabulatedLineTime: rows and times_s must be 1-D of equal length >= 2, got {rows.shape} and {times.shape}"
            )
        if not (np.isfinite(rows).all() and np.isfinite(times).all()):
            raise InvalidInputError("TabulatedLineTime: rows and times_s must be finite")
        if np.any(np.diff(rows) <= 0):
            raise InvalidInputError("TabulatedLineTime.rows must be strictly increasing")
        if np.any(np.diff(times) <= 0):
            raise InvalidInputError(
                "TabulatedLineTime.times_s must be strictly increasing (non-monotonic line times)"
            )
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "times_s", times)

    def _interp(self, x: F64, xs: F64, ys: F64) -> F64:
        k = np.clip(np.searchsorted(xs, x) - 1, 0, xs.size - 2)
        w = (x - xs[k]) / (xs[k + 1] - xs[k])
        return ys[k] + w * (ys[k + 1] - ys[k])

    def time_from_row(self, row: ArrayLike) -> F64:
        return self._interp(np.asarray(row, dtype=float), self.rows, self.times_s)

    def row_from_time(self, time_s: ArrayLike) -> F64:
        return self._interp(np.asarray(time_s, dtype=float), self.times_s, self.rows)

    def line_period_at(self, row: ArrayLike) -> F64:
        r = np.asarray(row, dtype=float)
        k = np.clip(np.searchsorted(self.rows, r) - 1, 0, self.rows.size - 2)
        return (self.times_s[k + 1] - self.times_s[k]) / (self.rows[k + 1] - self.rows[k])

    def shifted(self, row_offset: float) -> TabulatedLineTime:
        return TabulatedLineTime(self.rows - row_offset, self.times_s)


LineTimeModel = LinearLineTime | TabulatedLineTime

"""Helpers shared by the physical-model readers: XML fields and UTC times, with located errors.

Every failure raises :class:`~blockgraph.errors.FileFormatError` naming the file and the field
(an element path such as ``Geometric_Data/.../SENSOR_LINE_PERIOD``).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, InvalidInputError

F64 = NDArray[np.float64]
T = TypeVar("T")

__all__ = ["XmlFile", "UtcTime", "parse_utc", "build_or_raise"]

_UTC_RE = re.compile(r"^(\d{4}-\d{2}-\d{2})[T ](\d{2}:\d{2}:\d{2})(\.\d+)?Z?$")


@dataclass(frozen=True)
class UtcTime:
    """A UTC instant as whole seconds since 1970-01-01 plus a fraction, exact to the string's digits."""

    unix_s: int
    fraction_s: float
    text: str

    def seconds_since(self, other: UtcTime) -> float:
        """``self - other`` in seconds (float64; exact to ~1e-12 s for spans of days)."""
        return float(self.unix_s - other.unix_s) + (self.fraction_s - other.fraction_s)

    def midnight(self) -> UtcTime:
        """00:00:00 UTC of the same day."""
        day = self.unix_s - self.unix_s % 86400
        return UtcTime(
            day, 0.0, datetime.fromtimestamp(day, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        )


def parse_utc(text: str | None, path: Path, field: str) -> UtcTime:
    """Parse ``YYYY-MM-DDTHH:MM:SS[.ffffff…][Z]`` (UTC)."""
    s = (text or "").strip()
    m = _UTC_RE.match(s)
    if m is None:
        raise FileFormatError(
            f"expected a UTC time like 2018-12-26T10:48:55.449Z, got {s!r}", path=path, field=field
        )
    try:
        day = datetime.strptime(f"{m.group(1)}T{m.group(2)}", "%Y-%m-%dT%H:%M:%S").replace(
            tzinfo=timezone.utc
        )
    except ValueError as exc:
        raise FileFormatError(f"invalid UTC time {s!r}: {exc}", path=path, field=field) from None
    frac = float("0" + m.group(3)) if m.group(3) else 0.0
    return UtcTime(int(day.timestamp()), frac, s)


class XmlFile:
    """An XML document with required/optional field accessors that raise located errors."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.root = ET.parse(self.path).getroot()
        except ET.ParseError as exc:
            raise FileFormatError(
                f"not well-formed XML: {exc}", path=self.path, line=exc.position[0]
            ) from None
        except OSError as exc:
            raise FileFormatError(f"cannot read file: {exc}", path=self.path) from None

    def node(self, field: str, parent: ET.Element | None = None) -> ET.Element:
        base = self.root if parent is None else parent
        el = base.find(field)
        if el is None:
            raise FileFormatError("required element is missing", path=self.path, field=field)
        return el

    def nodes(
        self, field: str, parent: ET.Element | None = None, minimum: int = 1
    ) -> list[ET.Element]:
        base = self.root if parent is None else parent
        els = base.findall(field)
        if len(els) < minimum:
            raise FileFormatError(
                f"expected at least {minimum} elements, found {len(els)}",
                path=self.path,
                field=field,
            )
        return els

    def has(self, field: str, parent: ET.Element | None = None) -> bool:
        return (self.root if parent is None else parent).find(field) is not None

    def text(self, field: str, parent: ET.Element | None = None) -> str:
        t = (self.node(field, parent).text or "").strip()
        if not t:
            raise FileFormatError("required element is empty", path=self.path, field=field)
        return t

    def floats(self, field: str, parent: ET.Element | None = None, count: int | None = None) -> F64:
        t = self.text(field, parent)
        try:
            vals = np.array([float(v) for v in t.replace(",", " ").split()], dtype=float)
        except ValueError:
            raise FileFormatError(
                f"expected numbers, got {t[:80]!r}", path=self.path, field=field
            ) from None
        if count is not None and vals.size != count:
            raise FileFormatError(
                f"expected {count} numbers, got {vals.size}", path=self.path, field=field
            )
        if not np.isfinite(vals).all():
            raise FileFormatError(
                f"values must be finite, got {t[:80]!r}", path=self.path, field=field
            )
        return vals

    def float(self, field: str, parent: ET.Element | None = None) -> float:
        return float(self.floats(field, parent, count=1)[0])

    def int(self, field: str, parent: ET.Element | None = None) -> int:
        v = self.float(field, parent)
        if v != int(v):
            raise FileFormatError(f"expected an integer, got {v}", path=self.path, field=field)
        return int(v)

    def utc(self, field: str, parent: ET.Element | None = None) -> UtcTime:
        return parse_utc(self.text(field, parent), self.path, field)


def build_or_raise(path: Path, field: str, build: Callable[[], T]) -> T:
    """Run ``build`` and turn an :class:`InvalidInputError` of the model layer into a located file error."""
    try:
        return build()
    except FileFormatError:
        raise
    except InvalidInputError as exc:
        raise FileFormatError(str(exc), path=path, field=field) from None


def check_increasing(times_s: F64, path: Path, field: str) -> None:
    """Raise unless ``times_s`` is strictly increasing (names the first offending sample, 1-based)."""
    bad = np.flatnonzero(np.diff(times_s) <= 0)
    if bad.size:
        k = int(bad[0])
        raise FileFormatError(
            f"times must be strictly increasing: sample {k + 2} ({times_s[k + 1]:.6f} s) is not after sample {k + 1} ({times_s[k]:.6f} s)",
            path=path,
            field=field,
        )


#: an ephemeris position farther than this (m), beyond the cubic's own error on a smooth orbit,
#: from the cubic through its four nearest neighbours is not a sample of a smooth orbit
EPHEMERIS_JUMP_M = 1000.0
#: the Earth's gravitational parameter (m^3/s^2): the orbit's acceleration bounds the cubic's error
_GM_EARTH = 3.986004418e14


def check_smooth_ephemeris(times_s: F64, positions_m: F64, path: Path, field: str) -> None:
    """Raise when an ephemeris position ``positions_m (N, 3)`` (Earth orbit, ECEF m) jumps off the
    orbit its neighbours describe (a corrupted or mistyped sample: before, the adjustment blamed
    the GCPs): each sample against the cubic through the four nearest other samples (N >= 5;
    names the sample, 1-based). The tolerance is ``EPHEMERIS_JUMP_M`` plus three times the cubic's
    error bound on a Keplerian orbit, ``|Π (t_k − t_m)| · r · (GM / r³)² / 24`` (the fourth
    derivative of a circular orbit is ``ω⁴ r``): an end sample extrapolated over sparse samples
    (review: 110 s spacing, 1.3 km) is not taken for a jump; a ×1000 coordinate is."""
    t = np.asarray(times_s, dtype=float)
    x = np.asarray(positions_m, dtype=float).reshape(-1, 3)
    n = t.size
    if n < 5:
        return
    # (times strictly increasing, checked before): the 4 neighbours by index, 2 on each side where
    # there are, all vectorised
    k = np.arange(n)
    lo = np.clip(k - 2, 0, n - 5)
    near = lo[:, None] + np.arange(5)[None, :]
    near = np.where(near >= k[:, None], near + 1, near)[:, :4]  # skip k itself (at most lo + 4)
    tt = t[near] - t[:, None]  # (n, 4)
    w = np.ones((n, 4))
    for q in range(4):
        for m in range(4):
            if m != q:
                w[:, q] *= -tt[:, m] / (tt[:, q] - tt[:, m])
    off = np.linalg.norm(np.einsum("kq,kqa->ka", w, x[near]) - x, axis=1)
    r = np.maximum(np.median(np.linalg.norm(x[near], axis=2), axis=1), 1.0)
    tol = EPHEMERIS_JUMP_M + 3.0 * np.abs(np.prod(tt, axis=1)) * r * (_GM_EARTH / r**3) ** 2 / 24.0
    bad = np.flatnonzero(~(off <= tol))
    if bad.size:  # the worst one: a jump also pulls its neighbours' cubics off
        q = int(bad[np.argmax(off[bad] / tol[bad])])
        raise FileFormatError(
            f"ephemeris sample {q + 1} ({t[q]:.6f} s) lies {off[q]:.4g} m off the orbit of its neighbours "
            f"(a smooth orbit: under {tol[q]:.4g} m here): a corrupted or mistyped position",
            path=path,
            field=field,
        )


def check_unit_quaternions(q: F64, path: Path, field: str, tol: float = 1e-6) -> None:
    """Raise unless every row of ``q (M,4)`` has unit norm within ``tol``."""
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > tol)
    if bad.size:
        k = int(bad[0])
        raise FileFormatError(
            f"quaternion {k + 1} is not normalised: |q| = {norms[k]:.9f}, expected 1 within {tol}",
            path=path,
            field=field,
        )


def check_covers(
    span_s: tuple[float, float], need_s: tuple[float, float], path: Path, field: str, what: str
) -> None:
    """Raise unless the sample span covers the times of the image's first and last row centres."""
    if not (span_s[0] <= need_s[0] and need_s[1] <= span_s[1]):
        raise FileFormatError(
            f"{what} samples span [{span_s[0]:.6f}, {span_s[1]:.6f}] s but the image needs [{need_s[0]:.6f}, {need_s[1]:.6f}] s (relative to the first line)",
            path=path,
            field=field,
        )

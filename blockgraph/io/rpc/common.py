"""Shared pieces of the RPC readers: number parsing with locations, field collection, model building.

Every reader turns vendor text into :class:`RpcFields` — canonical RPC00B fields (GDAL names:
``LINE_OFF``, ``SAMP_NUM_COEFF`` …) each remembering the vendor field name and line it came
from — and calls :meth:`RpcFields.build`, which checks presence, finiteness, non-zero scales and
coefficient counts and raises :class:`~blockgraph.errors.FileFormatError` naming the file, the
vendor field, the line (when the format has lines) and what was expected versus found.

Pixel conventions are converted here and only here (see :mod:`blockgraph.frames.pixel`): a
reader passes the offset to *add* to vendor image coordinates (``-1`` for DIMAP v1/v2), which
shifts ``SAMP_OFF``/``LINE_OFF``. Because the optional image→ground RFM shares the same
normalisation, shifting the offsets converts it too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import FileFormatError, InvalidInputError, UnsupportedFormatError
from blockgraph.sensors.rpc.model import MONOMIAL_EXPONENTS, RpcInverse, RpcModel

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

__all__ = [
    "SCALAR_KEYS",
    "COEFF_KEYS",
    "INVERSE_KEYS",
    "RpcFields",
    "parse_float",
    "parse_coeff_tokens",
    "read_text",
    "model_name",
    "rpc00a_to_rpc00b",
]

#: Canonical scalar fields (GDAL RPC metadata names), in the order GDAL writes them.
SCALAR_KEYS: tuple[str, ...] = (
    "LINE_OFF", "SAMP_OFF", "LAT_OFF", "LONG_OFF", "HEIGHT_OFF",
    "LINE_SCALE", "SAMP_SCALE", "LAT_SCALE", "LONG_SCALE", "HEIGHT_SCALE",
)  # fmt: skip
#: Canonical ground→image coefficient fields (20 each, RPC00B order).
COEFF_KEYS: tuple[str, ...] = (
    "LINE_NUM_COEFF",
    "LINE_DEN_COEFF",
    "SAMP_NUM_COEFF",
    "SAMP_DEN_COEFF",
)
#: Canonical image→ground coefficient fields (optional; ``(col_n, row_n, H)`` monomials).
INVERSE_KEYS: tuple[str, ...] = ("LON_NUM_COEFF", "LON_DEN_COEFF", "LAT_NUM_COEFF", "LAT_DEN_COEFF")
_OPTIONAL_SCALARS = ("ERR_BIAS", "ERR_RAND")

# RPC00A monomial order (NITF STDI-0002): 1 L P H LP LH PH LPH L² P² H² L³ L²P L²H LP² P³ P²H LH² PH² H³.
_RPC00A_EXPONENTS: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1),
    (2, 0, 0), (0, 2, 0), (0, 0, 2), (3, 0, 0), (2, 1, 0), (2, 0, 1), (1, 2, 0), (0, 3, 0),
    (0, 2, 1), (1, 0, 2), (0, 1, 2), (0, 0, 3),
)  # fmt: skip
#: ``b = a[_A_TO_B]`` turns RPC00A-ordered coefficients ``a`` into RPC00B order.
_A_TO_B = np.array([_RPC00A_EXPONENTS.index(e) for e in MONOMIAL_EXPONENTS])


def rpc00a_to_rpc00b(coeffs: F64) -> F64:
    """Reorder 20 RPC00A coefficients into the RPC00B order used by :class:`RpcModel`."""
    return np.asarray(coeffs, dtype=float)[_A_TO_B]


def _short(text: str, n: int = 40) -> str:
    return repr(text if len(text) <= n else text[:n] + "…")


def parse_float(text: str, *, path: Path, field: str, line: int | None = None) -> float:
    """Parse one finite number; vendor unit suffixes (``+005124.00 pixels``) are allowed.

    Raises :class:`FileFormatError` naming ``field`` (and ``line``) for non-numbers, NaN or inf.
    """
    tokens = text.split()
    if not tokens:
        raise FileFormatError(
            "expected a number, got an empty value", path=path, line=line, field=field
        )
    if len(tokens) > 2 or (len(tokens) == 2 and not tokens[1].isalpha()):
        raise FileFormatError(
            f"expected one number (optionally with a unit), got {_short(text)}",
            path=path,
            line=line,
            field=field,
        )
    try:
        value = float(tokens[0])
    except ValueError:
        raise FileFormatError(
            f"expected a number, got {_short(tokens[0])}", path=path, line=line, field=field
        ) from None
    if not math.isfinite(value):
        raise FileFormatError(
            f"expected a finite number, got {tokens[0]!r}", path=path, line=line, field=field
        )
    return value


def parse_coeff_tokens(
    tokens: Sequence[str], *, path: Path, field: str, line: int | None = None, count: int = 20
) -> F64:
    """Parse exactly ``count`` finite numbers (a coefficient list); errors name ``field``/``line``."""
    if len(tokens) != count:
        raise FileFormatError(
            f"expected {count} coefficients, got {len(tokens)}", path=path, line=line, field=field
        )
    out = np.empty(count)
    for k, tok in enumerate(tokens):
        try:
            out[k] = float(tok)
        except ValueError:
            raise FileFormatError(
                f"coefficient {k + 1} of {count}: expected a number, got {_short(tok)}",
                path=path,
                line=line,
                field=field,
            ) from None
        if not math.isfinite(out[k]):
            raise FileFormatError(
                f"coefficient {k + 1} of {count}: expected a finite number, got {tok!r}",
                path=path,
                line=line,
                field=field,
            )
    return out


def read_text(path: Path) -> str:
    """Read a small text metadata file; empty or binary files raise with the file named."""
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise FileFormatError("is a folder, not a file (expected an RPC file)", path=path) from None
    except OSError as exc:
        raise FileFormatError(f"cannot read file: {exc.strerror or exc}", path=path) from None
    if not data.strip():
        raise FileFormatError("empty file: expected RPC metadata", path=path)
    if b"\x00" in data[:4096]:
        raise UnsupportedFormatError(
            "binary content (NUL bytes): expected a text RPC file", path=path
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def model_name(path: Path) -> str:
    """The model name: the file stem without a trailing ``_RPC``/``_rpc`` (``foo_RPC.TXT`` → ``foo``)."""
    stem = path.stem
    if stem.lower().endswith("_rpc") and len(stem) > 4:
        stem = stem[:-4]
    return stem


@dataclass(frozen=True)
class _Value:
    value: float | F64
    field: str  # the vendor's field name, for messages
    line: int | None


class RpcFields:
    """Collects canonical RPC fields read from one file, with where each came from.

    A reader calls :meth:`scalar` / :meth:`coeffs` as it meets vendor fields (duplicates are
    rejected), then :meth:`build`.
    """

    def __init__(self, path: Path, format_label: str) -> None:
        self.path = path
        self.format_label = format_label
        self._values: dict[str, _Value] = {}

    def __contains__(self, key: str) -> bool:
        return key in self._values

    def _put(self, key: str, value: float | F64, field: str, line: int | None) -> None:
        if key in self._values:
            prev = self._values[key]
            where = f" (first at line {prev.line})" if prev.line is not None else ""
            raise FileFormatError(
                f"duplicated field{where}: expected it once", path=self.path, line=line, field=field
            )
        self._values[key] = _Value(value, field, line)

    def scalar(self, key: str, text: str, *, field: str, line: int | None = None) -> None:
        self._put(key, parse_float(text, path=self.path, field=field, line=line), field, line)

    def scalar_value(self, key: str, value: float, *, field: str, line: int | None = None) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise FileFormatError(
                f"expected a number, got {type(value).__name__} {value!r:.40}",
                path=self.path,
                line=line,
                field=field,
            )
        if not math.isfinite(value):
            raise FileFormatError(
                f"expected a finite number, got {value!r}", path=self.path, line=line, field=field
            )
        self._put(key, float(value), field, line)

    def coeffs(
        self, key: str, tokens: Sequence[str], *, field: str, line: int | None = None
    ) -> None:
        self._put(
            key, parse_coeff_tokens(tokens, path=self.path, field=field, line=line), field, line
        )

    def coeff_array(self, key: str, values: F64, *, field: str, line: int | None = None) -> None:
        self._put(key, np.asarray(values, dtype=float), field, line)

    def _get(self, key: str, vendor_names: dict[str, str]) -> _Value:
        v = self._values.get(key)
        if v is None:
            raise FileFormatError(
                f"missing required field: every {self.format_label} RPC file must define it",
                path=self.path,
                field=vendor_names.get(key, key),
            )
        return v

    def build(
        self,
        *,
        vendor_names: dict[str, str],
        pixel_offset: float = 0.0,
        name: str | None = None,
        require_inverse: bool = False,
    ) -> RpcModel:
        """Validate and build the :class:`RpcModel` (internal pixel convention).

        ``vendor_names`` maps canonical keys to the vendor's field names (for "missing" messages);
        ``pixel_offset`` is added to the vendor's ``SAMP_OFF``/``LINE_OFF``.
        """
        s = {k: float(self._get(k, vendor_names).value) for k in SCALAR_KEYS}
        for k in SCALAR_KEYS:
            if k.endswith("SCALE") and s[k] == 0.0:
                v = self._values[k]
                raise FileFormatError(
                    "expected a non-zero scale, got 0", path=self.path, line=v.line, field=v.field
                )
        if abs(s["LAT_OFF"]) > 90:
            v = self._values["LAT_OFF"]
            raise FileFormatError(
                f"expected a latitude in [-90, 90], got {s['LAT_OFF']}",
                path=self.path,
                line=v.line,
                field=v.field,
            )
        c = {}
        for k in COEFF_KEYS:
            v = self._get(k, vendor_names)
            arr = np.asarray(v.value, dtype=float)
            if arr.shape != (20,):
                raise FileFormatError(
                    f"expected 20 coefficients, got {arr.size}",
                    path=self.path,
                    line=v.line,
                    field=v.field,
                )
            c[k] = arr
        for k in ("LINE_DEN_COEFF", "SAMP_DEN_COEFF"):
            if not np.any(c[k]):
                v = self._values[k]
                raise FileFormatError(
                    "expected a denominator with a non-zero coefficient, got all zeros",
                    path=self.path,
                    line=v.line,
                    field=v.field,
                )
        inverse = None
        present = [k for k in INVERSE_KEYS if k in self._values]
        if present or require_inverse:
            inv = {
                k: np.asarray(self._get(k, vendor_names).value, dtype=float) for k in INVERSE_KEYS
            }
            for k in ("LON_DEN_COEFF", "LAT_DEN_COEFF"):
                if not np.any(inv[k]):
                    v = self._values[k]
                    raise FileFormatError(
                        "expected a denominator with a non-zero coefficient, got all zeros",
                        path=self.path,
                        line=v.line,
                        field=v.field,
                    )
            inverse = RpcInverse(
                lon_num=inv["LON_NUM_COEFF"],
                lon_den=inv["LON_DEN_COEFF"],
                lat_num=inv["LAT_NUM_COEFF"],
                lat_den=inv["LAT_DEN_COEFF"],
            )
        errs: dict[str, float | None] = {}
        for k in _OPTIONAL_SCALARS:
            opt = self._values.get(k)
            # GDAL writes -1 for "unknown"; RPC00B errors are non-negative metres.
            errs[k] = float(opt.value) if opt is not None and float(opt.value) >= 0 else None
        try:
            return RpcModel(
                col_num=c["SAMP_NUM_COEFF"],
                col_den=c["SAMP_DEN_COEFF"],
                row_num=c["LINE_NUM_COEFF"],
                row_den=c["LINE_DEN_COEFF"],
                lon_off=s["LONG_OFF"],
                lon_scale=s["LONG_SCALE"],
                lat_off=s["LAT_OFF"],
                lat_scale=s["LAT_SCALE"],
                h_off=s["HEIGHT_OFF"],
                h_scale=s["HEIGHT_SCALE"],
                col_off=s["SAMP_OFF"] + pixel_offset,
                col_scale=s["SAMP_SCALE"],
                row_off=s["LINE_OFF"] + pixel_offset,
                row_scale=s["LINE_SCALE"],
                inverse=inverse,
                err_bias_m=errs["ERR_BIAS"],
                err_rand_m=errs["ERR_RAND"],
                name=model_name(self.path) if name is None else name,
            )
        except InvalidInputError as exc:  # a backstop: the checks above should have caught it
            raise FileFormatError(
                f"invalid {self.format_label} RPC: {exc}", path=self.path
            ) from None

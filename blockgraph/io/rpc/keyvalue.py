"""``KEY: value`` RPC text formats: GDAL ``*_RPC.TXT``, GeoEye/IKONOS ``*_rpc.txt``, OSSIM ``.geom``.

**RPC text** (GDAL ``_RPC.TXT``, Planet/SkySat, GeoEye/IKONOS ``_rpc.txt``): one ``KEY: value``
per line, an optional unit after the value (``LINE_OFF: +005124.00 pixels``), coefficients as
``LINE_NUM_COEFF_1`` … ``_20``; ``ERR_BIAS``/``ERR_RAND`` optional. The "extended IKONOS"
image→ground coefficients ``LON_NUM_COEFF_n`` … ``LAT_DEN_COEFF_n`` (written by rpcm and by
:func:`blockgraph.io.write_rpc_txt`) are read into :class:`~blockgraph.sensors.rpc.model.RpcInverse`.
Pixel convention: 0-based, pixel centre — the internal one, so no shift.

**OSSIM keyword list** (``.geom``, ``ossimRpcModel``/``ossimPleiadesModel``): lower-case keys
``line_off`` … ``height_scale``, ``line_num_coeff_00`` … ``_19``, ``polynomial_format`` ``B``
(RPC00B order) or ``A`` (RPC00A, reordered here), ``bias_error``/``rand_error``. Pixel
convention: 0-based, pixel centre (checked: the Ventoux ``.geom`` equals the DIMAP XML minus 1).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from blockgraph.errors import FileFormatError
from blockgraph.io.rpc.common import (
    COEFF_KEYS,
    INVERSE_KEYS,
    SCALAR_KEYS,
    RpcFields,
    parse_float,
    read_text,
    rpc00a_to_rpc00b,
)
from blockgraph.sensors.rpc.model import RpcModel

logger = logging.getLogger(__name__)

__all__ = ["read_rpc_txt", "read_ossim_geom", "split_key_value_lines"]

_COEFF_RE = re.compile(r"^(LINE|SAMP|LON|LAT)_(NUM|DEN)_COEFF_(\d+)$")
_GEOM_COEFF_RE = re.compile(r"^(line|samp)_(num|den)_coeff_(\d+)$")


def split_key_value_lines(text: str, path: Path) -> list[tuple[str, str, int]]:
    """``(key, value, line_number)`` for every non-blank line; a line without ``:`` is an error."""
    out = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise FileFormatError(
                f"expected 'KEY: value', got {line[:60]!r}", path=path, line=lineno
            )
        out.append((key.strip(), value.strip(), lineno))
    return out


def _collect_indexed(
    fields: RpcFields,
    indexed: dict[str, dict[int, tuple[str, int, str]]],
    prefixes: tuple[str, ...],
    first: int,
    fmt: str,
    reorder_a: bool = False,
) -> None:
    """Check indices ``first`` … ``first+19`` of each prefix and store them as coefficient arrays."""
    path = fields.path
    for prefix in prefixes:
        got = indexed.get(prefix, {})
        for idx, (_, lineno, key) in sorted(got.items()):
            if not first <= idx < first + 20:
                raise FileFormatError(
                    f"coefficient index {idx} out of range: expected {first}..{first + 19} (20 coefficients)",
                    path=path, line=lineno, field=key,
                )  # fmt: skip
        vals = np.empty(20)
        for k in range(20):
            entry = got.get(first + k)
            if entry is None:
                raise FileFormatError(
                    f"missing coefficient: expected 20 coefficients {fmt.format(prefix, first)}..{fmt.format(prefix, first + 19)}, got {len(got)}",
                    path=path, field=fmt.format(prefix, first + k),
                )  # fmt: skip
            text, lineno, key = entry
            vals[k] = parse_float(text, path=path, field=key, line=lineno)
        first_line = min(v[1] for v in got.values())
        canon = (
            prefix.upper() + "_COEFF" if not prefix.upper().endswith("COEFF") else prefix.upper()
        )
        fields.coeff_array(
            canon,
            rpc00a_to_rpc00b(vals) if reorder_a else vals,
            field=fmt.format(prefix, first).rsplit("_", 1)[0],
            line=first_line,
        )


def read_rpc_txt(path: Path, text: str | None = None) -> RpcModel:
    """Read a GDAL/GeoEye/IKONOS/Planet ``KEY: value`` RPC text file (0-based pixel centres)."""
    text = read_text(path) if text is None else text
    fields = RpcFields(path, "RPC text")
    indexed: dict[str, dict[int, tuple[str, int, str]]] = {}
    for key, value, lineno in split_key_value_lines(text, path):
        ukey = re.sub(r"[^A-Z0-9_]", "", key.upper())
        m = _COEFF_RE.match(ukey)
        if m:
            prefix = f"{m.group(1)}_{m.group(2)}"
            idx = int(m.group(3))
            slot = indexed.setdefault(prefix, {})
            if idx in slot:
                raise FileFormatError(
                    f"duplicated field (first at line {slot[idx][1]}): expected it once",
                    path=path,
                    line=lineno,
                    field=key,
                )
            slot[idx] = (value, lineno, key)
        elif ukey in SCALAR_KEYS or ukey in ("ERR_BIAS", "ERR_RAND"):
            fields.scalar(ukey, value, field=key, line=lineno)
        else:
            logger.debug("%s line %d: ignoring key %r", path, lineno, key)
    if not indexed and not any(k in fields for k in SCALAR_KEYS):
        raise FileFormatError(
            "no RPC keys found: expected LINE_OFF, SAMP_OFF, … and LINE_NUM_COEFF_1..20", path=path
        )
    prefixes = tuple(k.rsplit("_", 1)[0] for k in COEFF_KEYS)
    inv_prefixes = tuple(k.rsplit("_", 1)[0] for k in INVERSE_KEYS)
    _collect_indexed(fields, indexed, prefixes, 1, "{}_COEFF_{}")
    if any(p in indexed for p in inv_prefixes):
        _collect_indexed(fields, indexed, inv_prefixes, 1, "{}_COEFF_{}")
    return fields.build(vendor_names={k: k for k in SCALAR_KEYS})


_GEOM_SCALARS = {
    "line_off": "LINE_OFF", "samp_off": "SAMP_OFF", "lat_off": "LAT_OFF", "long_off": "LONG_OFF",
    "height_off": "HEIGHT_OFF", "line_scale": "LINE_SCALE", "samp_scale": "SAMP_SCALE",
    "lat_scale": "LAT_SCALE", "long_scale": "LONG_SCALE", "height_scale": "HEIGHT_SCALE",
    "bias_error": "ERR_BIAS", "rand_error": "ERR_RAND",
}  # fmt: skip


def read_ossim_geom(path: Path, text: str | None = None) -> RpcModel:
    """Read an OSSIM keyword-list ``.geom`` RPC (0-based pixel centres; RPC00A or RPC00B order)."""
    text = read_text(path) if text is None else text
    fields = RpcFields(path, "OSSIM geom")
    indexed: dict[str, dict[int, tuple[str, int, str]]] = {}
    seen: dict[str, int] = {}
    poly_format: tuple[str, int | None] = ("B", None)
    for key, value, lineno in split_key_value_lines(text, path):
        if key in seen:
            raise FileFormatError(
                f"duplicated key (first at line {seen[key]}): expected it once",
                path=path,
                line=lineno,
                field=key,
            )
        seen[key] = lineno
        m = _GEOM_COEFF_RE.match(key)
        if m:
            indexed.setdefault(f"{m.group(1)}_{m.group(2)}", {})[int(m.group(3))] = (
                value,
                lineno,
                key,
            )
        elif key in _GEOM_SCALARS:
            fields.scalar(_GEOM_SCALARS[key], value, field=key, line=lineno)
        elif key == "polynomial_format":
            poly_format = (value.strip().upper(), lineno)
    if poly_format[0] not in ("A", "B"):
        raise FileFormatError(
            f"expected 'A' (RPC00A) or 'B' (RPC00B), got {poly_format[0]!r}",
            path=path,
            line=poly_format[1],
            field="polynomial_format",
        )
    for k in ("line_num", "line_den", "samp_num", "samp_den"):
        indexed.setdefault(k, {})
    # Map lower-case prefixes to canonical names via _collect_indexed's upper-casing.
    _collect_indexed(
        fields,
        indexed,
        ("line_num", "line_den", "samp_num", "samp_den"),
        0,
        "{}_coeff_{:02d}",
        reorder_a=poly_format[0] == "A",
    )
    vendor = {v: k for k, v in _GEOM_SCALARS.items()}
    return fields.build(vendor_names=vendor)

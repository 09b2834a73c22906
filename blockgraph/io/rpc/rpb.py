"""DigitalGlobe/Maxar ``.RPB`` files (ODL-like ``key = value;`` with an ``IMAGE`` group).

::

    satId = "WV02";
    bandId = "P";
    SpecId = "RPC00B";
    BEGIN_GROUP = IMAGE
        errBias = 5.36;
        lineOffset = 11247;
        ...
        lineNumCoef = (
            +1.000000e-03,
            ...
            -2.3e-08);
    END_GROUP = IMAGE
    END;

Pixel convention: 0-based, pixel centre (the internal one; GDAL and rpcm read it unshifted).
``SpecId = "RPC00A"`` coefficient lists are reordered to RPC00B.
"""

from __future__ import annotations

import logging
from pathlib import Path

from blockgraph.errors import FileFormatError
from blockgraph.io.rpc.common import RpcFields, parse_coeff_tokens, read_text, rpc00a_to_rpc00b
from blockgraph.sensors.rpc.model import RpcModel

logger = logging.getLogger(__name__)

__all__ = ["read_rpb", "RPB_FIELDS"]

#: RPB field name (in group IMAGE) → canonical RPC field.
RPB_FIELDS: dict[str, str] = {
    "errBias": "ERR_BIAS", "errRand": "ERR_RAND",
    "lineOffset": "LINE_OFF", "sampOffset": "SAMP_OFF", "latOffset": "LAT_OFF",
    "longOffset": "LONG_OFF", "heightOffset": "HEIGHT_OFF",
    "lineScale": "LINE_SCALE", "sampScale": "SAMP_SCALE", "latScale": "LAT_SCALE",
    "longScale": "LONG_SCALE", "heightScale": "HEIGHT_SCALE",
    "lineNumCoef": "LINE_NUM_COEFF", "lineDenCoef": "LINE_DEN_COEFF",
    "sampNumCoef": "SAMP_NUM_COEFF", "sampDenCoef": "SAMP_DEN_COEFF",
}  # fmt: skip
_BY_LOWER = {k.lower(): k for k in RPB_FIELDS}


def _statements(text: str, path: Path) -> list[tuple[str, str, int, str | None]]:
    """``(key, raw value, line, group)`` for each ``key = value;`` statement (lists joined)."""
    out: list[tuple[str, str, int, str | None]] = []
    group: str | None = None
    pending: tuple[str, int, list[str]] | None = None  # an open "(" list
    ended = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if ended:
            raise FileFormatError(f"content after END: got {line[:40]!r}", path=path, line=lineno)
        if pending is not None:
            key, start, parts = pending
            parts.append(line)
            if ")" in line:
                out.append((key, " ".join(parts), start, group))
                pending = None
            continue
        if line.rstrip(";").strip().upper() == "END":
            ended = True
            continue
        key, sep, value = line.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise FileFormatError(
                f"expected 'key = value;', got {line[:60]!r}", path=path, line=lineno
            )
        if key.upper() == "BEGIN_GROUP":
            if group is not None:
                raise FileFormatError(
                    f"nested group {value!r} inside {group!r}: expected END_GROUP first",
                    path=path,
                    line=lineno,
                    field=key,
                )
            group = value.rstrip(";").strip()
            continue
        if key.upper() == "END_GROUP":
            if group is None or value.rstrip(";").strip() != group:
                raise FileFormatError(
                    f"END_GROUP = {value!r} does not close group {group!r}",
                    path=path,
                    line=lineno,
                    field=key,
                )
            group = None
            continue
        if value.startswith("(") and ")" not in value:
            pending = (key, lineno, [value])
            continue
        out.append((key, value, lineno, group))
    if pending is not None:
        raise FileFormatError(
            "unterminated coefficient list: expected ')' before the end of the file",
            path=path,
            line=pending[1],
            field=f"{group}.{pending[0]}" if group else pending[0],
        )
    if group is not None:
        raise FileFormatError(
            f"group {group!r} is not closed: expected END_GROUP = {group}", path=path
        )
    return out


def read_rpb(path: Path, text: str | None = None) -> RpcModel:
    """Read a DigitalGlobe ``.RPB`` file (0-based pixel centres)."""
    text = read_text(path) if text is None else text
    fields = RpcFields(path, "RPB")
    spec: tuple[str, int | None] = ("RPC00B", None)
    lists: list[tuple[str, str, str, int]] = []
    seen: dict[str, int] = {}
    for key, value, lineno, group in _statements(text, path):
        qual = f"{group}.{key}" if group else key
        if qual.lower() in seen:
            raise FileFormatError(
                f"duplicated field (first at line {seen[qual.lower()]}): expected it once",
                path=path,
                line=lineno,
                field=qual,
            )
        seen[qual.lower()] = lineno
        value = value.strip()
        if value.endswith(";"):
            value = value[:-1].strip()
        if group is None:
            if key.lower() == "specid":
                spec = (value.strip('"').strip().upper(), lineno)
            continue
        if group.upper() != "IMAGE":
            continue
        name = _BY_LOWER.get(key.lower())
        if name is None:
            logger.debug("%s line %d: ignoring RPB field %s", path, lineno, qual)
            continue
        canon = RPB_FIELDS[name]
        if canon.endswith("COEFF"):
            if not (value.startswith("(") and value.endswith(")")):
                raise FileFormatError(
                    f"expected a '( c1, c2, … )' list of 20 coefficients, got {value[:40]!r}",
                    path=path,
                    line=lineno,
                    field=qual,
                )
            lists.append((canon, value[1:-1], qual, lineno))
        else:
            fields.scalar(canon, value, field=qual, line=lineno)
    if spec[0] not in ("RPC00A", "RPC00B"):
        raise FileFormatError(
            f'expected "RPC00B" or "RPC00A", got {spec[0]!r}',
            path=path,
            line=spec[1],
            field="SpecId",
        )
    for canon, body, qual, lineno in lists:
        tokens = [t for t in body.replace(",", " ").split()]
        coeffs = parse_coeff_tokens(tokens, path=path, field=qual, line=lineno)
        fields.coeff_array(
            canon,
            rpc00a_to_rpc00b(coeffs) if spec[0] == "RPC00A" else coeffs,
            field=qual,
            line=lineno,
        )
    vendor = {v: f"IMAGE.{k}" for k, v in RPB_FIELDS.items()}
    return fields.build(vendor_names=vendor)

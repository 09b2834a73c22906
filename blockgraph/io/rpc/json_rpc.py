"""JSON RPCs: the IARPA/DFC2019 Sat-NeRF style (rpcm ``RPCModel.__dict__``) and GDAL-tag dicts.

Accepted layouts (the RPC object may be the top level or under ``"rpc"``):

* rpcm style (Sat-NeRF, JAX_068_001_RGB.json): ``row_offset``, ``col_offset``, ``lat_offset``,
  ``lon_offset``, ``alt_offset``, the matching ``*_scale``, and 20-element lists ``row_num``,
  ``row_den``, ``col_num``, ``col_den``; optional ``lon_num``/``lon_den``/``lat_num``/``lat_den``
  (image→ground, ``(col_n, row_n, H)`` monomials as in rpcm).
* GDAL tag style: ``LINE_OFF`` … ``HEIGHT_SCALE`` and ``LINE_NUM_COEFF`` … as lists or
  space-separated strings.

Pixel convention: rpcm's, 0-based pixel centre — no shift. Duplicate keys are rejected.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io.rpc.common import (
    COEFF_KEYS,
    INVERSE_KEYS,
    SCALAR_KEYS,
    RpcFields,
    parse_coeff_tokens,
)
from blockgraph.sensors.rpc.model import RpcModel

__all__ = ["read_json_rpc", "RPCM_JSON_FIELDS"]

#: rpcm/Sat-NeRF key → canonical field.
RPCM_JSON_FIELDS: dict[str, str] = {
    "row_offset": "LINE_OFF", "col_offset": "SAMP_OFF", "lat_offset": "LAT_OFF",
    "lon_offset": "LONG_OFF", "alt_offset": "HEIGHT_OFF",
    "row_scale": "LINE_SCALE", "col_scale": "SAMP_SCALE", "lat_scale": "LAT_SCALE",
    "lon_scale": "LONG_SCALE", "alt_scale": "HEIGHT_SCALE",
    "row_num": "LINE_NUM_COEFF", "row_den": "LINE_DEN_COEFF",
    "col_num": "SAMP_NUM_COEFF", "col_den": "SAMP_DEN_COEFF",
    "lon_num": "LON_NUM_COEFF", "lon_den": "LON_DEN_COEFF",
    "lat_num": "LAT_NUM_COEFF", "lat_den": "LAT_DEN_COEFF",
}  # fmt: skip
_GDAL_JSON_FIELDS = {
    k: k for k in SCALAR_KEYS + COEFF_KEYS + INVERSE_KEYS + ("ERR_BIAS", "ERR_RAND")
}


def _no_duplicates(path: Path) -> Callable[[list[tuple[str, Any]]], dict[str, Any]]:
    """A ``json`` ``object_pairs_hook`` that rejects duplicated keys."""

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                raise FileFormatError("duplicated JSON key: expected it once", path=path, field=k)
            out[k] = v
        return out

    return hook


def _coeff_tokens(value: Any, path: Path, field: str) -> list[str]:
    if isinstance(value, str):
        return value.split()
    if isinstance(value, list):
        toks = []
        for k, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise FileFormatError(
                    f"coefficient {k + 1}: expected a number, got {type(v).__name__} {v!r:.40}",
                    path=path,
                    field=field,
                )
            toks.append(repr(float(v)))
        return toks
    raise FileFormatError(
        f"expected a list of 20 numbers, got {type(value).__name__}", path=path, field=field
    )


def read_json_rpc(text: str, path: Path) -> RpcModel:
    """Read a JSON RPC (0-based pixel centres)."""
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates(path))
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            f"malformed JSON: {exc.msg} (column {exc.colno})", path=path, line=exc.lineno
        ) from None
    if not isinstance(doc, dict):
        raise UnsupportedFormatError(
            f"expected a JSON object with RPC keys, got a {type(doc).__name__}", path=path
        )
    obj = doc.get("rpc", doc)
    prefix = "rpc." if "rpc" in doc else ""
    if not isinstance(obj, dict):
        raise FileFormatError(
            f"expected an object, got {type(obj).__name__}", path=path, field="rpc"
        )
    table = _GDAL_JSON_FIELDS if "LINE_OFF" in obj or "LINE_NUM_COEFF" in obj else RPCM_JSON_FIELDS
    if not any(k in obj for k in table):
        raise UnsupportedFormatError(
            "JSON without RPC keys: expected an object (top level or under 'rpc') with row_offset/col_num/… (rpcm) or LINE_OFF/LINE_NUM_COEFF/… (GDAL)",
            path=path,
        )
    fields = RpcFields(path, "JSON")
    for key, canon in table.items():
        if key not in obj:
            continue
        value, fname = obj[key], prefix + key
        if canon.endswith("COEFF"):
            fields.coeff_array(
                canon,
                parse_coeff_tokens(_coeff_tokens(value, path, fname), path=path, field=fname),
                field=fname,
            )
        elif isinstance(value, str):
            fields.scalar(canon, value, field=fname)
        else:
            fields.scalar_value(canon, value, field=fname)
    vendor = {v: prefix + k for k, v in table.items()}
    return fields.build(vendor_names=vendor)

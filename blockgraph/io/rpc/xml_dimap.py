"""Airbus/CNES DIMAP RPC XML: Pleiades, SPOT 6/7 (v1, v2) and Pleiades Neo (v3).

=======  ===============================  =================================  =============
version  ground→image (kept as RpcModel)  image→ground (kept as RpcInverse)  pixel offset
=======  ===============================  =================================  =============
v1       ``Global_RFM/Inverse_Model``     ``Global_RFM/Direct_Model``        −1
         ``F_COL``, ``F_ROW``: 40 numbers ``F_LON``, ``F_LAT``
         (20 numerator, 20 denominator);  normalisation ``RFM_Validity``
         ``Lon|Lat|Alt|Col|Row/A`` = scale, ``…/B`` = offset
v2       ``Global_RFM/Inverse_Model``     ``Global_RFM/Direct_Model``        −1
         ``SAMP_NUM_COEFF_1..20`` …       ``SAMP_*`` = lon, ``LINE_*`` = lat
v3       ``GroundtoImage_Values``         ``ImagetoGround_Values``           0
         ``SAMP_NUM_COEFF_1..20`` …       ``LON_NUM_COEFF_1..20`` …
=======  ===============================  =================================  =============

Monomial order is RPC00B in all three (for the image→ground RFM with ``(col_n, row_n, H)`` in
place of ``(L, P, H)``), checked against the CNES localisation grid and rpcm. Both RFMs share
one normalisation, so the pixel shift is applied once, to ``SAMP_OFF``/``LINE_OFF``.

Pixel conventions: DIMAP v1/v2 put the first pixel centre at (1, 1) — shifted by −1 here
(rpcm, GDAL and shareloc do the same). Pleiades Neo (v3) puts it at (0, 0) (Airbus support,
GDAL issue #5716; rpcm ≥ 1.5 applies no shift) — shareloc differs by 0.5 px for v3.

``ERR_BIAS_ROW``/``ERR_BIAS_COL`` and ``MODEL_PRECISION_*`` are fit residuals in pixels/degrees,
not RPC00B ``ERR_BIAS``/``ERR_RAND`` (metres), so they are not stored in the model. The
``Inverse_Model_Validity_Domain`` box is not used either (SPOT 6 files swap lon and lat in it).
"""

from __future__ import annotations

import re
from enum import Enum
from pathlib import Path

import numpy as np

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io.rpc.common import RpcFields, parse_coeff_tokens
from blockgraph.io.rpc.xmltree import XmlNode
from blockgraph.sensors.rpc.model import RpcModel

__all__ = ["DimapVersion", "dimap_version", "read_dimap"]


class DimapVersion(Enum):
    V1 = 1  #: ``PHR_Dimap_Document`` (DIMAP_PHR 1.x), e.g. the Pleiades physical-model files
    V2 = 2  #: ``Dimap_Document``, METADATA_FORMAT 2.x: Pleiades 1A/1B, SPOT 6/7
    V3 = 3  #: ``Dimap_Document``, METADATA_FORMAT 3.x: Pleiades Neo


_SHIFT = {DimapVersion.V1: -1.0, DimapVersion.V2: -1.0, DimapVersion.V3: 0.0}

_V23_NORMALISATION = {
    "LONG_SCALE": "LONG_SCALE", "LONG_OFF": "LONG_OFF", "LAT_SCALE": "LAT_SCALE", "LAT_OFF": "LAT_OFF",
    "HEIGHT_SCALE": "HEIGHT_SCALE", "HEIGHT_OFF": "HEIGHT_OFF", "SAMP_SCALE": "SAMP_SCALE",
    "SAMP_OFF": "SAMP_OFF", "LINE_SCALE": "LINE_SCALE", "LINE_OFF": "LINE_OFF",
}  # fmt: skip
_V1_NORMALISATION = {"Lon": "LONG", "Lat": "LAT", "Alt": "HEIGHT", "Col": "SAMP", "Row": "LINE"}


def dimap_version(root: XmlNode, path: Path) -> DimapVersion:
    """Which DIMAP flavour ``root`` is (raises :class:`UnsupportedFormatError` if none)."""
    if root.tag == "PHR_Dimap_Document":
        return DimapVersion.V1
    if root.tag != "Dimap_Document":
        raise UnsupportedFormatError(f"not a DIMAP document: root element <{root.tag}>", path=path)
    if root.iter("GroundtoImage_Values"):
        return DimapVersion.V3
    fmt = root.find("Metadata_Identification/METADATA_FORMAT")
    version = (fmt.attrib.get("version", "") if fmt is not None else "") or root.attrib.get(
        "version", ""
    )
    m = re.match(r"\s*(\d+)", version)
    if m and int(m.group(1)) >= 3:
        return DimapVersion.V3
    if m and int(m.group(1)) < 2:
        return DimapVersion.V1
    return DimapVersion.V2


def _global_rfm(root: XmlNode, path: Path) -> XmlNode:
    hits = root.iter("Global_RFM")
    if not hits:
        raise FileFormatError(
            "missing element <Global_RFM>: expected a DIMAP rational function model",
            path=path,
            field="Global_RFM",
        )
    if len(hits) > 1:
        raise FileFormatError(
            f"duplicated element (first at line {hits[0].line}): expected one <Global_RFM>",
            path=path,
            line=hits[1].line,
            field="Global_RFM",
        )
    return hits[0]


def _indexed(fields: RpcFields, parent: XmlNode, prefix: str, canon: str, where: str) -> None:
    """Read ``<prefix_1>`` … ``<prefix_20>`` children of ``parent`` into canonical ``canon``."""
    pat = re.compile(rf"^{prefix}_(\d+)$")
    for child in parent.children:
        m = pat.match(child.tag)
        if m and not 1 <= int(m.group(1)) <= 20:
            raise FileFormatError(
                f"coefficient index {m.group(1)} out of range: expected {prefix}_1..{prefix}_20",
                path=fields.path,
                line=child.line,
                field=f"{where}/{child.tag}",
            )
    tokens, first_line = [], parent.line
    for k in range(1, 21):
        node = parent.find(f"{prefix}_{k}")
        if node is None:
            n = sum(1 for c in parent.children if pat.match(c.tag))
            raise FileFormatError(
                f"missing coefficient: expected 20 elements {prefix}_1..{prefix}_20, got {n}",
                path=fields.path,
                line=parent.line,
                field=f"{where}/{prefix}_{k}",
            )
        value = parse_coeff_tokens(
            node.text.split(),
            path=fields.path,
            field=f"{where}/{prefix}_{k}",
            line=node.line,
            count=1,
        )
        tokens.append(value[0])
        if k == 1:
            first_line = node.line
    fields.coeff_array(canon, np.array(tokens), field=f"{where}/{prefix}", line=first_line)


def _read_v23(fields: RpcFields, rfm: XmlNode, version: DimapVersion) -> None:
    if version is DimapVersion.V2:
        g2i_tag, i2g_tag = "Inverse_Model", "Direct_Model"
        i2g_map = {
            "SAMP_NUM_COEFF": "LON_NUM_COEFF",
            "SAMP_DEN_COEFF": "LON_DEN_COEFF",
            "LINE_NUM_COEFF": "LAT_NUM_COEFF",
            "LINE_DEN_COEFF": "LAT_DEN_COEFF",
        }
    else:
        g2i_tag, i2g_tag = "GroundtoImage_Values", "ImagetoGround_Values"
        i2g_map = {
            k: k for k in ("LON_NUM_COEFF", "LON_DEN_COEFF", "LAT_NUM_COEFF", "LAT_DEN_COEFF")
        }
    g2i = rfm.require(g2i_tag, "the ground→image RPC")
    for prefix in ("SAMP_NUM_COEFF", "SAMP_DEN_COEFF", "LINE_NUM_COEFF", "LINE_DEN_COEFF"):
        _indexed(fields, g2i, prefix, prefix, f"Global_RFM/{g2i_tag}")
    i2g = rfm.find(i2g_tag)
    if i2g is not None:
        for prefix, canon in i2g_map.items():
            _indexed(fields, i2g, prefix, canon, f"Global_RFM/{i2g_tag}")
    validity = rfm.require("RFM_Validity", "normalisation offsets and scales")
    for tag, canon in _V23_NORMALISATION.items():
        node = validity.require(tag)
        fields.scalar(canon, node.text, field=f"RFM_Validity/{tag}", line=node.line)


def _read_v1(fields: RpcFields, rfm: XmlNode) -> None:
    for where, tag, num, den in (
        ("Inverse_Model", "F_COL", "SAMP_NUM_COEFF", "SAMP_DEN_COEFF"),
        ("Inverse_Model", "F_ROW", "LINE_NUM_COEFF", "LINE_DEN_COEFF"),
        ("Direct_Model", "F_LON", "LON_NUM_COEFF", "LON_DEN_COEFF"),
        ("Direct_Model", "F_LAT", "LAT_NUM_COEFF", "LAT_DEN_COEFF"),
    ):
        parent = (
            rfm.find(where)
            if where == "Direct_Model"
            else rfm.require(where, "the ground→image RPC")
        )
        if parent is None:
            continue
        node = parent.require(tag)
        fname = f"Global_RFM/{where}/{tag}"
        vals = parse_coeff_tokens(
            node.text.split(), path=fields.path, field=fname, line=node.line, count=40
        )
        fields.coeff_array(num, vals[:20], field=fname, line=node.line)
        fields.coeff_array(den, vals[20:], field=fname, line=node.line)
    validity = rfm.require("RFM_Validity", "normalisation A (scale) and B (offset)")
    for tag, canon in _V1_NORMALISATION.items():
        group = validity.require(tag)
        a, b = group.require("A"), group.require("B")
        fields.scalar(f"{canon}_SCALE", a.text, field=f"RFM_Validity/{tag}/A", line=a.line)
        fields.scalar(f"{canon}_OFF", b.text, field=f"RFM_Validity/{tag}/B", line=b.line)


def read_dimap(root: XmlNode, path: Path) -> RpcModel:
    """Read a parsed DIMAP v1/v2/v3 document's global RFM into the internal pixel convention."""
    version = dimap_version(root, path)
    fields = RpcFields(path, f"DIMAP v{version.value}")
    rfm = _global_rfm(root, path)
    if version is DimapVersion.V1:
        _read_v1(fields, rfm)
        vendor = {
            f"{c}_{s}": f"RFM_Validity/{t}/{'A' if s == 'SCALE' else 'B'}"
            for t, c in _V1_NORMALISATION.items()
            for s in ("SCALE", "OFF")
        }
    else:
        _read_v23(fields, rfm, version)
        vendor = {k: f"RFM_Validity/{k}" for k in _V23_NORMALISATION}
    return fields.build(vendor_names=vendor, pixel_offset=_SHIFT[version])

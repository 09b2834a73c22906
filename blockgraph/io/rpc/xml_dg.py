"""DigitalGlobe/Maxar XML metadata (``<isd>``): the ``RPB`` block.

The RPC00B model sits in ``isd/RPB/IMAGE`` (``LINEOFFSET`` …, ``LINENUMCOEFList/LINENUMCOEF``
holding 20 space-separated numbers). The rest of the file (IMD, EPH, ATT, GEO: the rigorous
model) is not read here. Pixel convention: 0-based, pixel centre, like ``.RPB`` — no shift.
"""

from __future__ import annotations

from pathlib import Path

from blockgraph.errors import FileFormatError
from blockgraph.io.rpc.common import RpcFields, parse_coeff_tokens, rpc00a_to_rpc00b
from blockgraph.io.rpc.xmltree import XmlNode
from blockgraph.sensors.rpc.model import RpcModel

__all__ = ["read_dg_xml", "DG_XML_FIELDS"]

#: DG XML element (in RPB/IMAGE) → canonical field.
DG_XML_FIELDS: dict[str, str] = {
    "ERRBIAS": "ERR_BIAS", "ERRRAND": "ERR_RAND",
    "LINEOFFSET": "LINE_OFF", "SAMPOFFSET": "SAMP_OFF", "LATOFFSET": "LAT_OFF",
    "LONGOFFSET": "LONG_OFF", "HEIGHTOFFSET": "HEIGHT_OFF",
    "LINESCALE": "LINE_SCALE", "SAMPSCALE": "SAMP_SCALE", "LATSCALE": "LAT_SCALE",
    "LONGSCALE": "LONG_SCALE", "HEIGHTSCALE": "HEIGHT_SCALE",
}  # fmt: skip
_LISTS = {
    "LINENUMCOEF": "LINE_NUM_COEFF",
    "LINEDENCOEF": "LINE_DEN_COEFF",
    "SAMPNUMCOEF": "SAMP_NUM_COEFF",
    "SAMPDENCOEF": "SAMP_DEN_COEFF",
}


def read_dg_xml(root: XmlNode, path: Path) -> RpcModel:
    """Read the RPB block of a parsed DigitalGlobe XML (0-based pixel centres)."""
    rpb = root if root.tag == "RPB" else root.require("RPB", "the DigitalGlobe RPC00B block")
    image = rpb.require("IMAGE")
    spec_node = rpb.find("SPECID")
    spec = spec_node.text.strip().upper() if spec_node is not None else "RPC00B"
    if spec not in ("RPC00A", "RPC00B"):
        raise FileFormatError(
            f"expected RPC00B or RPC00A, got {spec!r}",
            path=path,
            line=spec_node.line if spec_node else None,
            field="RPB/SPECID",
        )
    fields = RpcFields(path, "DigitalGlobe XML")
    for tag, canon in DG_XML_FIELDS.items():
        node = image.find(tag)
        if node is not None:
            fields.scalar(canon, node.text, field=f"RPB/IMAGE/{tag}", line=node.line)
    for tag, canon in _LISTS.items():
        fname = f"RPB/IMAGE/{tag}List/{tag}"
        lst = image.require(f"{tag}List")
        items = lst.all(tag)
        if not items:
            raise FileFormatError(
                f"missing element <{tag}> in <{tag}List>: expected 20 coefficients",
                path=path,
                line=lst.line,
                field=fname,
            )
        tokens = [t for it in items for t in it.text.split()]
        coeffs = parse_coeff_tokens(tokens, path=path, field=fname, line=items[0].line)
        fields.coeff_array(
            canon,
            rpc00a_to_rpc00b(coeffs) if spec == "RPC00A" else coeffs,
            field=fname,
            line=items[0].line,
        )
    vendor = {v: f"RPB/IMAGE/{k}" for k, v in DG_XML_FIELDS.items()}
    return fields.build(vendor_names=vendor)

"""Recognise an RPC file's format from its content (the extension is only a tie-breaker) and read it.

Detection order: TIFF magic bytes → GeoTIFF; NUL bytes → binary, rejected; ``<`` → XML, then the
root element (``isd``/``RPB`` → DigitalGlobe, ``Dimap_Document`` → DIMAP v2/v3,
``PHR_Dimap_Document`` → DIMAP v1); ``{`` → JSON; ``BEGIN_GROUP = IMAGE`` or RPB keys → ``.RPB``;
``line_num_coeff_00:`` → OSSIM ``.geom``; ``LINE_NUM_COEFF_1:`` / ``LINE_OFF:`` → RPC text.
"""

from __future__ import annotations

import logging
import re
from enum import Enum
from pathlib import Path

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io.rpc.common import read_text
from blockgraph.io.rpc.geotiff import read_geotiff_rpc
from blockgraph.io.rpc.json_rpc import read_json_rpc
from blockgraph.io.rpc.keyvalue import read_ossim_geom, read_rpc_txt
from blockgraph.io.rpc.rpb import read_rpb
from blockgraph.io.rpc.xml_dg import read_dg_xml
from blockgraph.io.rpc.xml_dimap import DimapVersion, dimap_version, read_dimap
from blockgraph.io.rpc.xmltree import XmlNode, parse_xml
from blockgraph.sensors.rpc.model import RpcModel

logger = logging.getLogger(__name__)

__all__ = ["RpcFormat", "detect_rpc_format", "read_rpc"]


class RpcFormat(Enum):
    """RPC file formats :func:`read_rpc` understands."""

    RPC_TXT = "rpc-txt"  #: GDAL ``_RPC.TXT``, GeoEye/IKONOS ``_rpc.txt``, Planet/SkySat
    RPB = "rpb"  #: DigitalGlobe ``.RPB``
    DG_XML = "dg-xml"  #: DigitalGlobe XML (``isd/RPB``)
    DIMAP_V1 = "dimap-v1"  #: Pleiades DIMAP v1 (``PHR_Dimap_Document`` Global_RFM)
    DIMAP_V2 = "dimap-v2"  #: Pleiades/SPOT 6/7 DIMAP v2 RPC
    DIMAP_V3 = "dimap-v3"  #: Pleiades Neo DIMAP v3 RPC
    OSSIM_GEOM = "ossim-geom"  #: OSSIM keyword list ``.geom``
    JSON = "json"  #: Sat-NeRF/DFC JSON (rpcm dict) or GDAL-key JSON
    GEOTIFF = "geotiff"  #: GDAL RPC tags in a TIFF


_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_DIMAP = {
    DimapVersion.V1: RpcFormat.DIMAP_V1,
    DimapVersion.V2: RpcFormat.DIMAP_V2,
    DimapVersion.V3: RpcFormat.DIMAP_V3,
}
_RPB_RE = re.compile(
    r"^\s*(BEGIN_GROUP\s*=\s*IMAGE|satId\s*=|SpecId\s*=|lineOffset\s*=|lineNumCoef\s*=)",
    re.I | re.M,
)
_GEOM_RE = re.compile(r"^\s*(line_num_coeff_\d\d\s*:|polynomial_format\s*:|type:\s*ossim\w*)", re.M)
_TXT_RE = re.compile(
    r"^(LINE_NUM_COEFF_\d+|LINE_OFF|SAMP_OFF|LAT_OFF|LONG_OFF|HEIGHT_OFF)\s*:", re.M
)


def _xml_format(root: XmlNode, path: Path) -> RpcFormat:
    if root.tag in ("isd", "RPB") or (
        root.find("RPB") is not None and root.find("RPB/IMAGE") is not None
    ):
        return RpcFormat.DG_XML
    if root.tag in ("Dimap_Document", "PHR_Dimap_Document"):
        return _DIMAP[dimap_version(root, path)]
    raise UnsupportedFormatError(
        f"unknown XML RPC format: root element <{root.tag}>; expected <isd> (DigitalGlobe), <Dimap_Document> or <PHR_Dimap_Document> (DIMAP)",
        path=path,
    )


def _sniff(path: Path) -> tuple[RpcFormat, str | XmlNode | None]:
    """The format and, for text formats, the already-read content (text or parsed XML)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
    except FileNotFoundError:
        raise FileFormatError("no such file", path=path) from None
    except IsADirectoryError:
        raise FileFormatError("is a folder, not a file (expected an RPC file)", path=path) from None
    except OSError as exc:
        raise FileFormatError(f"cannot read file: {exc.strerror or exc}", path=path) from None
    if head in _TIFF_MAGIC:
        return RpcFormat.GEOTIFF, None
    text = read_text(path)
    stripped = text.lstrip()
    if stripped.startswith("<"):
        root = parse_xml(path.read_bytes(), path)
        return _xml_format(root, path), root
    if stripped.startswith("{") or stripped.startswith("["):
        return RpcFormat.JSON, text
    if _RPB_RE.search(text):
        return RpcFormat.RPB, text
    if _GEOM_RE.search(text):
        return RpcFormat.OSSIM_GEOM, text
    if _TXT_RE.search(text):
        return RpcFormat.RPC_TXT, text
    first = stripped.splitlines()[0][:60] if stripped else ""
    raise UnsupportedFormatError(
        f"unknown RPC format (first line {first!r}): expected GDAL/IKONOS RPC text, .RPB, OSSIM .geom, DigitalGlobe or DIMAP XML, JSON or a GeoTIFF",
        path=path,
    )


def detect_rpc_format(path: str | Path) -> RpcFormat:
    """The :class:`RpcFormat` of ``path``, decided from its content."""
    return _sniff(Path(path))[0]


def read_rpc(path: str | Path) -> RpcModel:
    """Read any supported RPC file into an :class:`RpcModel` in the internal pixel convention.

    The internal convention is 0-based, pixel centre, ``(col, row)``; DIMAP v1/v2 files (first
    pixel centre at (1, 1)) are shifted by −1 px. The model's ``name`` is the file stem without
    a ``_RPC``/``_rpc`` suffix. An image→ground RFM in the file is kept as ``model.inverse``
    (a localisation start only); RPC00B ``ERR_BIAS``/``ERR_RAND`` (m) as ``err_bias_m``/``err_rand_m``.

    Raises :class:`~blockgraph.errors.UnsupportedFormatError` for unrecognised content and
    :class:`~blockgraph.errors.FileFormatError` (naming file, field, line) for malformed files.
    """
    p = Path(path)
    fmt, content = _sniff(p)
    logger.debug("%s: reading as %s", p, fmt.value)
    if fmt is RpcFormat.GEOTIFF:
        return read_geotiff_rpc(p)
    if isinstance(content, XmlNode):
        return read_dg_xml(content, p) if fmt is RpcFormat.DG_XML else read_dimap(content, p)
    if fmt is RpcFormat.JSON:
        return read_json_rpc(str(content), p)
    if fmt is RpcFormat.RPB:
        return read_rpb(p, str(content))
    if fmt is RpcFormat.OSSIM_GEOM:
        return read_ossim_geom(p, str(content))
    return read_rpc_txt(p, str(content))

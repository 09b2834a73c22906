"""Readers of rigorous (physical) line-scanner models into :class:`~blockgraph.sensors.pushbroom.PushbroomModel`.

* :mod:`.dimap` — Pleiades DIMAP v1 ``PHRDIMAP_*.XML`` (ephemeris, quaternions, PsiX/PsiY);
* :mod:`.digitalglobe` — DigitalGlobe/Maxar XML with IMD, EPH, ATT and GEO blocks;
* :mod:`.usgscsm` — USGS Astrogeology line-scanner ISD JSON (``USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL``,
  Mars/Moon; non-Earth ellipsoids).

:func:`read_physical_model` recognises the format from the content. All image coordinates come
out in the internal convention (0-based, pixel centre); conventions are in docs/pushbroom.md.
"""

from __future__ import annotations

import json
from pathlib import Path

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io.physical._common import XmlFile
from blockgraph.io.physical.digitalglobe import check_dg_blocks, is_dg_physical, read_dg_physical
from blockgraph.io.physical.dimap import (
    DimapAttitudeSource,
    check_dimap_blocks,
    is_dimap_physical,
    read_dimap_physical,
)
from blockgraph.io.physical.usgscsm import read_usgscsm_isd
from blockgraph.sensors.pushbroom import PushbroomModel

__all__ = [
    "DimapAttitudeSource",
    "read_physical_model",
    "read_dimap_physical",
    "read_dg_physical",
    "read_usgscsm_isd",
]


def read_physical_model(path: str | Path) -> PushbroomModel:
    """Read any supported physical line-scanner model file (format recognised from the content)."""
    p = Path(path)
    try:
        head = p.read_bytes()[:4096].lstrip()
    except OSError as exc:
        raise FileFormatError(f"cannot read file: {exc}", path=p) from None
    if head.startswith(b"{"):
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"not valid JSON: {exc}", path=p) from None
        if (
            isinstance(doc, dict)
            and doc.get("name_model") == "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL"
        ):
            return read_usgscsm_isd(p)
        raise UnsupportedFormatError(
            "JSON file is not a USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL ISD",
            path=p,
            field="name_model",
        )
    if head.startswith(b"<"):
        xml = XmlFile(p)
        if is_dimap_physical(xml):
            return read_dimap_physical(p)
        if is_dg_physical(xml):
            return read_dg_physical(p)
        check_dimap_blocks(xml)  # a DIMAP_PHR or DG document lacking part of its model: name it
        check_dg_blocks(xml)
        raise UnsupportedFormatError(
            f"XML root <{xml.root.tag}> is neither a DIMAP_PHR physical model nor a DigitalGlobe IMD/EPH/ATT/GEO file",
            path=p,
        )
    raise UnsupportedFormatError(
        "not a recognised physical model (expected DIMAP or DigitalGlobe XML, or a usgscsm ISD JSON)",
        path=p,
    )

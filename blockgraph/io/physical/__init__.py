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
    """Read any supported physical line-scanner model file (format recognised from the content);
    a model whose lines of sight miss its body (wrong attitude or ephemeris) is a named error."""
    p = Path(path)
    return check_sees_its_body(_read_physical_model(p), p)


def check_sees_its_body(model: PushbroomModel, path: Path) -> PushbroomModel:
    """``model``, after checking that the lines of sight of a 3 x 3 grid over its image meet its
    ellipsoid (before: a DIMAP with two quaternion components negated read fine, then
    ``ground_from_image`` gave NaN and the RPC fit 'could localise 0 grid points')."""
    import numpy as np

    e = model.extent()
    cols = np.linspace(e.col_min + 0.5, e.col_max - 0.5, 3)
    rows = np.linspace(e.row_min + 0.5, e.row_max - 0.5, 3)
    cc, rr = (a.ravel() for a in np.meshgrid(cols, rows))
    h = np.full(cc.shape, 0.5 * (e.h_min_m + e.h_max_m))
    try:
        lon, lat = model.ground_from_image(cc, rr, h)
    except (ValueError, FloatingPointError, ArithmeticError):
        lon = lat = np.full(cc.shape, np.nan)
    bad = np.flatnonzero(~(np.isfinite(lon) & np.isfinite(lat)))
    if bad.size:
        k = int(bad[0])
        body = model.ellipsoid.name or "its"
        raise FileFormatError(
            f"the line of sight of col {cc[k]:.0f}, row {rr[k]:.0f} (and {bad.size - 1} more of a 3 x 3 grid over "
            f"the image) misses the {body} ellipsoid at h {h[k]:.0f} m: the attitude or the ephemeris is "
            "wrong (quaternion components negated or in another order, another frame, a unit error)",
            path=path,
        )
    return model


def _read_physical_model(p: Path) -> PushbroomModel:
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

"""GCPs with their image marks in GeoJSON (orthority's ``gcps.geojson``).

A FeatureCollection of Point features, one per mark of a GCP in an image::

    {"type": "Feature",
     "geometry": {"type": "Point", "coordinates": [lon_deg, lat_deg, h_m]},
     "properties": {"id": "plinth-70", "filename": "qb2_basic1b.tif", "ji": [col, row]}}

* ``geometry``: WGS84 longitude, latitude (degrees, RFC 7946) and the ellipsoidal height (m; a
  missing height is an error: a GCP needs one); the same GCP marked in several images repeats its
  feature with the same coordinates (different ones are an error);
* ``properties.id``: the GCP (optional, as in orthority: marks without one at the same
  coordinates are one GCP, named ``gcp_001``, ...);
* ``properties.ji``: the mark (col, row) in blockgraph's pixel convention (0-based, pixel
  centre: orthority's too); ``properties.filename``: the image file, whose name without its
  suffix (and without ``_RPC``) is the image name, as for ``--rpc`` files;
* optional ``properties``: ``sigma_xy_m``, ``sigma_h_m`` (the survey), ``sigma_px`` (the mark);
  absent ones take the run's defaults (``--gcp-sigma-xy``, ``--gcp-sigma-h``, ``--image-sigma``).

Errors name the file and the feature (``features[3].properties.ji``).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.errors import FileFormatError, closest_key_hint
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.io.tables import (
    LON_MAX_PLANETARY_DEG,
    check_geographic,
    check_height,
    image_name_from_path,
    projected_hint,
    read_text_file,
)

__all__ = ["read_gcp_geojson", "is_gcp_geojson"]

log = logging.getLogger(__name__)


def is_gcp_geojson(path: str | Path) -> bool:
    """Whether ``path`` looks like a GeoJSON file (by its suffix: ``.geojson``, or ``.json``
    starting with a FeatureCollection)."""
    p = Path(path)
    if p.suffix.lower() == ".geojson":
        return True
    if p.suffix.lower() != ".json" or not p.is_file():
        return False
    try:
        head = p.read_bytes()[:2048].decode("utf-8", errors="ignore")
    except OSError:
        return False
    return '"FeatureCollection"' in head


def _number(v: Any, path: Path, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise FileFormatError(f"expected a finite number, got {v!r}", path=path, field=where)
    return float(v)


def _sigma(props: dict[str, Any], key: str, path: Path, where: str) -> float:
    if props.get(key) is None:
        return float("nan")
    v = _number(props[key], path, f"{where}.properties.{key}")
    if v <= 0:
        raise FileFormatError(f"must be positive, got {v!r}", path=path, field=f"{where}.properties.{key}")  # fmt: skip
    return v


def read_gcp_geojson(path: str | Path, *, default_sigma_px: float = 1.0, image_names: Sequence[str] | None = None) -> tuple[GroundPoints, ImageObservations]:  # fmt: skip
    """Read GCPs and their marks from a GeoJSON FeatureCollection (see the module docstring);
    marks without ``sigma_px`` get ``default_sigma_px``. With ``image_names`` (the block's
    images), a mark whose ``filename`` names none of them is refused naming the file and the
    feature (before: "observation ('QB2_BASIC1B', 'house-swcnr-90b') refers to unknown image",
    neither named)."""
    p = Path(path)
    try:
        doc = json.loads(read_text_file(p, "GeoJSON GCP file"))
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"not valid JSON: {exc}", path=p, line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise FileFormatError("expected a GeoJSON FeatureCollection (of GCP marks)", path=p, field="type")  # fmt: skip
    feats = doc.get("features")
    if not isinstance(feats, list) or not feats:
        raise FileFormatError("no features (GCP marks)", path=p, field="features")
    crs = doc.get("crs")
    if isinstance(crs, dict):  # (RFC 7946 has none; the 2008 draft's named CRS: WGS84 only)
        name = str((crs.get("properties") or {}).get("name", ""))
        up = name.upper()
        if "CRS84" not in up:
            if not any(k in up for k in ("4326", "4979")):
                raise FileFormatError(f"crs {name!r}: only WGS84 longitude/latitude (RFC 7946) is read", path=p, field="crs")  # fmt: skip
            # EPSG:4326 / 4979 are latitude-first by definition, yet GeoJSON writers put longitude
            # first: taken as GeoJSON's order, and said
            log.warning("%s: crs %r taken as longitude, latitude (GeoJSON's order, OGC CRS84); if the file "
                        "holds latitude first, write it as CRS84 or drop its crs member", p, name)  # fmt: skip
    ids: list[str] = []
    coords: dict[str, tuple[float, float, float, float, float]] = {}
    first: dict[str, str] = {}
    o_img: list[str] = []
    o_pt: list[str] = []
    o_val: list[tuple[float, float, float]] = []
    o_src: list[str] = []  # each mark's feature, for later messages (outside its image, ...)
    seen: set[tuple[str, str]] = set()
    unnamed: dict[tuple[float, float, float], str] = {}
    for q, f in enumerate(feats):
        where = f"features[{q}]"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise FileFormatError("expected a Feature", path=p, field=where)
        g = f.get("geometry")
        props = f.get("properties")
        if not isinstance(g, dict) or g.get("type") != "Point":
            raise FileFormatError("expected a Point geometry (the GCP's lon, lat, height)", path=p, field=f"{where}.geometry")  # fmt: skip
        if not isinstance(props, dict):
            raise FileFormatError("missing properties (id, filename, ji)", path=p, field=f"{where}.properties")  # fmt: skip
        c = g.get("coordinates")
        if not isinstance(c, list) or len(c) != 3:
            raise FileFormatError(
                f"expected [lon, lat, height], got {c!r}"
                + (" (a GCP needs its ellipsoidal height)" if isinstance(c, list) and len(c) == 2 else ""),
                path=p, field=f"{where}.geometry.coordinates",
            )  # fmt: skip
        lon, lat, h = (_number(v, p, f"{where}.geometry.coordinates") for v in c)
        check_geographic(lon, lat, path=p, line=None, fields=(f"{where}.geometry.coordinates[0]", f"{where}.geometry.coordinates[1]"),
                         hint="GeoJSON puts longitude first", lon_max_deg=LON_MAX_PLANETARY_DEG,
                         projected=projected_hint("GeoJSON (RFC 7946)"))  # fmt: skip
        check_height(h, path=p, line=None, field=f"{where}.geometry.coordinates[2]")
        pid = props.get("id")
        if pid is None or (isinstance(pid, str) and not pid.strip()):
            # orthority's id is optional: marks at the same coordinates are one GCP
            key = (round(lon, 9), round(lat, 9), round(h, 4))
            pid = unnamed.setdefault(key, f"gcp_{len(unnamed) + 1:03d}")
        elif not isinstance(pid, (str, int)) or isinstance(pid, bool):
            raise FileFormatError(f"expected a GCP id, got {pid!r}", path=p, field=f"{where}.properties.id")  # fmt: skip
        pid = str(pid).strip()
        fn = props.get("filename")
        if not isinstance(fn, str) or not fn.strip():
            raise FileFormatError(f"expected the image file name, got {fn!r}", path=p, field=f"{where}.properties.filename")  # fmt: skip
        ji = props.get("ji")
        if not isinstance(ji, list) or len(ji) != 2:
            raise FileFormatError(f"expected the mark [col, row], got {ji!r}", path=p, field=f"{where}.properties.ji")  # fmt: skip
        col, row = (_number(v, p, f"{where}.properties.ji") for v in ji)
        sxy, sh = _sigma(props, "sigma_xy_m", p, where), _sigma(props, "sigma_h_m", p, where)
        spx = _sigma(props, "sigma_px", p, where)
        here = (lon, lat, h, sxy, sh)
        if pid in coords:
            old = coords[pid]
            same = np.allclose(old[:2], here[:2], rtol=0, atol=1e-9) and abs(old[2] - h) <= 1e-4
            same = same and all(
                (np.isnan(a) and np.isnan(b)) or a == b
                for a, b in zip(old[3:], here[3:], strict=True)
            )
            if not same:
                raise FileFormatError(
                    f"GCP {pid!r} has other coordinates or sigmas than in {first[pid]}",
                    path=p, field=f"{where}.geometry",
                )  # fmt: skip
        else:
            ids.append(pid)
            coords[pid] = here
            first[pid] = where
        img = image_name_from_path(fn.strip())
        if image_names is not None and img not in image_names:
            names = list(image_names)
            caseless = [n for n in names if n.lower() == img.lower()]
            hint = f" (did you mean {caseless[0]!r}? names are case-sensitive)" if caseless else closest_key_hint(img, names)  # fmt: skip
            raise FileFormatError(
                f"GCP {pid!r}: its image file {fn.strip()!r} is image {img!r} (the file name without its "
                "suffix and _RPC, as for the --rpc files), not one of the block's images "
                f"{', '.join(names[:5])}{', ...' if len(names) > 5 else ''}{hint}",
                path=p, field=f"{where}.properties.filename",
            )  # fmt: skip
        if (img, pid) in seen:
            raise FileFormatError(f"GCP {pid!r} is marked twice in image {img!r}", path=p, field=where)  # fmt: skip
        seen.add((img, pid))
        o_img.append(img)
        o_pt.append(pid)
        o_val.append((col, row, spx if np.isfinite(spx) else float(default_sigma_px)))
        o_src.append(f"{p}, {where}")
    a = np.array([coords[i] for i in ids], dtype=float).reshape(-1, 5)
    pts = GroundPoints(tuple(ids), tuple(PointRole.GCP for _ in ids), a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])  # fmt: skip
    ov = np.array(o_val, dtype=float).reshape(-1, 3)
    # (each row named by its feature: ``gcps.geojson, features[3]: observation (...)``)
    obs = ImageObservations(tuple(o_img), tuple(o_pt), ov[:, 0], ov[:, 1], ov[:, 2], str(p), sources=tuple(o_src))  # fmt: skip
    return pts, obs

"""Atomic output folders: a failed run leaves no half-written files.

::

    with staged_output(out_dir) as stage:
        (stage / "report.json").write_text(...)
        write_rpc_txt(model, stage / "rpc" / "img_RPC.TXT")
    # only now are the files moved into out_dir (each with os.replace)

Files are written into a hidden staging folder inside ``out_dir`` (same file system, so the final
moves are atomic renames). If the block raises, the staging folder is removed and ``out_dir`` is
left as it was. Existing files of the same name are replaced; other files are kept, except the
earlier run's outputs the writer names (``remove``: what the previous report.json lists, e.g. its
adjusted RPCs and plots) that this run did not write — a folder reused for another block (other
images, ``--no-plots``) keeps no stale output of the earlier run (before: the 9 adjusted RPCs of an
earlier ZY-3 run beside the one of a QuickBird run). Nothing else is ever removed: not a file the
earlier run did not list (raw RPCs kept in ``rpc/``), nor anything reached through a symbolic link.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.errors import InvalidInputError

__all__ = ["staged_output", "to_jsonable", "write_json", "geojson_points"]

logger = logging.getLogger(__name__)


@contextmanager
def staged_output(out_dir: str | Path, remove: Iterable[str] = ()) -> Iterator[Path]:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"output path {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        wrote = {src.relative_to(stage) for src in stage.rglob("*") if src.is_file()}
        root = out.resolve()
        stale = []
        for rel in sorted({Path(r) for r in remove} - wrote):
            p = out / rel
            # only a plain file inside the folder itself: never through a symbolic link
            if rel.is_absolute() or ".." in rel.parts or not p.is_file():
                continue
            if any((out / Path(*rel.parts[: i + 1])).is_symlink() for i in range(len(rel.parts))):
                continue
            if p.resolve().parent != (root / rel).parent:
                continue
            stale.append(rel)
        for src in sorted(wrote):
            dst = out / src
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / src, dst)
        for rel in stale:
            (out / rel).unlink(missing_ok=True)
        if stale:
            logger.info("%s: removed %d output(s) of the earlier run this one did not write: %s", out,
                        len(stale), ", ".join(map(str, stale[:5])) + (", ..." if len(stale) > 5 else ""))  # fmt: skip
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types: dataclasses → dicts (fields not starting with ``_``), numpy scalars and
    arrays → Python, non-finite floats → None, enums → their value; floats stay exact."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {
            f.name: to_jsonable(getattr(obj, f.name))
            for f in dataclasses.fields(obj)
            if not f.name.startswith("_")
        }
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Enum):
        return to_jsonable(obj.value)
    return obj


def geojson_points(lonlath: Any, properties: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A GeoJSON FeatureCollection (RFC 7946: WGS84 lon/lat, ellipsoidal height as the third
    coordinate) of Points ``lonlath (N, 3)`` with ``properties`` (N dicts); rows that are not
    finite are left out (GeoJSON has no NaN coordinates)."""
    xyz = np.asarray(lonlath, dtype=float).reshape(-1, 3)
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": c.tolist()},
                "properties": props,
            }
            for c, props in zip(xyz, properties, strict=True)
            if np.isfinite(c).all()
        ],
    }


def write_json(path: str | Path, data: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")


def load_pickle(path: str | Path, what: str, remedy: str) -> Any:
    """Unpickle ``path`` (a file this package wrote: only open files you trust), turning a missing,
    truncated or damaged file into an :class:`InvalidInputError` that names it, says what it
    should have been (``what``) and what to do (``remedy``) instead of pickle's bare exception."""
    import pickle

    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(f"{p}: a folder, not {what}")
    if not p.is_file():
        raise InvalidInputError(f"{p}: no such file ({what} expected); {remedy}")
    try:
        with p.open("rb") as fh:
            return pickle.load(fh)
    except (pickle.UnpicklingError, EOFError, UnicodeDecodeError, AttributeError, ImportError,
            IndexError, KeyError, TypeError, ValueError, MemoryError, OverflowError) as exc:  # fmt: skip
        size = p.stat().st_size
        raise InvalidInputError(
            f"{p}: damaged or not {what} ({size} bytes; reading it failed with "
            f"{type(exc).__name__}: {str(exc)[:120] or 'no detail'}); {remedy}"
        ) from None

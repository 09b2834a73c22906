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

Inputs are never overwritten: the CLI runs each command inside :func:`protected_inputs` (every
file it was given, and the files of the folders it was given); :func:`check_output_folder` refuses
an output folder holding an input under an output's name before anything runs, and
:func:`staged_output` refuses to replace a protected file (``--out`` pointed at the inputs'
folder rewrote points.csv and colmap/images.txt with the adjusted ones).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.errors import InvalidInputError

__all__ = [
    "staged_output",
    "to_jsonable",
    "write_json",
    "geojson_points",
    "protected_inputs",
    "check_output_folder",
    "check_no_input_clash",
    "stale_session_outputs",
    "other_kind_warning",
    "SESSION_FILES",
]

logger = logging.getLogger(__name__)

#: Names blockgraph's writers give their files in an output folder (the early check of
#: :func:`check_no_input_clash`; :func:`staged_output` checks what is actually written).
OUTPUT_FILES = frozenset({"report.json", "residuals.csv", "points.csv", "points.geojson", "cameras.csv",
                          "cameras.geojson", "session.pkl", "frame_session.pkl", "residuals.png",
                          "residuals_hist.png", "dod.png"})  # fmt: skip
OUTPUT_SUBFOLDERS = {"rpc": ("_RPC.TXT",), "colmap": ("cameras.txt", "images.txt", "points3D.txt")}


#: The session files an output folder may hold (``blockgraph update DIR`` continues from them).
SESSION_FILES = ("session.pkl", "frame_session.pkl")


#: what each kind of run leaves in a folder that a run of the other family does not replace
_KIND_FAMILY = {"satellite": "rpc", "pushbroom": "rpc", "frame": "frame"}
_KIND_LEFT = {
    "rpc": "points.csv, rpc/, residuals_hist.png",
    "frame": "cameras.csv, cameras.geojson, colmap/",
}


def other_kind_warning(out_dir: str | Path, kind: str) -> str | None:
    """A warning when ``out_dir`` holds the outputs of another kind of run than ``kind``
    (``"satellite"``, ``"pushbroom"`` or ``"frame"``): a frame run into a satellite run's folder
    replaces report.json but leaves that run's points.csv and rpc/ beside its own files (found
    in review: silently). Satellite and pushbroom runs replace each other's files; None
    otherwise."""
    try:
        prev = json.loads((Path(out_dir) / "report.json").read_text())
    except (OSError, ValueError):
        return None
    was = prev.get("blockgraph_report") if isinstance(prev, dict) else None
    fam, was_fam = _KIND_FAMILY.get(kind), _KIND_FAMILY.get(str(was))
    if fam is None or was_fam is None or fam == was_fam:
        return None
    return (
        f"{out_dir} held the outputs of a `blockgraph adjust {was}` run: this {kind} run replaced "
        f"its report.json, but its own files ({_KIND_LEFT[was_fam]}) stay beside the new ones; "
        "give each kind of run its own folder"
    )


def stale_session_outputs(out_dir: str | Path) -> list[str]:
    """What a *new* adjustment written to ``out_dir`` makes stale: the session files of the run
    before it and that session's archived reports (``history/report_NNN.json``). Handed to
    :func:`staged_output`, which removes those the new run does not write (review 9: a pushbroom
    run into a satellite session's folder left its session.pkl, and ``blockgraph update`` then
    replaced the pushbroom results by a satellite update of the old session)."""
    hist = Path(out_dir) / "history"
    archived = sorted(p.name for p in hist.glob("report_*.json") if re.fullmatch(r"report_\d+\.json", p.name)) if hist.is_dir() else []  # fmt: skip
    return [*SESSION_FILES, *(f"history/{n}" for n in archived)]


@dataclass(frozen=True)
class _Protected:
    """The inputs of the running command: ``files`` and ``folders`` (resolved), and its output
    folder ``out`` (resolved, or None)."""

    files: frozenset[Path] = frozenset()
    folders: frozenset[Path] = frozenset()
    out: Path | None = None

    def covers(self, target: Path) -> bool:
        """Whether writing ``target`` would replace an input: a file given, or an existing file in
        a folder given — except inside the output folder when that folder lies in the input
        folder (``--images . --out bg``: bg/ holds the earlier run's outputs, not inputs)."""
        t = target.resolve()
        if t in self.files:
            return True
        if not self.folders or not t.is_file():
            return False
        for f in self.folders:
            if f in t.parents:
                out = self.out
                if out is not None and (out == f or f in out.parents) and (out == t.parent or out in t.parents):  # fmt: skip
                    continue
                return True
        return False


_PROTECTED: ContextVar[_Protected | None] = ContextVar("protected_inputs", default=None)


def _protected() -> _Protected:
    return _PROTECTED.get() or _Protected()


@contextmanager
def protected_inputs(paths: Iterable[str | Path], out: str | Path | None = None) -> Iterator[None]:
    """Within the block, :func:`staged_output` and :func:`check_no_input_clash` refuse to replace
    any of ``paths`` (files) or an existing file in one of them (folders) — see
    :meth:`_Protected.covers` for the output folder ``out`` inside an input folder. Nothing is
    enumerated (a photo folder of 20 000 files costs nothing)."""
    files: set[Path] = set()
    folders: set[Path] = set()
    for p in paths:
        q = Path(p)
        try:
            if q.is_file():
                files.add(q.resolve())
            elif q.is_dir():
                folders.add(q.resolve())
        except OSError:  # (unreadable: the command's own reader says so)
            continue
    prev = _protected()
    cur = _Protected(prev.files | files, prev.folders | folders,
                     Path(out).resolve() if out is not None else prev.out)  # fmt: skip
    token = _PROTECTED.set(cur)
    try:
        yield
    finally:
        _PROTECTED.reset(token)


def check_output_folder(out_dir: str | Path, option: str = "--out") -> None:
    """Refuse, before anything runs, an output folder that cannot be created or written (a file
    on its path, no write permission) or that holds a protected input under the name of an
    output (:func:`check_no_input_clash`)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"{option} {out}: exists and is not a folder")
    a = out
    while not a.exists() and a != a.parent:
        a = a.parent
    if not a.is_dir():
        raise InvalidInputError(f"{option} {out}: cannot create the output folder: {a} is a file")
    if not os.access(a, os.W_OK | os.X_OK):
        raise InvalidInputError(f"{option} {out}: cannot write into {a} (permission denied)")
    check_no_input_clash(out, option)


def check_no_input_clash(out_dir: str | Path, option: str = "--out") -> None:
    """Refuse an output folder that holds a protected input under the name of an output."""
    out = Path(out_dir)
    if not out.is_dir():
        return
    cands = [out / n for n in OUTPUT_FILES]
    for sub, ends in OUTPUT_SUBFOLDERS.items():
        if (out / sub).is_dir():
            cands += [f for f in (out / sub).iterdir() if any(f.name.endswith(e) for e in ends)]
    prot = _protected()
    clash = sorted(str(c) for c in cands if prot.covers(c))
    if clash:
        names = ", ".join(clash[:3]) + (f" (and {len(clash) - 3} more)" if len(clash) > 3 else "")
        raise InvalidInputError(
            f"{option} {out} would overwrite input file(s) {names} with this run's outputs: "
            "choose another output folder"
        )


@contextmanager
def staged_output(out_dir: str | Path, remove: Iterable[str] = ()) -> Iterator[Path]:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"output path {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    except OSError as exc:
        raise InvalidInputError(f"cannot create the output folder {out}: {exc.strerror or exc}") from None  # fmt: skip
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        wrote = {src.relative_to(stage) for src in stage.rglob("*") if src.is_file()}
        root = out.resolve()
        protected = _protected()
        hit = sorted(str(out / w) for w in wrote if protected.covers(out / w))
        if hit:
            raise InvalidInputError(
                f"the outputs would overwrite input file(s) {', '.join(hit[:3])}"
                + (f" (and {len(hit) - 3} more)" if len(hit) > 3 else "")
                + f": nothing was written to {out}; choose another output folder"
            )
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
        for folder in sorted(
            {rel.parent for rel in stale if rel.parent != Path(".")}, reverse=True
        ):
            try:
                (out / folder).rmdir()  # only when the removal emptied it
            except OSError:
                pass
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

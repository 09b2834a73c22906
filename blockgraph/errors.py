"""The blockgraph error hierarchy.

Every error says *what* is wrong, *where* (file, line, field or key) and what was
*expected*; callers catch :class:`BlockgraphError` to handle all of them.

::

    BlockgraphError
    ├── InvalidInputError          bad values or shapes handed to the library
    │   └── FileFormatError        a file that parses but is malformed (names file/line/field)
    │       └── UnsupportedFormatError  a file whose format is not recognised at all
    ├── SensorModelError           a sensor model that cannot be evaluated as asked
    ├── UnderconstrainedError      a block whose parameters the observations cannot fix
    ├── ConvergenceError           an iterative method that failed to converge
    └── SweepError                 an item of a (Dask) sweep failed, or its worker died
                                   (blockgraph.analysis.sweeps; also a RuntimeError)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from difflib import get_close_matches
from pathlib import Path

__all__ = [
    "BlockgraphError",
    "InvalidInputError",
    "FileFormatError",
    "UnsupportedFormatError",
    "SensorModelError",
    "UnderconstrainedError",
    "ConvergenceError",
    "closest_key_hint",
]


class BlockgraphError(Exception):
    """Base class of every error raised by blockgraph."""


class InvalidInputError(BlockgraphError, ValueError):
    """Values, shapes or options that the library cannot accept."""


class FileFormatError(InvalidInputError):
    """A file that could be read but whose content is malformed.

    Attributes ``path``, ``line`` (1-based, or None) and ``field`` (or None) say where.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.line = line
        self.field = field
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field {field!r}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class UnsupportedFormatError(FileFormatError):
    """A file whose format blockgraph does not recognise."""


class SensorModelError(BlockgraphError):
    """A sensor model that cannot be built or evaluated as requested."""


class UnderconstrainedError(BlockgraphError):
    """The observations do not determine some parameters of the block.

    ``free`` lists human-readable names of the free parameters (e.g. ``"img3.a0"``).
    """

    def __init__(self, message: str, free: Sequence[str] = ()) -> None:
        self.free = list(free)
        super().__init__(message)


class ConvergenceError(BlockgraphError):
    """An iterative method did not converge."""


def closest_key_hint(key: str, valid: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest valid key, or ``""``."""
    match = get_close_matches(key, list(valid), n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""

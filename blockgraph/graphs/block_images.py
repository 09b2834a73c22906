"""The images of a block: validation of names and tables, and lookup by name.

Shared by every block kind with one sensor model per image (satellite RPC, rigorous pushbroom):
:func:`index_block_images` checks the image names against the observations, the points and an
optional image → group table (strips, correction groups); :class:`NamedImages` gives
``image_names`` and ``model(name)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Generic, TypeVar

from blockgraph.errors import InvalidInputError, closest_key_hint
from blockgraph.graphs.observations import GroundPoints, ImageObservations
from blockgraph.sensors.base import SensorModel

__all__ = ["NamedImages", "index_block_images"]

M = TypeVar("M", bound=SensorModel)


def index_block_images(
    models: Sequence[SensorModel],
    points: GroundPoints,
    observations: ImageObservations,
    table: Mapping[str, str] | None,
    *,
    table_name: str,
    stems: str,
) -> dict[str, int]:
    """``{image name: index}`` after checking that the block has images with unique names, that
    the observations refer to known images and points and that ``table`` (image → group, named
    ``table_name`` in messages) covers exactly the images; ``stems`` says what the image names
    are the stems of (``"RPC"``, ``"model"``)."""
    names = [m.name for m in models]
    if not names:
        raise InvalidInputError("a block needs at least one image")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InvalidInputError(
            f"duplicate image names {dup} (image names are the {stems} file stems)"
        )
    index = {n: i for i, n in enumerate(names)}
    for name in observations.image_names:
        if name not in index:
            k = observations.image.index(name)
            raise InvalidInputError(
                f"{observations.where(k)} refers to unknown image {name!r}{closest_key_hint(name, names)}; "
                f"images are {names} (the {stems} file stems)"
            )
    known = set(points.ids)
    for k, pid in enumerate(observations.point):
        if pid not in known:
            raise InvalidInputError(
                f"{observations.where(k)} refers to unknown point id {pid!r}{closest_key_hint(pid, points.ids)} "
                "(every observed point needs a row in the points table)"
            )
    if table is not None:
        for img in table:
            if img not in index:
                at = getattr(table, "where", None)  # a table read from a file names its line
                where = at(img) if callable(at) else table_name
                raise InvalidInputError(
                    f"{where}: unknown image {img!r}{closest_key_hint(img, names)} (the {table_name} "
                    f"table names images of the block: {', '.join(names[:3])}{', ...' if len(names) > 3 else ''})"
                )
        missing = [n for n in names if n not in table]
        if missing:
            raise InvalidInputError(
                f"{table_name}: images {missing} are in no {table_name.removesuffix('s')}"
            )
    return index


class NamedImages(Generic[M]):
    """``image_names`` and ``model(name)`` of a block holding ``models`` and ``_image_index``."""

    models: tuple[M, ...]
    _image_index: dict[str, int]

    @property
    def image_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.models)

    def model(self, name: str) -> M:
        try:
            return self.models[self._image_index[name]]
        except KeyError:
            raise InvalidInputError(
                f"unknown image {name!r}{closest_key_hint(name, self.image_names)}"
            ) from None

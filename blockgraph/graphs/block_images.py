"""The images of a block: validation of names and tables, and lookup by name.

Shared by every block kind with one sensor model per image (satellite RPC, rigorous pushbroom):
:func:`index_block_images` checks the image names against the observations, the points and an
optional image → group table (strips, correction groups); :class:`NamedImages` gives
``image_names`` and ``model(name)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Generic, TypeVar

from blockgraph.errors import InvalidInputError, closest_key_hint
from blockgraph.graphs.observations import GroundPoints, ImageObservations
from blockgraph.sensors.base import SensorModel

__all__ = ["NamedImages", "check_block_arguments", "index_block_images"]

M = TypeVar("M", bound=SensorModel)


def index_block_images(
    models: Sequence[SensorModel],
    points: GroundPoints,
    observations: ImageObservations,
    table: Mapping[str, str] | None,
    *,
    table_name: str,
    stems: str,
    block: str = "block",
    model_type: type = SensorModel,
    reader: str = "blockgraph.read_physical_model",
) -> dict[str, int]:
    """``{image name: index}`` after checking that the block has images with unique names, that
    the observations refer to known images and points and that ``table`` (image → group, named
    ``table_name`` in messages) covers exactly the images; ``stems`` says what the image names
    are the stems of (``"RPC"``, ``"model"``).

    First the argument types (a user of the API may pass file paths or a dict): ``models`` a
    sequence of ``model_type`` (read from files with ``reader``), ``points``
    :class:`GroundPoints`, ``observations`` :class:`ImageObservations`, ``table`` a mapping or
    None; ``block`` names the class in messages."""
    check_block_arguments(models, points, observations, table, table_name=table_name, block=block,
                          model_type=model_type, reader=reader)  # fmt: skip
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


def _given(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def check_block_arguments(
    models: object,
    points: object,
    observations: object,
    table: object,
    *,
    table_name: str,
    block: str,
    model_type: type,
    reader: str,
) -> None:
    """:class:`InvalidInputError` naming the argument, what was given and what is expected, for
    arguments of a block of the wrong type (see :func:`index_block_images`)."""
    kind = model_type.__name__
    if isinstance(models, Mapping):
        raise InvalidInputError(
            f"{block}(models=...): expected a sequence of {kind} (each named by its .name), got a "
            f"{type(models).__name__}: pass list(models.values())"
        )
    if isinstance(models, (str, bytes, PathLike)) or not isinstance(models, Sequence):
        raise InvalidInputError(
            f"{block}(models=...): expected a sequence of {kind}, got {_given(models)}: read each "
            f"file with {reader}(path)"
        )
    for i, m in enumerate(models):
        if not isinstance(m, model_type):
            how = f": read it with {reader}(path)" if isinstance(m, (str, PathLike)) else ""
            raise InvalidInputError(
                f"{block}(models=...): models[{i}] is {_given(m)}, expected an instance of {kind}{how}"
            )
    for arg, value, want, read in (
        ("points", points, GroundPoints, "blockgraph.read_points_csv"),
        ("observations", observations, ImageObservations, "blockgraph.read_observations_csv"),
    ):
        if not isinstance(value, want):
            how = f": read the file with {read}(path)" if isinstance(value, (str, PathLike)) else ""
            raise InvalidInputError(
                f"{block}({arg}=...): expected a {want.__name__}, got {_given(value)}{how}"
            )
    if table is not None and not isinstance(table, Mapping):
        raise InvalidInputError(
            f"{block}({table_name}=...): expected a mapping image -> {table_name.removesuffix('s')} "
            f"or None, got {_given(table)}"
        )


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

"""``ImageObservations.where``: a row named with its file, with its line when known (review 9: a
GeoJSON mark's outside-image error named neither, the reader keeping no line numbers)."""

from __future__ import annotations

import numpy as np

from blockgraph.graphs.observations import ImageObservations


def _obs(**kw) -> ImageObservations:  # type: ignore[no-untyped-def]
    return ImageObservations(
        ("a",), ("p",), np.array([1.0]), np.array([2.0]), np.array([0.5]), **kw
    )


def test_where_names_the_file_with_or_without_lines() -> None:
    assert _obs().where(0) == "observation ('a', 'p')"
    assert _obs(source="gcps.geojson").where(0) == "gcps.geojson: observation ('a', 'p')"
    assert _obs(source="obs.csv", lines=(7,)).where(0) == "obs.csv, line 7: observation ('a', 'p')"

"""Inputs the adjustment cannot use stop before the solve with a named error.

A surveyed point that does not project into an image it is observed in made every LM step
invalid (0 iterations, zero corrections, rc 0); an observation outside its image was accepted.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.graphs.pushbroom_block import PushbroomBlock
from blockgraph.sensors.pushbroom import PushbroomModel
from tests.pushbroom.simblock import SimBlock, long_strip, offset_block


@pytest.fixture(scope="module")
def strip() -> PushbroomModel:
    return long_strip()


@pytest.fixture(scope="module")
def sim(strip: PushbroomModel) -> SimBlock:
    return offset_block(strip)


def _moved(sim: SimBlock, j: int, dlon_deg: float = 0.0, dlat_deg: float = 0.0) -> PushbroomBlock:
    b = sim.block
    lon, lat = b.points.lon_deg.copy(), b.points.lat_deg.copy()
    lon[j] += dlon_deg
    lat[j] += dlat_deg
    pts = replace(b.points, lon_deg=lon, lat_deg=lat)
    return PushbroomBlock(b.models, pts, b.observations, b.groups)


def test_a_point_that_does_not_project_is_a_named_error(sim: SimBlock) -> None:
    # Before: the block was accepted, every LM step rejected (one invalid row), rc 0.
    with pytest.raises(InvalidInputError, match=r"point 'g3' \(gcp, lon 29\.99.*image 'strip' \(5000 x 20000 px\).*does not project.*lon/lat order.*ellipsoidal"):  # fmt: skip
        _moved(sim, 3, dlon_deg=10.0)


def test_a_point_projecting_far_outside_the_image_is_a_named_error(sim: SimBlock) -> None:
    # 0.1 deg lon (~7.9 km, ~3700 px) projects beyond the 500 px margin of the 5000 columns.
    with pytest.raises(InvalidInputError, match=r"point 'g5'.*projects through the unadjusted model to col -?\d+\.\d, row .*more than 500 px \(col\) / 2000 px \(row\)"):  # fmt: skip
        _moved(sim, 5, dlon_deg=0.1)
    # A check point too: its accuracy could not be evaluated.
    with pytest.raises(InvalidInputError, match=r"point 'c0' \(check"):
        _moved(sim, sim.block.points.ids.index("c0"), dlat_deg=-2.0)
    # Within the margin (unadjusted attitude errors, here 0.01 deg ~ 370 px) the block is accepted.
    _moved(sim, 5, dlon_deg=0.01)


def test_an_observation_outside_its_image_is_a_named_error(sim: SimBlock) -> None:
    b = sim.block
    o = b.observations
    for arr, value, what in (("col", 60000.0, "col 60000.000"), ("row", -2.0, "row -2.000")):
        bad = getattr(o, arr).copy()
        bad[4] = value
        with pytest.raises(InvalidInputError, match=rf"point '{o.point[4]}' in image 'strip' at .*{what}.*outside the image \(5000 x 20000 px"):  # fmt: skip
            PushbroomBlock(b.models, b.points, replace(o, **{arr: bad}))
    # Up to 1 px beyond the outer pixel edge is accepted.
    edge = o.col.copy()
    edge[4] = 5000 - 0.5 + 0.9
    PushbroomBlock(b.models, b.points, replace(o, col=edge))

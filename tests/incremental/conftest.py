"""Shared small simulated satellite block for the incremental tests (seeded, ~3 s)."""

from __future__ import annotations

import pytest

from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block


@pytest.fixture(scope="session")
def small_sim():
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=24, n_check=20, n_tie=400)
    )
    return simulate_zy3_block(spec, seed=5)


@pytest.fixture(scope="session")
def small_block(small_sim) -> SatelliteBlock:
    s = small_sim
    return SatelliteBlock(
        s.rpcs, s.points.delivered(), s.observations.delivered(s.image_names, list(s.points.ids))
    )

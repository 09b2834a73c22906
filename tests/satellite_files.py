"""A small simulated satellite block written as files (the inputs of `blockgraph adjust satellite`)."""

from __future__ import annotations

from pathlib import Path

from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block


def one_scene_block_files(folder: Path) -> Path:
    """One ZY-3-like scene, 3 views (8 GCPs, 6 check points, 60 ties, seed 5), no DEM: ``folder``."""
    spec = Zy3BlockSpec(
        scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=8, n_check=6, n_tie=60)
    )
    return write_satellite_block(simulate_zy3_block(spec, seed=5), folder, dem=False)

"""Simulated blocks with known truth (seeded with ``np.random.default_rng(seed)``).

* :mod:`.terrain` — synthetic terrain (:func:`make_terrain` → a :class:`~blockgraph.frames.dem.GridDem`
  of ellipsoidal heights).
* :mod:`.observations` — truth containers :class:`SimulatedPoints` / :class:`SimulatedObservations`
  (true and delivered values side by side), projection with visibility, noise and blunders.
* :mod:`.satellite` — ZiYuan-3-like strips of standard scenes (:func:`simulate_zy3_block`) and a
  Kompsat-3A-like scene (:func:`simulate_kompsat3a_block`): rigorous pushbroom truth, RPCs fitted
  to perturbed models, the RPC bias of every observation.
* :mod:`.uav` — frame cameras on a flight plan with GPS noise/jumps, GCP targets and tie points
  (:func:`simulate_uav_block`).
* :mod:`.writers` — the blocks on disk in the formats the adjustment CLIs read, plus ``truth.json``.

Example::

    from blockgraph.simulation import simulate_zy3_block, write_satellite_block
    block = simulate_zy3_block(seed=1)          # passes of 7 and 12 triplet scenes, 10k tie points
    write_satellite_block(block, "zy3_block")   # *_RPC.TXT, points.csv, obs.csv, strips.csv, truth.json
"""

from blockgraph.simulation.observations import SimulatedObservations, SimulatedPoints
from blockgraph.simulation.satellite import (
    Kompsat3aSpec,
    ObservationSpec,
    PerturbationSpec,
    SatelliteBlock,
    SatelliteView,
    SceneTruth,
    Zy3BlockSpec,
    simulate_kompsat3a_block,
    simulate_zy3_block,
)
from blockgraph.simulation.terrain import SyntheticTerrain, TerrainSpec, make_terrain
from blockgraph.simulation.uav import FlightPlan, UavBlock, UavSpec, simulate_uav_block
from blockgraph.simulation.writers import write_satellite_block, write_uav_block

__all__ = [
    "FlightPlan",
    "Kompsat3aSpec",
    "ObservationSpec",
    "PerturbationSpec",
    "SatelliteBlock",
    "SatelliteView",
    "SceneTruth",
    "SimulatedObservations",
    "SimulatedPoints",
    "SyntheticTerrain",
    "TerrainSpec",
    "UavBlock",
    "UavSpec",
    "Zy3BlockSpec",
    "make_terrain",
    "simulate_kompsat3a_block",
    "simulate_uav_block",
    "simulate_zy3_block",
    "write_satellite_block",
    "write_uav_block",
]

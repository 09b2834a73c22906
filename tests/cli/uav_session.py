"""The simulated UAV block the ``blockgraph update`` frame tests adjust into a session folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from blockgraph.cli.main import main
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.simulation.writers import write_uav_block


def adjusted_uav_session(tmp: Path, *extra: str) -> tuple[Any, Path, Path]:
    """A 120 m × 150 m block (4 GCPs, 8 check points, 400 ties, seed 11) written to ``tmp/in`` and
    adjusted by ``blockgraph adjust frame ... extra`` into ``tmp/out``: ``(sim, inputs, out)``."""
    sim = simulate_uav_block(
        UavSpec(plan=FlightPlan(width_m=120.0, length_m=150.0), n_gcp=4, n_check=8, n_tie=400),
        seed=11,
    )
    d = write_uav_block(sim, tmp / "in")
    out = tmp / "out"
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--gcps", str(d / "gcp_list.txt"), "--checks", str(d / "check_list.txt"), *extra,
            "--out", str(out), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    return sim, d, out

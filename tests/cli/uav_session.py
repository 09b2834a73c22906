"""The simulated UAV block the ``blockgraph update`` frame tests adjust into a session folder."""

from __future__ import annotations

import csv
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from blockgraph.cli.main import main
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.simulation.writers import write_uav_block


def uav_block_files(folder: Path) -> tuple[Any, Path]:
    """A 120 m × 150 m block (4 GCPs in EPSG:32632, 8 check points, 400 ties, GPS at 1 m / 2 m,
    seed 11) written to ``folder``: ``(sim, folder)``."""
    sim = simulate_uav_block(
        UavSpec(plan=FlightPlan(width_m=120.0, length_m=150.0), n_gcp=4, n_check=8, n_tie=400),
        seed=11,
    )
    return sim, write_uav_block(sim, folder)


def adjusted_uav_session(tmp: Path, *extra: str) -> tuple[Any, Path, Path]:
    """:func:`uav_block_files` written to ``tmp/in`` and adjusted by ``blockgraph adjust frame
    ... extra`` into ``tmp/out``: ``(sim, inputs, out)``."""
    sim, d = uav_block_files(tmp / "in")
    out = tmp / "out"
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--gcps", str(d / "gcp_list.txt"), "--checks", str(d / "check_list.txt"), *extra,
            "--out", str(out), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    return sim, d, out


def gps_only_session(tmp: Path) -> tuple[Any, Path, Path]:
    """A GPS-only block (3 m / 5 m GPS, no GCP, 6 check points surveyed at 2 cm / 5 cm, seed 3)
    written to ``tmp/in`` and adjusted into ``tmp/out``: the first RTK GCPs move it by metres."""
    sim = simulate_uav_block(
        UavSpec(plan=FlightPlan(width_m=120.0, length_m=150.0), n_gcp=0, n_check=6, n_tie=600,
                gps_sigma_h_m=3.0, gps_sigma_v_m=5.0, gcp_sigma_xy_m=0.02, gcp_sigma_h_m=0.05),
        seed=3,
    )  # fmt: skip
    d = write_uav_block(sim, tmp / "in")
    out = tmp / "out"
    assert main(["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
                 "--checks", str(d / "check_list.txt"), "--out", str(out), "--no-plots"]) == 0  # fmt: skip
    return sim, d, out


def rtk_points_csv(path: Path, sim: Any, ids: Sequence[str]) -> Path:
    """points.csv rows making the simulated points ``ids`` GCPs at their survey, 2 cm / 5 cm."""
    pts = sim.points
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "role", "lon_deg", "lat_deg", "h_m", "sigma_xy_m", "sigma_h_m"])
        for pid in ids:
            j = list(pts.ids).index(pid)
            w.writerow([pid, "gcp", repr(float(pts.surveyed_lon_deg[j])), repr(float(pts.surveyed_lat_deg[j])),
                        repr(float(pts.surveyed_h_m[j])), 0.02, 0.05])  # fmt: skip
    return path


def folder_digest(folder: Path) -> str:
    """SHA-256 over the names and bytes of every file under ``folder`` (a folder left unchanged)."""
    h = hashlib.sha256()
    for f in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(folder)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()

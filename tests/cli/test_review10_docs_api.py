"""Review 10: the README's API tour shows how to adjust a simulated block
(``adjust_satellite(sim.delivered())``), that ``write_satellite_outputs(..., session=True)`` makes
a folder ``blockgraph update`` continues (the default does not), and how to save a FrameSession
after ``add_gcps`` (``save_frame_session``); the lines do what the README says."""

from __future__ import annotations

from pathlib import Path

import pytest

import blockgraph as bg
from blockgraph.cli.main import main
from tests.cli.uav_session import adjusted_uav_session

README = Path(__file__).resolve().parents[2] / "README.md"


def _api_tour() -> str:
    text = README.read_text(encoding="utf-8")
    return text.split("## A short tour of the API", 1)[1].split("```", 2)[1]


def test_the_tour_names_delivered_session_true_and_save_frame_session() -> None:
    tour = _api_tour()
    assert "bg.adjust_satellite(sim.delivered())" in tour
    assert 'bg.write_satellite_outputs(adj, "result/", session=True)' in tour
    assert "the default (session=False) does not (\"not a session folder\")" in " ".join(tour.split())  # fmt: skip
    assert "from blockgraph.solvers.frame_session import open_frame_session, save_frame_session" in tour  # fmt: skip
    assert 'save_frame_session("DIR", fses.result(), **extras)' in tour


def test_a_simulated_block_adjusts_via_delivered_and_session_true_makes_it_updatable(tmp_path: Path, capsys) -> None:  # fmt: skip
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec

    spec = Zy3BlockSpec(
        scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=6, n_check=6, n_tie=100)
    )
    sim = bg.simulate_zy3_block(spec, seed=1)
    adj = bg.adjust_satellite(sim.delivered())
    assert adj.result.converged
    pts = tmp_path / "p.csv"
    pts.write_text("id,role,lon_deg,lat_deg,h_m\n", encoding="utf-8")
    bg.write_satellite_outputs(adj, tmp_path / "plain", plots=False)
    assert main(["update", str(tmp_path / "plain"), "--points", str(pts)]) == 2
    assert "not a session folder" in capsys.readouterr().err
    bg.write_satellite_outputs(adj, tmp_path / "sess", plots=False, session=True)
    assert (tmp_path / "sess" / "session.pkl").is_file()


def test_save_frame_session_after_add_gcps_is_what_open_frame_session_reopens(tmp_path: Path) -> None:  # fmt: skip
    from blockgraph.graphs.frame_block import PointRole
    from blockgraph.solvers.frame_session import open_frame_session, save_frame_session

    _, _, out = adjusted_uav_session(tmp_path)
    fses, extras = open_frame_session(out)
    b = fses.block
    point_index = [j for j, r in enumerate(b.point_roles) if r is PointRole.CHECK][:2]
    rep = fses.add_gcps(point_index, b.control_enu[point_index], 0.02, 0.05)
    assert rep.converged
    save_frame_session(out, fses.result(), **extras)
    again, extras2 = open_frame_session(out)
    assert all(again.block.point_roles[j] is PointRole.GCP for j in point_index)
    assert again.block.control_sigma_h_m[point_index] == pytest.approx([0.02, 0.02])
    assert set(extras2) == set(extras)

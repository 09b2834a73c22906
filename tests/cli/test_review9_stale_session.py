"""Review 9: a new adjustment into a session's output folder replaces that session.

Before: ``adjust pushbroom --out DIR`` into a satellite session's folder left its session.pkl;
``blockgraph update DIR`` then replaced the pushbroom results by a satellite update of the old
session (the pushbroom report archived as history/report_001.json). A re-run of ``adjust
satellite`` kept the old session's history/ beside the new session.
"""

from __future__ import annotations

import json
from pathlib import Path

from blockgraph.analysis.satellite import (
    SatelliteOptions,
    adjust_satellite,
    write_satellite_outputs,
)
from blockgraph.io.outputs import stale_session_outputs


def _block(tmp_path: Path):
    from blockgraph.graphs.satellite_block import SatelliteBlock
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block

    spec = Zy3BlockSpec(
        scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=8, n_check=6, n_tie=60)
    )
    sim = simulate_zy3_block(spec, seed=5)
    return SatelliteBlock(sim.rpcs, sim.points.delivered(),
                          sim.observations.delivered(sim.image_names, list(sim.points.ids)))  # fmt: skip


def test_a_new_adjustment_removes_the_old_session_and_its_history(tmp_path: Path) -> None:
    out = tmp_path / "out"
    adj = adjust_satellite(_block(tmp_path), SatelliteOptions())
    write_satellite_outputs(adj, out, plots=False, session=True)
    (out / "history").mkdir()
    (out / "history" / "report_001.json").write_text("{}")
    (out / "history" / "notes.txt").write_text("the user's")  # not ours: stays
    (out / "frame_session.pkl").write_bytes(b"old")  # another kind of session: stale too
    assert set(stale_session_outputs(out)) == {
        "session.pkl",
        "frame_session.pkl",
        "history/report_001.json",
    }
    write_satellite_outputs(adj, out, plots=False, session=True)  # a re-run of adjust satellite
    assert (out / "session.pkl").is_file() and not (out / "frame_session.pkl").exists()
    assert not (out / "history" / "report_001.json").exists()
    assert (out / "history" / "notes.txt").read_text() == "the user's"
    # results without a session (e.g. the API's default, or a pushbroom run): no session left
    write_satellite_outputs(adj, out, plots=False)
    assert not (out / "session.pkl").exists()
    assert "session" not in json.loads((out / "report.json").read_text())


def test_an_update_keeps_its_session_and_history(tmp_path: Path) -> None:
    out = tmp_path / "out"
    adj = adjust_satellite(_block(tmp_path), SatelliteOptions())
    write_satellite_outputs(adj, out, plots=False, session=True)
    (out / "history").mkdir()
    (out / "history" / "report_001.json").write_text("{}")
    write_satellite_outputs(adj, out, plots=False, fresh=False)  # as `blockgraph update` writes
    assert (out / "session.pkl").is_file() and (out / "history" / "report_001.json").is_file()


def test_a_frame_run_into_a_session_folder_replaces_session_and_plots(tmp_path: Path) -> None:
    """The frame writer: a satellite session.pkl, an old history/ and a residuals.png the run does
    not draw (``--no-plots``; before: the previous block's plot stayed beside the new results)."""
    from blockgraph.analysis.frame_report import frame_accuracy, write_frame_outputs
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from tests.uav.blocks import make_block

    out = tmp_path / "out"
    out.mkdir()
    for name in ("session.pkl", "residuals.png", "dod.png"):
        (out / name).write_bytes(b"old")
    (out / "history").mkdir()
    (out / "history" / "report_003.json").write_text("{}")
    res = adjust_frame_block(make_block(seed=3, n_strips=2, n_per_strip=5, n_points=120).block)
    assert frame_accuracy(res) is not None
    write_frame_outputs(res, out, "EPSG:4979", {}, {"total_s": 0.0}, plots=False)
    assert not any((out / n).exists() for n in ("session.pkl", "residuals.png", "dod.png"))
    assert not (out / "history").exists() and (out / "report.json").is_file()
    # an update (fresh=False) keeps the history it archives into
    (out / "history").mkdir()
    (out / "history" / "report_001.json").write_text("{}")
    write_frame_outputs(res, out, "EPSG:4979", {}, {"total_s": 0.0}, plots=False, fresh=False)
    assert (out / "history" / "report_001.json").is_file()


def test_a_run_of_the_other_kind_into_a_folder_warns_what_stays(tmp_path: Path, caplog) -> None:
    """Review 10: a frame run into a satellite run's folder replaces report.json but leaves its
    points.csv and rpc/; it now says so (console and report.json), and so does a satellite run
    into a frame folder. A satellite run into a satellite folder says nothing."""
    import logging

    from blockgraph.analysis.frame_report import write_frame_outputs
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from tests.uav.blocks import make_block

    out = tmp_path / "out"
    adj = adjust_satellite(_block(tmp_path), SatelliteOptions(bias="shift"))
    with caplog.at_level(logging.WARNING):
        write_satellite_outputs(adj, out, plots=False)
        write_satellite_outputs(adj, out, plots=False)
    assert not [r for r in caplog.records if "held the outputs" in r.getMessage()]
    res = adjust_frame_block(make_block(seed=3, n_strips=2, n_per_strip=5, n_points=120).block)
    with caplog.at_level(logging.WARNING):
        write_frame_outputs(res, out, "EPSG:4979", {}, {"total_s": 0.0}, plots=False)
    msgs = [r.getMessage() for r in caplog.records if "held the outputs" in r.getMessage()]
    assert len(msgs) == 1 and "adjust satellite" in msgs[0] and "points.csv, rpc/" in msgs[0]
    rep = json.loads((out / "report.json").read_text())
    assert rep["blockgraph_report"] == "frame" and msgs[0] in rep["warnings"]
    assert (out / "points.csv").is_file()  # what the warning names: still there
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        write_satellite_outputs(adj, out, plots=False)
    msgs = [r.getMessage() for r in caplog.records if "held the outputs" in r.getMessage()]
    assert len(msgs) == 1 and "adjust frame" in msgs[0] and "cameras.csv" in msgs[0]
    assert msgs[0] in json.loads((out / "report.json").read_text())["warnings"]

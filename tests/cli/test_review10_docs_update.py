"""Review 10: the README and ``blockgraph update --help`` say precisely where a fallback's reason
is (``update.fallback`` exists only after a fallback; an incremental update has
``update.steps[].fallback: null``), how UAV refusals are named (a new check point: the file and
its id, no line; a changed mark: the file and line) and that session files are pickles (open only
trusted ones)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from tests.cli.uav_session import adjusted_uav_session, rtk_points_csv

README = Path(__file__).resolve().parents[2] / "README.md"


def _flat(text: str) -> str:
    return " ".join(text.split())


def _update_help(capsys) -> str:
    with pytest.raises(SystemExit):
        main(["update", "--help"])
    return _flat(capsys.readouterr().out)


def test_readme_and_help_say_where_the_fallback_reason_is(capsys) -> None:
    text = _flat(README.read_text(encoding="utf-8"))
    assert "with a warning and the reason in `update.fallback`." not in text
    assert "An update that ran incrementally has no `update.fallback` key, and its steps say `update.steps[].fallback: null`" in text  # fmt: skip
    assert "That key exists only after a fallback: an update that ran incrementally has none, and its update.steps[].fallback are null" in _update_help(capsys)  # fmt: skip


def test_readme_and_help_say_how_uav_refusals_are_named(capsys) -> None:
    text = _flat(README.read_text(encoding="utf-8"))
    assert "refuse, naming the file and line, what they cannot apply" not in text
    assert "(the message names the file and the point ids, no line)" in text
    help_text = _update_help(capsys)
    assert "refused (file and line named)" not in help_text
    assert "are refused (the file and the point ids named), as are changed marks of pairs the session holds (the --observations / --gcps file and line)" in help_text  # fmt: skip


def test_a_uav_update_refuses_a_new_check_point_by_file_and_id_and_reports_null_step_fallbacks(tmp_path: Path) -> None:  # fmt: skip
    sim, _, out = adjusted_uav_session(tmp_path)
    new = tmp_path / "new_check.csv"
    new.write_text("id,role,lon_deg,lat_deg,h_m\nnewchk,check,8.549,47.37,390\n", encoding="utf-8")
    with pytest.raises(InvalidInputError) as exc:
        from blockgraph.cli.update import update_frame
        from blockgraph.io.tables import read_points_csv

        update_frame(out, read_points_csv(new), None, plots=False, points_source=str(new))
    msg = str(exc.value)
    assert str(new) in msg and "'newchk' (a new check point)" in msg and "line" not in msg
    # an incremental update: no update.fallback, each step's fallback null
    checks = [p for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"]
    assert main(["update", str(out), "--points", str(rtk_points_csv(tmp_path / "rtk.csv", sim, checks[:2])), "--no-plots"]) == 0  # fmt: skip
    update = json.loads((out / "report.json").read_text(encoding="utf-8"))["update"]
    assert "fallback" not in update
    assert update["steps"] and all(st["fallback"] is None for st in update["steps"])


def test_readme_and_help_warn_that_sessions_are_pickles(capsys) -> None:
    text = _flat(README.read_text(encoding="utf-8"))
    assert "**Session files are Python pickles:**" in text
    assert "only update or open session folders you (or someone you trust) wrote" in text
    help_text = _update_help(capsys)
    assert "session.pkl and frame_session.pkl are Python pickles" in help_text
    assert "Only update session folders you (or someone you trust) wrote." in help_text

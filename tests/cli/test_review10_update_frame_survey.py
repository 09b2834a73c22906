"""Review 10b: ``blockgraph update UAV --gcps`` with a check point's survey typed 2 km off showed
the API's message (ENU arrays, ``control_enu[0]``, "the point index is wrong") without the file;
it names the file and the point, says what to check, and leaves the folder unchanged."""

from __future__ import annotations

from pathlib import Path

from blockgraph.cli.main import main
from tests.cli.uav_session import adjusted_uav_session


def test_a_survey_far_from_its_point_is_refused_naming_the_file(tmp_path: Path, capsys) -> None:
    _sim, d, out = adjusted_uav_session(tmp_path, "--quiet")
    lines = (d / "check_list.txt").read_text().splitlines()
    name = lines[1].split()[6]
    rows = []
    for ln in lines[1:]:
        t = ln.split()
        if t[6] == name:
            t[0] = repr(float(t[0]) + 2000.0)  # the easting typed 2 km off
            rows.append(" ".join(x for x in t if not x.startswith("role=")))
    new = tmp_path / "new.txt"
    new.write_text(lines[0] + "\n" + "\n".join(rows) + "\n")
    before = (out / "report.json").read_bytes()
    capsys.readouterr()
    assert main(["update", str(out), "--gcps", str(new), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{new}, point {name!r}: the survey of {name!r} lies 2001 m from" in err
    assert "control_enu" not in err and "check its surveyed coordinates" in err
    assert (out / "report.json").read_bytes() == before and not (out / "history").exists()

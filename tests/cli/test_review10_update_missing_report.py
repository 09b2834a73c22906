"""Review 10: ``blockgraph update DIR`` on a session folder whose report.json is missing ran with
no word and dropped the session's options (``adjust satellite ... --image-sigma 20`` then the
update weighted the new marks at 1 px). It is refused as a damaged one is, satellite and UAV,
naming the file, why it is needed and the remedy; the folder is left as it was."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.graphs.observations import PointRole
from tests.cli.test_update_cli import _adjusted, _checks_as_gcps
from tests.cli.uav_session import adjusted_uav_session, rtk_points_csv


def _refused(argv: list[str], out: Path, capsys) -> str:
    before = sorted(p.name for p in out.rglob("*"))
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert sorted(p.name for p in out.rglob("*")) == before  # nothing archived or written
    return err


def test_satellite_session_without_report_is_refused(tmp_path, capsys) -> None:
    d, out = _adjusted(tmp_path)
    new = _checks_as_gcps(d, slice(0, 2), tmp_path / "new.csv")
    more = _checks_as_gcps(d, slice(2, 4), tmp_path / "more.csv")
    kept = (out / "report.json").read_bytes()
    (out / "report.json").unlink()
    for argv in (
        ["update", str(out), "--points", str(new), "--no-plots"],
        ["update", str(out), "--points", str(new), "--image-sigma", "2", "--no-plots"],
    ):
        err = _refused(argv, out, capsys)
        assert f"{out / 'report.json'}: missing" in err, err
        assert "options its session was run with" in err and "image sigma" in err, err
        assert "re-run `blockgraph adjust satellite" in err, err
    # restored, the update runs; after it, the remedy names the newest archive
    (out / "report.json").write_bytes(kept)
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 0
    (out / "report.json").unlink()
    err = _refused(["update", str(out), "--points", str(more), "--no-plots"], out, capsys)
    assert f"copy {out / 'history' / 'report_001.json'} back" in err, err


def test_satellite_api_update_without_report_is_refused(tmp_path) -> None:
    """The same from update_satellite (the CLI's function) called directly."""
    from blockgraph.cli.update import update_satellite
    from blockgraph.errors import InvalidInputError
    from blockgraph.io.tables import read_points_csv

    d, out = _adjusted(tmp_path)
    new = read_points_csv(_checks_as_gcps(d, slice(0, 2), tmp_path / "new.csv"))
    (out / "report.json").unlink()
    with pytest.raises(InvalidInputError, match=r"report\.json: missing: an update takes"):
        update_satellite(out, new, None, plots=False)
    assert not (out / "history").exists()


@pytest.fixture(scope="module")
def uav(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("r10_uav")
    sim, d, out = adjusted_uav_session(tmp)
    return sim, d, out


def test_uav_session_without_report_is_refused(uav, tmp_path, capsys) -> None:
    sim, d, out0 = uav
    out = tmp_path / "w"
    shutil.copytree(out0, out)
    (out / "report.json").unlink()
    checks = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == PointRole.CHECK.value]  # fmt: skip
    new = rtk_points_csv(tmp_path / "new.csv", sim, checks[:2])
    for argv in (
        ["update", str(out), "--points", str(new), "--no-plots"],
        # an ODM gcp_list with --image-sigma: the path that reads no option from the report
        ["update", str(out), "--gcps", str(d / "check_list.txt"), "--image-sigma", "1", "--no-plots"],
    ):  # fmt: skip
        err = _refused(argv, out, capsys)
        assert (
            f"{out / 'report.json'}: missing" in err and "re-run `blockgraph adjust frame" in err
        ), err
    # the session's own report back: it updates
    shutil.copy(out0 / "report.json", out / "report.json")
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 0
    assert json.loads((out / "report.json").read_text())["update"]["n_updates"] == 1

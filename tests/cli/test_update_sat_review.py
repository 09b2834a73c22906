"""``blockgraph update`` on a satellite session, found in a user-style review: errors name the
file and line of the new rows, a no-op changes nothing, history numbers never collide, stale
plots go, the console shows the GCPs and a rejected survey, the folder argument is checked."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from blockgraph.cli.main import main
from tests.cli.test_update_sat_tables import (  # noqa: F401 (fixture)
    _rows,
    _write,
    sim_dir,  # noqa: F401 (fixture)
    split,
)


def _work(base: Path, tmp_path: Path) -> Path:
    work = tmp_path / "w"
    shutil.copytree(base, work)
    return work


def test_new_rows_are_named_by_file_and_line(split, tmp_path, capsys) -> None:  # noqa: F811
    # Before: "observation ('nosuchimage', 'chk_0000') refers to unknown image" with no file or
    # line (the rows lost their provenance when joined to the session's), "observations already
    # in the block: [(...)]", and "cols -0..16384".
    tmp, base, _batch, new_p, new_o, held = split
    work = _work(base, tmp_path)
    rows = _rows(new_o)
    bad = tmp_path / "bad_obs.csv"
    for change, want in (
        ({"image": "nosuchimage"}, r"bad_obs\.csv, line 3: observation \('nosuchimage', .*unknown image"),
        ({"point": "ghost"}, r"bad_obs\.csv, line 3: observation \(.*'ghost'\).*unknown point"),
        ({"col": "99999"}, r"bad_obs\.csv, line 3: .*lies outside image .*col in \[-0\.5, 16383\.5\]"),
    ):  # fmt: skip
        _write(bad, [rows[0], rows[1] | change] + rows[2:])
        assert main(["update", str(work), "--points", str(new_p), "--observations", str(bad), "--no-plots"]) == 2  # fmt: skip
        err = capsys.readouterr().err
        assert __import__("re").search(want, err), err
    base_obs = _rows(tmp / "base_obs.csv")
    moved = base_obs[0] | {"col": str(float(base_obs[0]["col"]) + 1.0)}
    _write(bad, rows + [moved])
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(bad), "--no-plots"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert (
        f"bad_obs.csv, line {len(rows) + 2}: observation" in err
        and "is already in the block at col" in err
    ), err
    assert not (work / "history").exists()  # every refusal leaves the folder as it was


def test_noop_history_plots_session_key_and_console(split, tmp_path, capsys) -> None:  # noqa: F811
    tmp, base, _batch, new_p, new_o, held = split
    work = _work(base, tmp_path)
    # plots of the previous solution exist (the fixture ran --no-plots: make some)
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(new_o)]) == 0
    out = capsys.readouterr().out
    rep = json.loads((work / "report.json").read_text())
    assert rep["plots"] and all((work / p).is_file() for p in rep["plots"])
    assert rep["session"] == "session.pkl" and rep["update"]["n_updates"] == 1
    assert f"GCPs ({rep['gcps']['count']}):" in out and "outliers:" in out
    # the same rows again (points and observations): nothing to update, nothing rewritten or
    # archived (before: the observations were refused as "already in the block")
    before = (work / "report.json").read_text()
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(new_o), "--no-plots"]) == 0  # fmt: skip
    assert "nothing to update" in capsys.readouterr().out
    assert (work / "report.json").read_text() == before
    assert sorted(p.name for p in (work / "history").iterdir()) == ["report_001.json"]
    # a user deletes the first history entry: the next one must not overwrite a kept one
    (work / "history" / "report_001.json").rename(work / "history" / "report_005.json")
    blunder = tmp_path / "blunder.csv"
    extra = [r for r in _rows(tmp / "base_points.csv") if r["role"] == "check"][:1]
    _write(blunder, [r | {"role": "gcp", "h_m": str(float(r["h_m"]) + 60.0)} for r in extra])
    assert main(["update", str(work), "--points", str(blunder), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert sorted(p.name for p in (work / "history").iterdir()) == [
        "report_005.json",
        "report_006.json",
    ]
    assert json.loads((work / "report.json").read_text())["update"]["n_updates"] == 2  # cumulative
    # --no-plots: the previous solution's plots are gone with it (before: left beside the new report)
    assert not any((work / p).exists() for p in rep["plots"])
    assert json.loads((work / "report.json").read_text()).get("plots") is None
    # the console says the 60 m survey was rejected (before: only "converged" and the checks)
    assert f"rejected the survey of the new GCP(s) {extra[0]['id']}" in out, out


def test_folder_argument_is_checked(tmp_path, capsys) -> None:
    assert main(["update", str(tmp_path / "nope"), "--points", "x.csv"]) == 2
    assert "no such folder" in capsys.readouterr().err
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert main(["update", str(f), "--points", "x.csv"]) == 2
    assert "a file, not an output folder" in capsys.readouterr().err
    assert main(["update", str(tmp_path), "--points", "x.csv"]) == 2
    err = capsys.readouterr().err
    assert "not a session folder" in err and "adjust frame" in err and "image sigma" not in err


def test_broken_pipe_is_not_a_traceback(monkeypatch) -> None:
    import blockgraph.cli.main as m

    def boom(args):
        raise BrokenPipeError

    parser = m.build_parser()
    monkeypatch.setattr(m, "build_parser", lambda: parser)
    args = parser.parse_args(["update", "x"])
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: args)
    monkeypatch.setattr(args, "func", boom, raising=False)
    monkeypatch.setattr("os.dup2", lambda *a: None)
    assert m.main(["update", "x"]) == 1


def test_missing_default_sigma_is_warned_only_when_a_row_needs_it(split, tmp_path, capsys) -> None:  # noqa: F811
    # Before: "records no image sigma ... new observations without sigma_px get 1 px" printed
    # even when every new row gave its sigma_px.
    tmp, base, _batch, new_p, new_o, held = split
    work = _work(base, tmp_path)
    rep_path = work / "report.json"
    rep = json.loads(rep_path.read_text())
    rep["options"].pop("image_sigma_px", None)
    rep_path.write_text(json.dumps(rep))
    rows = _rows(new_o)
    given = _write(tmp_path / "with_sigma.csv", [r | {"sigma_px": "0.7"} for r in rows])
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(given), "--no-plots"]) == 0  # fmt: skip
    assert "records no image sigma" not in capsys.readouterr().err
    work2 = _work(base, tmp_path / "b")
    rep_path2 = work2 / "report.json"
    rep_path2.write_text(json.dumps(rep))
    partly = _write(tmp_path / "partly.csv", [r | {"sigma_px": "0.7"} for r in rows[:-1]] + [rows[-1] | {"sigma_px": ""}])  # fmt: skip
    assert main(["update", str(work2), "--points", str(new_p), "--observations", str(partly), "--no-plots"]) == 0  # fmt: skip
    assert "records no image sigma" in capsys.readouterr().err


def test_a_damaged_report_is_refused_not_archived(tmp_path, capsys) -> None:
    """Before: the update ran with default sigmas (the options are read from report.json) and
    copied the damaged report into history/ as the session's."""
    from tests.cli.test_update_cli import _adjusted, _checks_as_gcps

    d, out = _adjusted(tmp_path)
    new = _checks_as_gcps(d, slice(0, 2), tmp_path / "new.csv")
    (out / "report.json").write_text('{"options": {"image_sigma_px": 0.5,')
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "report.json: cannot be read" in err and "history" in err, err
    assert not (out / "history").exists()


def test_marks_written_again_with_3_decimals_are_the_session_s(split, tmp_path, capsys) -> None:  # noqa: F811
    """Review 9: the session's own marks rewritten with 3 decimals were refused as moved marks,
    the message printing identical col/row (SAME_MARK_PX was 1e-6 px)."""
    tmp, base, _batch, new_p, new_o, held = split
    work = _work(base, tmp_path)
    base_obs = _rows(tmp / "base_obs.csv")
    again = [
        r | {"col": f"{float(r['col']):.3f}", "row": f"{float(r['row']):.3f}"}
        for r in base_obs[:20]
    ]
    bad = tmp_path / "again.csv"
    _write(bad, _rows(new_o) + again)
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(bad), "--no-plots"]) == 0  # fmt: skip

"""Review 10: the ``adjust satellite|pushbroom|frame --help`` texts say what the code does: every
file each command writes (residuals_hist.png for pushbroom, the session and history/ of
satellite and frame, dod.png and dem_of_difference of frame), what --no-plots skips, a
--geoid-undulation text per command (pushbroom takes no ASP .gcp file), an examples section for
frame, and a default (or "required") for every option, as the README promises. Also: a GeoJSON or
.gcp given to ``adjust pushbroom --points`` is refused as satellite-only input (before:
"unknown column '{'")."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from blockgraph.cli.main import build_parser, main

REPO = Path(__file__).resolve().parents[2]


def _sub(kind: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    adjust = sub.choices["adjust"]
    asub = next(a for a in adjust._actions if isinstance(a, argparse._SubParsersAction))
    return asub.choices[kind]


def _help(kind: str) -> str:
    return " ".join(_sub(kind).format_help().split())  # whitespace-insensitive


def _option_help(kind: str, flag: str) -> str:
    p = _sub(kind)
    action = next(a for a in p._actions if flag in a.option_strings)
    return " ".join(p._get_formatter()._expand_help(action).split())


WRITES = {
    "satellite": ("report.json", "residuals.csv", "points.csv", "points.geojson", "rpc/<image>_RPC.TXT",
                  "residuals.png", "residuals_hist.png", "session.pkl", "history/report_NNN.json"),
    "pushbroom": ("report.json", "residuals.csv", "points.csv", "points.geojson", "rpc/<image>_RPC.TXT",
                  "residuals.png", "residuals_hist.png"),
    "frame": ("report.json", "residuals.csv", "cameras.csv", "cameras.geojson", "points.geojson", "colmap/",
              "residuals.png", "dod.png", "dem_of_difference", "frame_session.pkl", "history/report_NNN.json"),
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(WRITES))
def test_help_names_every_file_the_command_writes(kind: str) -> None:
    text = _help(kind)
    for name in WRITES[kind]:
        assert name in text, (kind, name)


def test_pushbroom_help_says_it_writes_no_session() -> None:
    assert "no session.pkl: `blockgraph update` does not continue a pushbroom adjustment" in _help("pushbroom")  # fmt: skip


@pytest.mark.parametrize("kind", ["satellite", "pushbroom"])
def test_no_plots_says_it_skips_both_plots(kind: str) -> None:
    assert _option_help(kind, "--no-plots").startswith("skip both plots, residuals.png and residuals_hist.png")  # fmt: skip


def test_frame_no_plots_says_dod_png_and_not_the_report() -> None:
    h = _option_help("frame", "--no-plots")
    assert "residuals.png and, with --pre-dtm, dod.png" in h
    assert "report.json still has dem_of_difference" in h


def test_geoid_undulation_text_per_command() -> None:
    assert ".gcp" not in _option_help("pushbroom", "--geoid-undulation")
    assert "the surveyed heights of points.csv are geoid" in _option_help("pushbroom", "--geoid-undulation")  # fmt: skip
    sat = _option_help("satellite", "--geoid-undulation")
    assert "ASP .gcp file" in sat and "GeoJSON of GCP marks" in sat


def test_frame_help_has_examples_of_real_commands() -> None:
    text = _sub("frame").format_help()
    assert "\nexamples:\n" in text  # the RawDescription epilog keeps its lines
    assert "  blockgraph adjust frame --opensfm reconstruction.json --tracks tracks.csv --gps opensfm \\\n" in text  # fmt: skip
    assert "blockgraph update result/ --gcps new_gcp_list.txt" in text


@pytest.mark.parametrize("kind", sorted(WRITES))
def test_every_option_states_its_default_or_that_it_is_required(kind: str) -> None:
    p = _sub(kind)
    missing = []
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        h = " ".join(p._get_formatter()._expand_help(action).split())
        if "(default: " not in h and "required" not in h:
            missing.append(action.option_strings[0])
    assert not missing, (kind, missing)


@pytest.mark.parametrize(
    ("kind", "flag", "shown"),
    [
        ("pushbroom", "--position-prior-sigma", "(default: none, no prior)"),
        ("pushbroom", "--attitude-prior-sigma", "(default: none, no prior)"),
        ("satellite", "--bias-prior-sigma", "(default: none, no prior"),
        ("satellite", "--max-iterations", "(default: 50)"),
        ("frame", "--max-iterations", "(default: 100)"),
        ("frame", "--gcp-sigma-h", "(default: 0.02 m)"),
        ("frame", "--dod-min-change", "(default: 0 m)"),
    ],
)
def test_defaults_are_the_codes(kind: str, flag: str, shown: str) -> None:
    assert shown in _option_help(kind, flag)


def test_readme_documents_the_dod_options() -> None:
    readme = " ".join((REPO / "README.md").read_text(encoding="utf-8").split())
    for flag in ("--pre-dtm", "--post-dsm", "--dod-min-change"):
        assert flag in readme, flag
    assert "`report.json` `dem_of_difference`" in readme


def test_satellite_run_writes_what_its_help_lists(tmp_path: Path) -> None:
    """The code is the truth: a satellite run writes exactly the files of its help (and with
    --no-plots none of the two plots)."""
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
    from blockgraph.simulation.writers import write_satellite_block

    spec = Zy3BlockSpec(scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=8, n_check=4, n_tie=40))  # fmt: skip
    d = write_satellite_block(simulate_zy3_block(spec, seed=3), tmp_path / "in")
    base = ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(d / "points.csv"),
            "--observations", str(d / "obs.csv"), "--quiet"]  # fmt: skip
    text = _help("satellite")
    for extra, plots in (((), True), (("--no-plots",), False)):
        out = tmp_path / f"out{plots}"
        assert main([*base, *extra, "--out", str(out)]) == 0
        written = {p.name + ("/" if p.is_dir() else "") for p in out.iterdir()}
        assert written <= {"report.json", "residuals.csv", "points.csv", "points.geojson", "rpc/",
                           "residuals.png", "residuals_hist.png", "session.pkl"}, written  # fmt: skip
        assert {"residuals.png", "residuals_hist.png"} <= written if plots else not written & {"residuals.png", "residuals_hist.png"}  # fmt: skip
        assert all(n.rstrip("/") in text for n in written)
        assert json.loads((out / "report.json").read_text())["session"] == "session.pkl"


@pytest.mark.parametrize(
    ("name", "text", "what"),
    [
        ("gcps.geojson", '{"type": "FeatureCollection", "features": []}', "a GeoJSON file"),
        ("points.json", '\ufeff  [{"id": "a"}]', "JSON (a GeoJSON?)"),
        ("points.csv", '{"type": "FeatureCollection"}', "JSON (a GeoJSON?)"),
        ("marks.gcp", "g1 45.0 5.0 100 1 1 1 img.tif 10 20 1 1\n", "an ASP .gcp file"),
    ],
)
def test_pushbroom_refuses_satellite_only_points_input(tmp_path: Path, capsys, name: str, text: str, what: str) -> None:  # fmt: skip
    pts = tmp_path / name
    pts.write_text(text, encoding="utf-8")
    argv = ["adjust", "pushbroom", "--model", str(tmp_path / "m.XML"), "--points", str(pts),
            "--observations", str(tmp_path / "o.csv"), "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"--points {pts} is {what}: adjust pushbroom takes a points.csv" in err, err
    assert "GeoJSON and ASP .gcp input is for adjust satellite only" in err
    assert "unknown column" not in err


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--post-dsm", "post.tif"], "--post-dsm applies to --pre-dtm, which is not given"),
        (["--dod-min-change", "0.2"], "--dod-min-change applies to --pre-dtm, which is not given"),
        (["--pre-dtm", "pre.tif", "--dod-min-change", "-1"], "--dod-min-change must be a change in metres, 0 or more, got -1.0"),
    ],
)  # fmt: skip
def test_dod_options_are_checked_before_anything_is_read(tmp_path: Path, capsys, extra: list[str], says: str) -> None:  # fmt: skip
    argv = [
        "adjust",
        "frame",
        "--colmap",
        str(tmp_path / "none"),
        *extra,
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 2
    assert says in capsys.readouterr().err

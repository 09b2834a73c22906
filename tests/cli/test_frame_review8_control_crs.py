"""`blockgraph adjust frame` with GCPs or GPS in the wrong place (review 8, defects 1 and 2).

Before: a GCP file given the next UTM zone's CRS line (the GCPs 453 km from the block) adjusted with
exit 0, every GCP mark rejected (excluded_max_px 4e14), ``GCPs: rmse plane n/a`` and no warning;
a GPS CSV with lon and lat swapped (the block ~5000 km from the GCPs) failed with "the robust
adjustment rejected the control that fixes the datum: GCP ... GPS of IMG_0000.JPG", which
blames the control's sigmas. Now both are named input errors before the solve, and report.json
has a ``warnings`` list."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files


@pytest.fixture(scope="module")
def uav_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulated 120 m x 150 m block of tests/cli/uav_session.py (4 GCPs in EPSG:32632, 8
    check points, GPS at 1 m / 2 m, seed 11), as files."""
    return uav_block_files(tmp_path_factory.mktemp("uav") / "in")[1]


def _argv(d: Path, out: Path, *, gps: Path | None = None, gcps: Path | None = None) -> list[str]:
    return ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps or d / "gps.csv"),
            "--gcps", str(gcps or d / "gcp_list.txt"), "--checks", str(d / "check_list.txt"),
            "--out", str(out), "--no-plots"]  # fmt: skip


def _wrong_crs_line(d: Path, path: Path, *, one_mark_each: bool = False) -> Path:
    lines = (d / "gcp_list.txt").read_text().splitlines()
    assert lines[0] == "EPSG:32632"  # the truth: the next zone puts the same numbers ~450 km east
    rows, seen = [], set()
    for ln in lines[1:]:
        name = ln.split()[6]
        if one_mark_each and name in seen:
            continue
        seen.add(name)
        rows.append(ln)
    path.write_text("\n".join(["EPSG:32633", *rows]) + "\n")
    return path


def test_gcps_in_the_wrong_utm_zone_are_an_input_error(uav_inputs: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    bad = _wrong_crs_line(uav_inputs, tmp_path / "gcp_wrongcrs.txt")
    out = tmp_path / "o"
    assert main(_argv(uav_inputs, out, gcps=bad)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and not out.exists()
    assert f"--gcps {bad}" in err and f"--gps {uav_inputs / 'gps.csv'}" in err
    assert "4 of the 4 GCPs" in err
    # the distance, from truth: the same easting/northing one zone (6 deg of longitude) east
    import re

    km = float(re.search(r"lie ([\d.]+) km \(median\)", err).group(1))  # type: ignore[union-attr]
    assert 400.0 < km < 500.0
    assert "CRS line" in err and "lon/lat" in err


def test_gps_with_lon_and_lat_swapped_is_an_input_error_naming_both_files(uav_inputs: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    with (uav_inputs / "gps.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    swapped = tmp_path / "gps_swapped.csv"
    with swapped.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(rows[0])
        for r in rows[1:]:
            w.writerow([r[0], r[2], r[1], *r[3:]])
    assert main(_argv(uav_inputs, tmp_path / "o", gps=swapped)) == 2
    err = capsys.readouterr().err
    assert "rejected the control that fixes the datum" not in err  # (the misleading message before)
    assert f"--gps {swapped}" in err and f"--gcps {uav_inputs / 'gcp_list.txt'}" in err
    assert " km (median)" in err and "lon and lat swapped" in err
    # exchanging x and y brings the two within the block's size (truth: they are the same place)
    import re

    apart = re.search(r"x and y of --gps \S+ exchanged put the two ([\d.]+) (m|km) apart", err)
    assert apart is not None and (apart.group(2) == "m" and float(apart.group(1)) < 300.0)


def test_consistent_inputs_still_adjust_and_report_warnings(
    uav_inputs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "o"
    assert main(_argv(uav_inputs, out)) == 0
    rep = json.loads((out / "report.json").read_text())
    assert isinstance(rep["warnings"], list)
    assert rep["georeferencing"]["warnings"] == [
        w for w in rep["warnings"] if w in rep["georeferencing"]["warnings"]
    ]
    assert rep["gcps"]["rmse_plane_m"] < 0.1  # the truth: 2 cm GCPs, adjusted against them


def test_gcps_whose_every_mark_is_rejected_are_warned_about(tmp_path: Path) -> None:
    """A georeferenced model (no GPS Helmert, as an OpenSfM import) with its GCPs 453 km off (the
    next UTM zone), started at the surveyed coordinates as `adjust frame` starts them: every GCP
    mark projects absurdly and is rejected while the priors stand (no prior outlier). Before:
    exit 0, no word, no ``warnings`` in report.json (the warning wanted prior outliers)."""
    from dataclasses import replace

    import numpy as np

    from blockgraph.analysis.frame_report import write_frame_outputs
    from blockgraph.solvers.frame_adjust import adjust_frame_block
    from tests.uav.blocks import make_block

    b = make_block(seed=11, n_strips=3, n_per_strip=6, n_points=300, n_gcp=6, n_check=6).block
    gcp = b.gcp_mask
    ctrl = b.control_enu.copy()
    ctrl[gcp] += np.array([452.4e3, 17.4e3, -16.1e3])
    pts = np.where(gcp[:, None], ctrl, b.points_enu)
    res = adjust_frame_block(replace(b, control_enu=ctrl, points_enu=pts))
    rep = write_frame_outputs(res, tmp_path / "o", "EPSG:4979", {}, {"total_s": 0.0}, plots=False,
                              warnings=["an input warning"])  # fmt: skip
    assert not res.gcp_outlier.any()  # the priors stand: the solve sits on them
    assert rep["gcps"]["n_observations"] == 0 and rep["gcps"]["n_excluded_observations"] > 0
    # excluded_max_px only over marks within 10 image diagonals of their surveyed point's
    # projection (was 4e14 px on real data); the rest are counted apart (tests/uav/test_frame_report_checks)
    g = rep["gcps"]
    assert g["excluded_max_px"] is None or g["excluded_max_px"] <= 10 * np.hypot(
        b.cameras[0].width_px, b.cameras[0].height_px
    )
    msg = [w for w in rep["warnings"] if "rejected every GCP (6:" in w]
    assert len(msg) == 1 and "every mark of" in msg[0] and "rests on the GPS alone" in msg[0]
    assert rep["warnings"][0] == "an input warning"
    on_disk = json.loads((tmp_path / "o" / "report.json").read_text())
    assert on_disk["warnings"] == rep["warnings"]


def test_report_warnings_hold_the_iteration_limit_and_the_log(uav_inputs: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """report.json ``warnings``: what the run printed as warnings (before: no such key)."""
    out = tmp_path / "o"
    assert main([*_argv(uav_inputs, out), "--max-iterations", "1"]) == 0
    err = capsys.readouterr().err
    rep = json.loads((out / "report.json").read_text())
    assert rep["termination"] == "max_iterations"
    limit = [w for w in rep["warnings"] if "stopped at its iteration limit" in w]
    assert len(limit) == 1 and f"warning: {limit[0]}" in err
    for w in rep["warnings"]:  # every entry was on the console (log records or warning: lines)
        assert w in err


def test_check_points_in_another_crs_are_warned_about(uav_inputs: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """A --checks file with the next UTM zone's CRS line: the check table read 450 km errors as
    accuracy figures, silently (the GCP/GPS test before the solve does not see check points)."""
    lines = (uav_inputs / "check_list.txt").read_text().splitlines()
    assert lines[0] == "EPSG:32632"
    bad = tmp_path / "checks_wrongcrs.txt"
    bad.write_text("\n".join(["EPSG:32633", *lines[1:]]) + "\n")
    argv = _argv(uav_inputs, tmp_path / "o")
    argv[argv.index("--checks") + 1] = str(bad)
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "check points lie" in err and "CRS line or axis order" in err, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert any("check points lie" in w for w in rep["warnings"])
    # the good file: no such warning
    assert main(_argv(uav_inputs, tmp_path / "g")) == 0
    assert "check points lie" not in capsys.readouterr().err


def test_gcps_offset_as_a_whole_from_the_gps_are_said_to_be(uav_inputs: Path, tmp_path: Path, capsys, caplog) -> None:  # fmt: skip
    """Every GCP 60 m east of where the 1 m GPS puts the block (below the pre-solve refusal): the
    datum error listed every rejected GPS (5 kB on a big block) and could only blame the sigmas;
    a warning before the solve now says the GCPs and the GPS disagree as a whole, and the error
    lists at most 8 of each kind."""
    lines = (uav_inputs / "gcp_list.txt").read_text().splitlines()
    rows = []
    for ln in lines[1:]:
        t = ln.split("\t") if "\t" in ln else ln.split()
        t[0] = repr(float(t[0]) + 60.0)
        rows.append("\t".join(t))
    bad = tmp_path / "gcp_shift.txt"
    bad.write_text("\n".join([lines[0], *rows]) + "\n")
    rc = main(_argv(uav_inputs, tmp_path / "o", gcps=bad))
    err = capsys.readouterr().err
    said = [r.getMessage() for r in caplog.records if "disagree as a whole" in r.getMessage()]
    assert said and "mean E 59.6" in said[0], said  # (60 m east, surveyed - intersected)
    if rc == 2:
        assert err.count("GPS of ") <= 8 and "and 4" in err, err  # the rest counted, not listed
    # consistent files: no such warning
    caplog.clear()
    assert main(_argv(uav_inputs, tmp_path / "g")) == 0
    assert not [r for r in caplog.records if "disagree as a whole" in r.getMessage()]

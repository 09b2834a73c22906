"""`blockgraph adjust frame` with GPS heights on another reference than the GCPs (review 8d, C).

Before: GPS altitudes 400 m off (EXIF altitude above the take-off point, or barometric — exactly
what GCPs fix) were refused as "a wrong CRS line ... or lon/lat swapped": the check of the GCPs
against the GPS-georeferenced block refused a horizontal *or* vertical disagreement. Now only a
horizontal one is an input error; a vertical-only one is a warning (console and report.json
``warnings``) naming the GPS altitude reference and --gps-sigma-v."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files


@pytest.fixture(scope="module")
def uav_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulated block of tests/cli/test_frame_review8_control_crs.py, as files."""
    return uav_block_files(tmp_path_factory.mktemp("uav") / "in")[1]


def _shifted_gps(d: Path, path: Path, *, dlon_deg: float = 0.0, dh_m: float = 0.0, sigma_v_m: float | None = None) -> Path:  # fmt: skip
    with (d / "gps.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["image", "x", "y", "z", "sigma_h_m", "sigma_v_m"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(rows[0])
        for r in rows[1:]:
            sv = r[5] if sigma_v_m is None else repr(sigma_v_m)
            w.writerow([r[0], repr(float(r[1]) + dlon_deg), r[2], repr(float(r[3]) + dh_m), r[4], sv])  # fmt: skip
    return path


def _argv(d: Path, out: Path, gps: Path) -> list[str]:
    return ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps),
            "--gcps", str(d / "gcp_list.txt"), "--checks", str(d / "check_list.txt"),
            "--out", str(out), "--no-plots"]  # fmt: skip


def test_gps_heights_400_m_off_adjust_with_a_warning(uav_inputs: Path, tmp_path: Path, capsys, caplog) -> None:  # fmt: skip
    gps = _shifted_gps(uav_inputs, tmp_path / "gps_up.csv", dh_m=400.0)
    out = tmp_path / "o"
    assert main(_argv(uav_inputs, out, gps)) == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert "CRS line" not in err and "swapped" not in err, err
    rep = json.loads((out / "report.json").read_text())
    said = [w for w in rep["warnings"] if "disagree in height" in w]
    assert len(said) == 1, rep["warnings"]
    w = said[0]
    assert w in [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]  # logged
    assert f"--gps {gps}" in w and f"--gcps {uav_inputs / 'gcp_list.txt'}" in w
    assert "4 of the 4 GCPs" in w and "400 m below" in w, w
    assert "take-off point" in w and "--gps-sigma-v" in w and "--gps-crs" in w, w
    assert "sigma_v_m column" in w, w  # (this file gives its sigmas: --gps-sigma-v is its default)
    assert w in rep["georeferencing"]["warnings"]
    # the GCPs fix the heights
    assert rep["gcps"]["rmse_h_m"] < 0.2 and rep["checkpoints"]["rmse_h_m"] < 0.5


def test_a_vertical_sigma_covering_the_offset_is_not_warned_about(uav_inputs: Path, tmp_path: Path) -> None:  # fmt: skip
    gps = _shifted_gps(uav_inputs, tmp_path / "gps_up.csv", dh_m=400.0, sigma_v_m=400.0)
    out = tmp_path / "o"
    assert main(_argv(uav_inputs, out, gps)) == 0
    rep = json.loads((out / "report.json").read_text())
    assert not [w for w in rep["warnings"] if "disagree in height" in w], rep["warnings"]


@pytest.mark.parametrize("dh_m", [0.0, 400.0])
def test_gps_kilometres_off_horizontally_is_still_refused(uav_inputs: Path, tmp_path: Path, capsys, dh_m: float) -> None:  # fmt: skip
    gps = _shifted_gps(uav_inputs, tmp_path / "gps_east.csv", dlon_deg=0.04, dh_m=dh_m)  # ~3 km
    out = tmp_path / "o"
    assert main(_argv(uav_inputs, out, gps)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and not out.exists()
    assert "4 of the 4 GCPs" in err and " km (median)" in err and "CRS line" in err, err
    assert "disagree in height" not in err, err

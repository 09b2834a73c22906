"""Review 10: ``adjust pushbroom --position-prior-sigma`` (m), ``--look-scale-prior-sigma`` (ppm)
and ``--attitude-prior-sigma`` (µrad) are held to a positive, finite, plausible sigma, named by
the flag, before any file is read. Before: none was checked on the command line; 1e-300 ended in
numpy's "Eigenvalues did not converge" traceback, 1e-7 ppm in a weakly determined yaw called
"not determined (sigma 1e+150)"."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import blockgraph.io.physical as physical
from blockgraph.cli.block_run import MIN_PRIOR_SIGMA, SIGMA_FLAG_UNITS
from blockgraph.cli.main import main
from blockgraph.graphs.observations import MIN_SIGMA_M
from blockgraph.io.tables import write_observations_csv, write_points_csv
from tests.pushbroom.simblock import grid_uv, long_strip, simulate

FLAGS = {
    "--position-prior-sigma": ("--position", f"must be at least {MIN_SIGMA_M:g} m"),
    "--look-scale-prior-sigma": (
        "--look-scale",
        f"must be at least {MIN_PRIOR_SIGMA['ppm']:g} ppm",
    ),
    "--attitude-prior-sigma": (None, f"must be at least {MIN_PRIOR_SIGMA['urad']:g} µrad"),
}


def _argv(tmp: Path, flag: str, value: str) -> list[str]:
    needs = FLAGS[flag][0]
    # the files need not exist: the options are checked before anything is read
    return ["adjust", "pushbroom", "--model", str(tmp / "m.XML"), "--points", str(tmp / "p.csv"),
            "--observations", str(tmp / "o.csv"), "--out", str(tmp / "out"), flag, value,
            *([needs] if needs else [])]  # fmt: skip


@pytest.mark.parametrize("flag", sorted(FLAGS))
@pytest.mark.parametrize("value", ["1e-300", "1e-7"])
def test_absurdly_small_priors_are_named_by_their_flag(tmp_path: Path, capsys, flag: str, value: str) -> None:  # fmt: skip
    assert main(_argv(tmp_path, flag, value)) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"error: {flag} {FLAGS[flag][1]}, got {float(value):g}: the best" in err, err
    assert "Eigenvalues" not in err and "option " not in err


@pytest.mark.parametrize("flag", sorted(FLAGS))
@pytest.mark.parametrize("value", ["0", "-2", "nan", "inf"])
def test_non_positive_or_non_finite_priors_are_named(tmp_path: Path, capsys, flag: str, value: str) -> None:  # fmt: skip
    assert main(_argv(tmp_path, flag, value)) == 2
    err = capsys.readouterr().err
    assert f"error: {flag} must be a positive number, got" in err, err


def test_units_of_the_prior_flags() -> None:
    assert {f: SIGMA_FLAG_UNITS[f] for f in FLAGS} == {
        "--position-prior-sigma": "m",
        "--look-scale-prior-sigma": "ppm",
        "--attitude-prior-sigma": "urad",
    }


def test_plausible_priors_at_the_bounds_still_solve(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """The bounds refuse no usable prior: at the bound the parameter is held at zero (its
    sigma at the bound) and the block solves."""
    strip = long_strip()
    sim = simulate([strip], [strip], np.random.default_rng(9), gcp_uv=grid_uv(strip, 4, 6),
                   check_uv=grid_uv(strip, 5, 10, 0.1))  # fmt: skip
    d = tmp_path / "in"
    d.mkdir()
    write_points_csv(d / "points.csv", sim.block.points)
    write_observations_csv(d / "obs.csv", sim.block.observations)
    (d / "strip.XML").write_text("synthetic model\n")
    monkeypatch.setattr(physical, "read_physical_model", lambda p: strip)
    low = f"{MIN_PRIOR_SIGMA['ppm']:g}"
    argv = ["adjust", "pushbroom", "--model", str(d / "strip.XML"), "--points", str(d / "points.csv"),
            "--observations", str(d / "obs.csv"), "--look-scale", "--look-scale-prior-sigma", low,
            "--position", "--position-prior-sigma", f"{MIN_SIGMA_M:g}", "--no-rpc", "--no-plots", "--quiet",
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    img = json.loads((tmp_path / "out" / "report.json").read_text())["images"]["strip"]
    assert img["sigmas"]["look_scale_ppm"] <= MIN_PRIOR_SIGMA["ppm"]
    assert abs(img["parameters"]["look_scale_ppm"]) < 1e-6

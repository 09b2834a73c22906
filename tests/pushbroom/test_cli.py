"""``blockgraph adjust pushbroom`` contract on a real Pleiades DIMAP physical model.

Observations come from the file's model with a known attitude correction (the truth); the CLI,
given the file, must recover it, write the satellite adjustment's outputs, and stop on bad input
or an under-determined set-up with a named error and no outputs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.adjust_pushbroom import register_adjust
from blockgraph.errors import BlockgraphError, UnderconstrainedError
from blockgraph.io import read_rpc
from blockgraph.io.physical import read_physical_model

NAME = "PHRDIMAP_P1BP--2018122638935449CP"
TRUTH_URAD = np.array([12.0, -8.0, 20.0])


def _run(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    register_adjust(p.add_subparsers(dest="kind"))
    args = p.parse_args(["pushbroom", *argv, "--quiet"])
    return int(args.func(args))


@pytest.fixture(scope="module")
def inputs(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    path = shared_data / "pleiades_shareloc" / "physical_model" / f"{NAME}.XML"
    model = read_physical_model(path)
    base = model.identity_correction(0, 0)
    truth = model.with_correction(base.with_vector(np.r_[TRUTH_URAD * 1e-6, np.zeros(4)]))
    rng = np.random.default_rng(2)
    n = 40
    col = rng.uniform(100, model.n_cols - 100, n)
    row = rng.uniform(100, model.n_rows - 100, n)
    h = rng.uniform(0, 400, n)
    lon, lat = truth.ground_from_image(col, row, h)
    d = tmp_path_factory.mktemp("pb")
    roles = ["gcp" if k < 12 else "check" for k in range(n)]
    pts = ["id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m"]
    pts += [
        f"p{k},{roles[k]},{float(lon[k])!r},{float(lat[k])!r},{float(h[k])!r},0.05,0.05"
        for k in range(n)
    ]
    (d / "points.csv").write_text("\n".join(pts) + "\n")
    c = col + rng.normal(0, 0.1, n)
    r = row + rng.normal(0, 0.1, n)
    obs = ["image,point,col,row,sigma_px"] + [
        f"{NAME},p{k},{float(c[k])!r},{float(r[k])!r},0.1" for k in range(n)
    ]
    (d / "obs.csv").write_text("\n".join(obs) + "\n")
    return path, d / "points.csv", d / "obs.csv"


def test_cli_recovers_the_attitude_and_writes_the_outputs(inputs, tmp_path: Path) -> None:
    model, pts, obs = inputs
    out = tmp_path / "out"
    assert _run(["--model", str(model), "--points", str(pts), "--observations", str(obs), "--out", str(out)]) == 0  # fmt: skip
    for f in ("report.json", "residuals.csv", "points.csv", f"rpc/{NAME}_RPC.TXT", "residuals.png"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "report.json").read_text())
    for key in ("options", "checkpoints", "gcps", "images", "termination", "iterations", "initial_cost",
                "final_cost", "outliers", "timing", "rpc_fit_max_px"):  # fmt: skip
        assert key in rep, key
    for key in ("count", "rmse_col_px", "rmse_row_px", "rmse_px", "rmse_x_m", "rmse_y_m", "rmse_plane_m", "rmse_h_m", "rmse_3d_m"):  # fmt: skip
        assert key in rep["checkpoints"], key
    assert rep["options"]["attitude_order"] == 0 and rep["options"]["image_sigma_px"] == 1.0
    img = rep["images"][NAME]
    for q, n in enumerate(("roll_0_urad", "pitch_0_urad", "yaw_0_urad")):
        assert abs(img["parameters"][n] - TRUTH_URAD[q]) < 3 * img["sigmas"][n] + 1e-3, (n, img)
    assert rep["checkpoints"]["rmse_px"] < 0.3 and rep["checkpoints"]["count"] == 28
    assert rep["rpc_fit_max_px"] < 0.01
    # The regenerated RPC reproduces the adjusted model at the check points.
    rpc = read_rpc(out / "rpc" / f"{NAME}_RPC.TXT")
    lines = (out / "residuals.csv").read_text().splitlines()
    assert (
        lines[0]
        == "image,point,role,dcol_px,drow_px,weight,outlier,dcol_surveyed_px,drow_surveyed_px,prior_outlier"
        and len(lines) == 41
    )
    p = np.genfromtxt(pts, delimiter=",", names=True, dtype=None, encoding="utf-8")
    o = np.genfromtxt(obs, delimiter=",", names=True, dtype=None, encoding="utf-8")
    c, r = rpc.image_from_ground(p["lon_deg"], p["lat_deg"], p["h_m"])
    assert np.sqrt(np.mean((o["col"] - c) ** 2 + (o["row"] - r) ** 2)) < 0.3


def test_cli_names_free_parameters_and_writes_nothing(inputs, tmp_path: Path) -> None:
    model, pts, obs = inputs
    out = tmp_path / "out"
    with pytest.raises(UnderconstrainedError, match="_3_urad"):
        _run(["--model", str(model), "--points", str(pts), "--observations", str(obs), "--gcps", "p0", "p1",
              "--attitude-order", "3", "--out", str(out)])  # fmt: skip
    assert not out.exists()


def test_cli_unknown_image_is_a_named_error(inputs, tmp_path: Path) -> None:
    model, pts, obs = inputs
    bad = tmp_path / "obs.csv"
    bad.write_text(obs.read_text().replace(f"{NAME},p3,", "PHRDIMAP_X,p3,"))
    with pytest.raises(BlockgraphError, match="unknown image 'PHRDIMAP_X'"):
        _run(["--model", str(model), "--points", str(pts), "--observations", str(bad), "--out", str(tmp_path / "o")])  # fmt: skip


def test_cli_position_bias_without_prior_stops_with_the_pushbroom_advice(
    inputs, tmp_path: Path
) -> None:
    # Before: rc 0 with roll ~1e4 µrad traded against ~1e4 m across-track (check 3.5 px vs 0.6 px).
    model, pts, obs = inputs
    out = tmp_path / "out"
    with pytest.raises(
        UnderconstrainedError, match="ground-equivalent sigma.*--position-prior-sigma"
    ) as exc:
        _run(["--model", str(model), "--points", str(pts), "--observations", str(obs), "--position",
              "--no-rpc", "--out", str(out)])  # fmt: skip
    assert f"{NAME}.across_m" in exc.value.free and not out.exists()
    assert _run(["--model", str(model), "--points", str(pts), "--observations", str(obs), "--position",
                 "--position-prior-sigma", "5", "--no-rpc", "--no-plots", "--out", str(out)]) == 0  # fmt: skip


def test_cli_rejects_a_gcp_blundered_by_2_km_inside_the_image(inputs, tmp_path: Path) -> None:
    model, pts, obs = inputs
    rows = pts.read_text().splitlines()
    f = rows[1].split(",")  # p0, a GCP: 2 km east (~4000 px, inside the 40000 columns)
    f[2] = repr(float(f[2]) + 2000.0 / (111320.0 * float(np.cos(np.radians(float(f[3]))))))
    bad = tmp_path / "points.csv"
    bad.write_text("\n".join([rows[0], ",".join(f), *rows[2:]]) + "\n")
    out = tmp_path / "out"
    assert _run(["--model", str(model), "--points", str(bad), "--observations", str(obs), "--no-rpc",
                 "--no-plots", "--out", str(out)]) == 0  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    flagged = [ln.split(",")[1] for ln in (out / "residuals.csv").read_text().splitlines()[1:] if ln.endswith(",true")]  # fmt: skip
    assert flagged == ["p0"], flagged
    # named as the satellite adjustment names it (before: in residuals.csv only)
    assert rep["gcps"]["rejected"] == ["p0"], rep["gcps"]
    assert any("p0" in w and "rejected" in w for w in rep["warnings"]), rep["warnings"]
    img = rep["images"][NAME]
    for q, n in enumerate(("roll_0_urad", "pitch_0_urad", "yaw_0_urad")):
        assert abs(img["parameters"][n] - TRUTH_URAD[q]) < 3 * img["sigmas"][n] + 1e-3, (n, img)
    assert rep["checkpoints"]["rmse_px"] < 0.3


def test_cli_reports_the_rpc_fit_height_range_and_warns_a_coarse_fit(inputs, tmp_path: Path, capsys, monkeypatch) -> None:  # fmt: skip
    """report.json says over which heights the regenerated RPC was fitted (the survey's ± 500 m,
    before: only in a docstring), and a fit worse than 0.1 px is a warning on stderr (before: a
    number at the end of the summary line)."""
    model, pts, obs = inputs
    out = tmp_path / "out"
    assert _run(["--model", str(model), "--points", str(pts), "--observations", str(obs), "--out", str(out), "--no-plots"]) == 0  # fmt: skip
    lo, hi = json.loads((out / "report.json").read_text())["images"][NAME]["rpc_fit"][
        "fit_h_range_m"
    ]
    assert lo <= -400.0 and hi >= 800.0 and hi - lo < 2000.0  # survey heights 0..400 m ± 500 m
    err = capsys.readouterr().err
    assert "warning: the RPC fitted" not in err and "is not WGS84" not in err  # an Earth model
    assert (
        json.loads((out / "report.json").read_text())["images"][NAME]["ellipsoid"]["a_m"]
        == 6378137.0
    )
    assert json.loads((out / "points.geojson").read_text())["type"] == "FeatureCollection"  # Earth
    coarse = ["--model", str(model), "--points", str(pts), "--observations", str(obs), "--out", str(tmp_path / "c"),
              "--no-plots", "--rpc-grid", "4", "4"]  # fmt: skip
    import blockgraph.cli.adjust_pushbroom as cli

    monkeypatch.setattr(cli, "RPC_FIT_WARN_PX", 0.005)  # this smooth model fits to 0.01 px even so
    assert _run(coarse) == 0
    rep = json.loads((tmp_path / "c" / "report.json").read_text())
    err = capsys.readouterr().err
    assert rep["rpc_fit_max_px"] > 0.005, rep["rpc_fit_max_px"]  # a 4x4x4 grid: coarser
    assert f"warning: the RPC fitted to {NAME}'s adjusted model" in err
    # and report.json keeps it (the pushbroom report had no warnings)
    assert any(w.startswith(f"the RPC fitted to {NAME}'s adjusted model") for w in rep["warnings"])

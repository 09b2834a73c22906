"""The ``blockgraph adjust satellite`` contract: options, output files, report keys, named errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block

REPORT_KEYS = {
    "count",
    "rmse_col_px",
    "rmse_row_px",
    "rmse_px",
    "rmse_x_m",
    "rmse_y_m",
    "rmse_plane_m",
    "rmse_h_m",
    "rmse_3d_m",
}


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=12, n_check=20, n_tie=300)
    )
    sim = simulate_zy3_block(spec, seed=3)
    return write_satellite_block(sim, tmp_path_factory.mktemp("sim"))


def _args(d: Path, out: Path, *extra: str) -> list[str]:
    return ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(d / "points.csv"),
            "--observations", str(d / "obs.csv"), "--out", str(out), "--quiet", *extra]  # fmt: skip


def test_outputs_and_report_contract(sim_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert (
        main(_args(sim_dir, out, "--strips", str(sim_dir / "strips.csv"), "--bias", "affine")) == 0
    )
    printed = capsys.readouterr().out
    assert "check points (20)" in printed
    for name in ("report.json", "residuals.csv", "points.csv", "residuals.png"):
        assert (out / name).is_file(), name
    report = json.loads((out / "report.json").read_text())
    assert report["options"]["bias"] == "affine" and report["options"]["robust"] == "tukey"
    assert report["options"]["image_sigma_px"] == 1.0
    assert report["options"]["gcp_sigma_xy_m"] == 0.5 and report["options"]["gcp_sigma_h_m"] == 1.0
    for key in ("checkpoints", "gcps"):
        assert REPORT_KEYS <= set(report[key])
    assert report["checkpoints"]["count"] == 20
    assert (
        report["checkpoints"]["rmse_px"] < 1.5 < report["checkpoints_before_adjustment"]["rmse_px"]
    )
    for key in (
        "termination",
        "iterations",
        "initial_cost",
        "final_cost",
        "outliers",
        "timing",
        "rpc_writeback_max_px",
        "images",
    ):
        assert key in report
    assert {"total_s", "solve_s"} <= set(report["timing"])
    ties = report["ties"]  # the tie points' solve residuals (simulated at 0.3 px per axis)
    assert ties["count"] == 300 and ties["n_observations"] > 600
    assert 0.2 < ties["rmse_px"] < 0.8 and ties["max_px"] >= ties["rmse_px"]
    assert "tie points (300," in printed
    assert report["rpc_writeback_max_px"] <= 0.01
    assert len(report["strips"]) == 3  # fwd, nad, bwd strips of one pass
    images = sorted(p.stem.removesuffix("_RPC") for p in sim_dir.glob("*_RPC.TXT"))
    assert sorted(report["images"]) == images
    assert sorted(p.name for p in (out / "rpc").iterdir()) == [f"{n}_RPC.TXT" for n in images]
    with open(out / "residuals.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["image", "point", "role", "dcol_px", "drow_px", "weight", "outlier",
                            "dcol_surveyed_px", "drow_surveyed_px", "prior_outlier"]  # fmt: skip
    with open(out / "points.csv", newline="") as fh:
        prow = list(csv.DictReader(fh))
    assert list(prow[0]) == [
        "id",
        "role",
        "lon_deg",
        "lat_deg",
        "h_m",
        "sigma_x_m",
        "sigma_y_m",
        "sigma_h_m",
    ]
    assert {r["role"] for r in prow} == {"gcp", "tie", "check"}
    assert all(np.isfinite(float(r["lon_deg"])) for r in prow)


def test_adjusted_rpcs_are_read_back_by_rpcm(sim_dir: Path, tmp_path: Path) -> None:
    rpcm = pytest.importorskip("rpcm")
    from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite
    from blockgraph.graphs.satellite_block import SatelliteBlock
    from blockgraph.io import read_rpc
    from blockgraph.io.tables import read_observations_csv, read_points_csv

    out = tmp_path / "o"
    assert main(_args(sim_dir, out, "--bias", "affine")) == 0
    models = tuple(read_rpc(p) for p in sorted(sim_dir.glob("*_RPC.TXT")))
    block = SatelliteBlock(
        models, read_points_csv(sim_dir / "points.csv"), read_observations_csv(sim_dir / "obs.csv")
    )
    adj = adjust_satellite(block, SatelliteOptions(), write_back_rpcs=False)
    rng = np.random.default_rng(0)
    for m in models:
        ref = rpcm.rpc_from_rpc_file(str(out / "rpc" / f"{m.name}_RPC.TXT"))
        lon = m.lon_off + 0.9 * m.lon_scale * rng.uniform(-1, 1, 500)
        lat = m.lat_off + 0.9 * m.lat_scale * rng.uniform(-1, 1, 500)
        h = m.h_off + 0.9 * m.h_scale * rng.uniform(-1, 1, 500)
        c1, r1 = adj.models[m.name].image_from_ground(lon, lat, h)
        c2, r2 = ref.projection(lon, lat, h)
        assert np.max(np.hypot(c2 - c1, r2 - r1)) < 0.01


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: (d / "obs.csv").write_text(
                (d / "obs.csv").read_text().replace("zy3_p0_nad_s00,", "zy3_p0_nad_s0O,", 1)
            ),
            "unknown image 'zy3_p0_nad_s0O'",
        ),
        (
            lambda d: (d / "obs.csv").write_text(
                (d / "obs.csv").read_text() + "zy3_p0_nad_s00,nosuchpoint,1,2,1\n"
            ),
            "unknown point id 'nosuchpoint'",
        ),
        (
            lambda d: (d / "points.csv").write_text(
                (d / "points.csv").read_text().replace("gcp_0001,gcp,", "gcp_0001,gcp,nan_x", 1)
            ),
            "points.csv",
        ),
    ],
)
def test_bad_inputs_exit_2_with_a_named_error(
    sim_dir: Path, tmp_path: Path, capsys, edit, message
) -> None:
    d = tmp_path / "in"
    d.mkdir()
    for p in sim_dir.iterdir():
        (d / p.name).write_bytes(p.read_bytes())
    edit(d)
    out = tmp_path / "out"
    assert main(_args(d, out)) == 2
    err = capsys.readouterr().err
    assert message in err
    assert not (out / "report.json").exists()


def test_single_image_summary_has_no_nan_height(sim_dir: Path, tmp_path: Path, capsys) -> None:
    """One image cannot intersect its check points: the summary gives the plane error at the
    surveyed height and says why there is no height (report.json: null), never "height nan m"."""
    rpc = sorted(sim_dir.glob("*_RPC.TXT"))[0]
    name = rpc.stem.removesuffix("_RPC")
    obs = tmp_path / "obs.csv"
    lines = (sim_dir / "obs.csv").read_text().splitlines()
    obs.write_text(
        "\n".join([lines[0]] + [ln for ln in lines[1:] if ln.split(",")[0] == name]) + "\n"
    )
    seen = {ln.split(",")[1] for ln in obs.read_text().splitlines()[1:]}
    pts = tmp_path / "points.csv"
    plines = (sim_dir / "points.csv").read_text().splitlines()
    pts.write_text(
        "\n".join([plines[0]] + [ln for ln in plines[1:] if ln.split(",")[0] in seen]) + "\n"
    )
    out = tmp_path / "out"
    args = ["adjust", "satellite", "--rpc", str(rpc), "--points", str(pts), "--observations", str(obs),
            "--bias", "shift", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "nan" not in printed
    assert "no height: the check points are seen by one image" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["checkpoints"]["rmse_h_m"] is None and report["checkpoints"]["rmse_plane_m"] > 0


def test_a_check_point_without_observations_is_named_not_silently_dropped(
    sim_dir: Path, tmp_path: Path, caplog
) -> None:
    plines = (sim_dir / "points.csv").read_text().splitlines()
    first = next(ln for ln in plines[1:] if ",check," in ln).split(",")
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join(plines + [",".join(["never_seen", "check", *first[2:]])]) + "\n")
    args = _args(sim_dir, tmp_path / "out", "--bias", "shift")
    args[args.index(str(sim_dir / "points.csv"))] = str(pts)
    assert main(args) == 0
    assert (
        "1 check point(s) have no image observation and are not evaluated: never_seen"
        in caplog.text
    )


def test_residuals_csv_shows_a_rejected_gcp_against_its_survey(
    sim_dir: Path, tmp_path: Path
) -> None:
    """A GCP surveyed 30 m off: Tukey rejects its ground prior, so its rays fit the adjusted point
    (small dcol/drow); the surveyed columns and prior_outlier show the blunder, as report.json."""
    plines = (sim_dir / "points.csv").read_text().splitlines()
    k = next(i for i, ln in enumerate(plines) if ",gcp," in ln)
    f = plines[k].split(",")
    f[2] = repr(float(f[2]) + 30.0 / (111_320.0 * float(np.cos(np.radians(float(f[3]))))))
    plines[k] = ",".join(f)
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join(plines) + "\n")
    out = tmp_path / "out"
    args = _args(sim_dir, out, "--bias", "affine")
    args[args.index(str(sim_dir / "points.csv"))] = str(pts)
    assert main(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert {"image": None, "point": f[0]} in report["outliers"]
    with open(out / "residuals.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    mine = [r for r in rows if r["point"] == f[0]]
    assert mine and all(r["prior_outlier"] == "true" for r in mine)
    assert all(abs(float(r["dcol_px"])) < 3.0 for r in mine)  # the rays fit the adjusted point
    assert (
        max(np.hypot(float(r["dcol_surveyed_px"]), float(r["drow_surveyed_px"])) for r in mine)
        > 5.0
    )
    others = [r for r in rows if r["role"] == "gcp" and r["point"] != f[0]]
    assert others and all(r["prior_outlier"] == "false" for r in others)
    assert all(r["dcol_surveyed_px"] == "" for r in rows if r["role"] != "gcp")


def test_a_solve_stopped_at_its_iteration_limit_is_warned_about(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """Before: exit 0 and only the summary's first word ("termination max_iterations") said so."""
    assert main(_args(sim_dir, tmp_path / "o", "--max-iterations", "1")) == 0
    err = capsys.readouterr().err
    assert "warning: the adjustment stopped at its iteration limit after" in err
    assert "raise --max-iterations" in err
    assert main(_args(sim_dir, tmp_path / "o2")) == 0
    assert "iteration limit" not in capsys.readouterr().err


@pytest.mark.parametrize("bias", ["affine", "poly2", "shift-drift"])
def test_report_bias_parameters_can_be_reapplied(sim_dir: Path, tmp_path: Path, bias: str) -> None:
    """report.json holds each image's bias frame and basis: raw RPC + Σ a_n φ_n(u, v) from the
    report alone reproduces the written-back adjusted RPC (before: the frame was nowhere)."""
    from blockgraph.io import read_rpc

    out = tmp_path / "o"
    assert main(_args(sim_dir, out, "--bias", bias, "--no-plots")) == 0
    rep = json.loads((out / "report.json").read_text())
    rng = np.random.default_rng(1)
    for rpc_path in sorted(sim_dir.glob("*_RPC.TXT"))[:2]:
        raw = read_rpc(rpc_path)
        name = raw.name
        img = rep["images"][name]
        fr, par = img["bias_frame"], img["parameters_px"]
        lon = raw.lon_off + rng.uniform(-0.5, 0.5, 20) * raw.lon_scale
        lat = raw.lat_off + rng.uniform(-0.5, 0.5, 20) * raw.lat_scale
        h = raw.h_off + rng.uniform(-0.3, 0.3, 20) * raw.h_scale
        c, r = raw.image_from_ground(lon, lat, h)
        u = (c + fr["offset_col_px"] - fr["col0_px"]) / fr["scale_px"]
        v = (r + fr["offset_row_px"] - fr["row0_px"]) / fr["scale_px"]
        phi = {"1": np.ones_like(u), "u": u, "v": v, "u*v": u * v, "u^2": u * u, "v^2": v * v}
        names = list(par)
        n = len(fr["basis"])
        dc = sum(par[names[q]] * phi[f] for q, f in enumerate(fr["basis"]))
        dr = sum(par[names[n + q]] * phi[f] for q, f in enumerate(fr["basis"]))
        adj = read_rpc(out / "rpc" / f"{name}_RPC.TXT")
        c2, r2 = adj.image_from_ground(lon, lat, h)
        assert np.abs(c + dc - c2).max() < 1e-3 and np.abs(r + dr - r2).max() < 1e-3


def test_no_height_for_parallel_rays_is_not_blamed_on_a_single_image(capsys) -> None:
    """Check points seen by two images of one acquisition (pan + MS: measured on the real IKONOS
    pair) have no intersected height; the summary said they were "seen by one image"."""
    import math
    import time
    from types import SimpleNamespace

    from blockgraph.cli.block_run import print_summary

    sol = SimpleNamespace(termination=SimpleNamespace(value="gradient"), iterations=3, initial_cost=2.0,
                          final_cost=1.0, outliers=np.zeros(1, bool), gcp_outliers=np.zeros(0, bool))  # fmt: skip
    acc = SimpleNamespace(
        count=2, n_observations=4, rmse_px=0.5, rmse_plane_m=1.0, rmse_h_m=math.nan
    )
    gcps = SimpleNamespace(count=0)
    print_summary(sol, acc, acc, gcps, details=(), outliers_note="", out=Path("o"), t0=time.perf_counter(), solve_s=0.1)  # type: ignore[arg-type]  # fmt: skip
    printed = capsys.readouterr().out
    assert "no height: their rays are too nearly parallel" in printed and "one image" not in printed


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [("--image-sigma", "-1", "--image-sigma must be a positive number, got -1.0"),
     ("--gcp-sigma-xy", "0", "--gcp-sigma-xy must be a positive number, got 0.0"),
     ("--tukey-threshold", "nan", "--tukey-threshold must be a positive number"),
     ("--max-iterations", "0", "--max-iterations must be at least 1, got 0")],
)  # fmt: skip
def test_bad_option_values_are_named_by_their_flag(sim_dir: Path, tmp_path: Path, capsys, flag: str, value: str, message: str) -> None:  # fmt: skip
    """Before: --image-sigma -1 was accepted when obs.csv gives every sigma, else blamed on
    "obs.csv, line 2"; the others named internal option names."""
    assert main(_args(sim_dir, tmp_path / "o", flag, value)) == 2
    err = capsys.readouterr().err
    assert message in err and "obs.csv" not in err


def test_points_left_out_of_the_solve_are_named_on_the_console(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    d = tmp_path / "in"
    d.mkdir()
    for f in sim_dir.glob("*_RPC.TXT"):
        (d / f.name).write_bytes(f.read_bytes())
    pts = (sim_dir / "points.csv").read_text().rstrip("\n") + "\nlonely_tie,tie,,,,,\n"
    (d / "points.csv").write_text(pts)
    obs = (sim_dir / "obs.csv").read_text().splitlines()
    first = obs[1].split(",")
    (d / "obs.csv").write_text(
        "\n".join(obs + [",".join([first[0], "lonely_tie", *first[2:]])]) + "\n"
    )
    assert main(_args(d, tmp_path / "o")) == 0
    printed = capsys.readouterr().out
    assert "left out of the solve: 1 tie point(s) seen in fewer than two images" in printed
    assert "lonely_tie" in printed


def test_dem_options_that_would_be_ignored_are_said(sim_dir: Path, tmp_path: Path, capsys) -> None:
    """Before: --dem without virtual strips and --dem-geoid-offset without --dem were ignored
    silently; an SRTM tile without --dem-geoid-offset was told to pass an API argument."""
    assert main(_args(sim_dir, tmp_path / "o", "--dem-geoid-offset", "40")) == 2
    assert "--dem-geoid-offset applies to --dem, which is not given" in capsys.readouterr().err
    assert main(_args(sim_dir, tmp_path / "o", "--dem", str(sim_dir / "dem.tif"))) == 0
    assert f"warning: --dem {sim_dir / 'dem.tif'} is not used" in capsys.readouterr().err
    hgt = tmp_path / "N34E109.hgt"  # SRTM: orthometric heights, needs the undulation
    hgt.write_bytes(np.full((1201, 1201), 500, dtype=">i2").tobytes())
    argv = _args(
        sim_dir, tmp_path / "o", "--strips", str(sim_dir / "strips.csv"), "--dem", str(hgt)
    )
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "give --dem-geoid-offset N" in err and "geoid_offset_m" not in err


def test_geoid_heights_of_the_survey_are_made_ellipsoidal(sim_dir: Path, tmp_path: Path) -> None:
    """points.csv with heights above the geoid (H = h - N) and --geoid-undulation N gives the
    ellipsoidal run's solution; report.json records N (before: no way to declare them)."""
    d = tmp_path / "in"
    d.mkdir()
    for f in list(sim_dir.glob("*_RPC.TXT")) + [sim_dir / "obs.csv"]:
        (d / f.name).write_bytes(f.read_bytes())
    n_geoid = 31.5
    with (sim_dir / "points.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        if r["h_m"]:
            r["h_m"] = repr(float(r["h_m"]) - n_geoid)
    with (d / "points.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    assert main(_args(sim_dir, tmp_path / "ell", "--no-plots")) == 0
    assert main(_args(d, tmp_path / "geo", "--no-plots", "--geoid-undulation", str(n_geoid))) == 0
    ell, geo = (json.loads((tmp_path / x / "report.json").read_text()) for x in ("ell", "geo"))
    assert geo["options"]["points_geoid_undulation_m"] == n_geoid
    for name, img in ell["images"].items():
        for k, v in img["parameters_px"].items():
            assert abs(geo["images"][name]["parameters_px"][k] - v) < 1e-6
    assert abs(geo["checkpoints"]["rmse_h_m"] - ell["checkpoints"]["rmse_h_m"]) < 1e-6
    assert main(_args(d, tmp_path / "bad", "--geoid-undulation", "500")) == 2
    # `blockgraph update` of the geoid session takes its new rows' heights as geoid heights too:
    # a check point made a GCP gives the update of the ellipsoidal session
    # (two updates: the first once dropped N from the session's options, and the second then read
    # geoid heights as ellipsoidal, 0.15 px off)
    checks = [r for r in rows if r["role"] == "check"][:2]
    for chk in checks:
        for x, h in (("ell", float(chk["h_m"]) + n_geoid), ("geo", float(chk["h_m"]))):
            (tmp_path / f"{x}.csv").write_text(f"id,role,lon_deg,lat_deg,h_m\n{chk['id']},gcp,{chk['lon_deg']},{chk['lat_deg']},{h!r}\n")  # fmt: skip
            assert main(["update", str(tmp_path / x), "--points", str(tmp_path / f"{x}.csv"), "--no-plots"]) == 0  # fmt: skip
        ell, geo = (json.loads((tmp_path / x / "report.json").read_text()) for x in ("ell", "geo"))
        assert ell["update"]["new_gcps"] == geo["update"]["new_gcps"] == [chk["id"]]
        assert geo["options"]["points_geoid_undulation_m"] == n_geoid
        for name, img in ell["images"].items():
            for k, v in img["parameters_px"].items():
                assert abs(geo["images"][name]["parameters_px"][k] - v) < 1e-6


def test_progress_output_names_each_robust_stage(sim_dir: Path, tmp_path: Path, capsys) -> None:
    """Before: "iteration 1" restarted for every stage with nothing saying which."""
    argv = [a for a in _args(sim_dir, tmp_path / "o", "--no-plots") if a != "--quiet"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("stage ")]
    assert lines == ["stage 1/3: none (least squares)", "stage 2/3: huber (threshold 1.345)",
                     "stage 3/3: tukey (threshold 4.685)"]  # fmt: skip
    assert err.index("stage 2/3") < err.rindex("iteration   1")


def test_unknown_names_in_strips_and_gcps_name_their_source(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    strips = tmp_path / "strips.csv"
    lines = (sim_dir / "strips.csv").read_text().splitlines()
    strips.write_text("\n".join([*lines, "no_such_image,s9"]) + "\n")
    assert main(_args(sim_dir, tmp_path / "o", "--strips", str(strips))) == 2
    assert (
        f"{strips}, line {len(lines) + 1}: unknown image 'no_such_image'" in capsys.readouterr().err
    )
    assert main(_args(sim_dir, tmp_path / "o", "--gcps", "gcp_0000", "gcp_00x1")) == 2
    assert "the GCP subset (--gcps) names unknown point id 'gcp_00x1'" in capsys.readouterr().err


def test_a_reused_output_folder_loses_the_earlier_runs_rpcs_but_never_raw_ones(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """The review's layout, raw RPCs in proj/rpc/ and --out proj: refused where an adjusted RPC
    would overwrite its raw input (before: silently replaced), and the raw RPCs of images not in the
    run are kept (the first version of the stale-output removal deleted them); a second run on
    other images removes the earlier run's adjusted RPCs (its report lists them)."""
    proj = tmp_path / "proj"
    (proj / "rpc").mkdir(parents=True)
    for f in sim_dir.glob("*_RPC.TXT"):
        (proj / "rpc" / f.name).write_bytes(f.read_bytes())
    obs = (sim_dir / "obs.csv").read_text().splitlines()
    for part in ("s00", "s01"):
        (proj / f"obs_{part}.csv").write_text("\n".join([obs[0]] + [ln for ln in obs[1:] if f"_{part}," in ln]) + "\n")  # fmt: skip
    raw = {p.name: p.read_bytes() for p in (proj / "rpc").iterdir()}

    def run(rpc_dir: Path, part: str, out: Path) -> int:
        return main(["adjust", "satellite", "--rpc", *map(str, sorted(rpc_dir.glob(f"*_{part}_RPC.TXT"))),
                     "--points", str(sim_dir / "points.csv"), "--observations", str(proj / f"obs_{part}.csv"),
                     "--bias", "shift", "--out", str(out), "--quiet", "--no-plots"])  # fmt: skip

    assert run(proj / "rpc", "s00", proj) == 2
    err = capsys.readouterr().err  # (refused before the solve, naming the raw RPC)
    assert "would overwrite input file(s)" in err and "_s00_RPC.TXT" in err, err
    assert (
        run(sim_dir, "s00", proj) == 0
    )  # the same images' RPCs from elsewhere: adjusted into proj/rpc
    s00 = {f.name for f in sim_dir.glob("*_s00_RPC.TXT")}
    for name, data in raw.items():  # s01's raw RPCs untouched, s00's replaced by the adjusted ones
        assert ((proj / "rpc" / name).read_bytes() == data) == (name not in s00), name
    assert (
        run(sim_dir, "s01", proj) == 0
    )  # another block in the same folder: s00's adjusted RPCs go
    assert sorted(p.name for p in (proj / "rpc").iterdir()) == sorted(f.name for f in sim_dir.glob("*_s01_RPC.TXT"))  # fmt: skip


def test_points_geojson_holds_every_point_with_its_survey_error(
    sim_dir: Path, tmp_path: Path
) -> None:
    """points.geojson (RFC 7946, WGS84): the rows of points.csv as Points, check points and GCPs
    with their survey and error intersected − surveyed (before: no GeoJSON output at all)."""
    out = tmp_path / "o"
    assert main(_args(sim_dir, out, "--no-plots")) == 0
    g = json.loads((out / "points.geojson").read_text())
    assert g["type"] == "FeatureCollection"
    with (out / "points.csv").open(newline="") as fh:
        rows = {r["id"]: r for r in csv.DictReader(fh)}
    feats = {f["properties"]["id"]: f for f in g["features"]}
    assert set(rows) <= set(feats)
    for pid, r in rows.items():
        lon, lat, h = feats[pid]["geometry"]["coordinates"]
        assert (lon, lat, h) == pytest.approx((float(r["lon_deg"]), float(r["lat_deg"]), float(r["h_m"])), abs=1e-9)  # fmt: skip
    chk = next(f["properties"] | {"xyz": f["geometry"]["coordinates"]} for f in g["features"]
               if f["properties"]["role"] == "check" and f["properties"]["intersected"])  # fmt: skip
    m_per_deg = 111_320.0
    de = (
        (chk["xyz"][0] - chk["surveyed_lon_deg"])
        * m_per_deg
        * np.cos(np.radians(chk["surveyed_lat_deg"]))
    )
    dn = (chk["xyz"][1] - chk["surveyed_lat_deg"]) * 110_950.0
    assert abs(de - chk["dx_m"]) < 0.02 * max(1.0, abs(chk["dx_m"])) and abs(dn - chk["dy_m"]) < 0.02 * max(1.0, abs(chk["dy_m"]))  # fmt: skip
    # (the errors are the check-point evaluation's, in the block's ENU frame at its origin, whose
    # up axis leans from the point's vertical: 2 mm of a 2 m horizontal error here)
    assert chk["dh_m"] == pytest.approx(chk["xyz"][2] - chk["surveyed_h_m"], abs=0.01)
    assert all(
        "rejected" in f["properties"] for f in g["features"] if f["properties"]["role"] == "gcp"
    )


def test_huber_outliers_are_said_to_be_down_weighted_not_rejected(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    obs = (sim_dir / "obs.csv").read_text().splitlines()
    f = obs[1].split(",")
    f[2] = repr(float(f[2]) + 40.0)  # one mark 40 px off
    d = tmp_path / "in"
    d.mkdir()
    for p in sim_dir.glob("*_RPC.TXT"):
        (d / p.name).write_bytes(p.read_bytes())
    (d / "points.csv").write_bytes((sim_dir / "points.csv").read_bytes())
    (d / "obs.csv").write_text("\n".join([obs[0], ",".join(f), *obs[2:]]) + "\n")
    assert main(_args(d, tmp_path / "h", "--robust", "huber", "--no-plots")) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("outliers:"))
    assert "Huber down-weights them, it rejects nothing" in line
    assert (
        main(_args(d, tmp_path / "t", "--no-plots")) == 0
    )  # tukey: they are rejected, no such note
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("outliers:"))
    assert "down-weights" not in line and not line.startswith("outliers: 0")


def test_dem_voids_under_a_strip_are_in_the_report_warnings(sim_dir: Path) -> None:
    """The virtual-strip shifts' mean-height fallback at DEM voids was only logged; report.json
    ``warnings`` keeps it."""
    import dataclasses

    from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite, report_dict
    from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock
    from blockgraph.io import read_dem, read_rpc
    from blockgraph.io.tables import read_observations_csv, read_points_csv, read_strips_csv

    dem = read_dem(sim_dir / "dem.tif")
    z = np.array(dem.heights_m, dtype=float)
    z[: z.shape[0] // 2] = np.nan  # the northern half void
    block = SatelliteBlock(tuple(read_rpc(p) for p in sorted(sim_dir.glob("*_RPC.TXT"))),
                           read_points_csv(sim_dir / "points.csv"), read_observations_csv(sim_dir / "obs.csv"),
                           read_strips_csv(sim_dir / "strips.csv"), dataclasses.replace(dem, heights_m=z))  # fmt: skip
    adj = adjust_satellite(
        block, SatelliteOptions(scope=BiasScope.VIRTUAL_STRIP), write_back_rpcs=False
    )
    voids = [w for w in adj.warnings if "have no DEM height" in w]
    assert voids and all(w.startswith("strip ") for w in voids)
    assert report_dict(adj)["warnings"] == adj.warnings


def test_two_rpc_files_of_one_image_name_are_both_named(
    sim_dir: Path, tmp_path: Path, capsys
) -> None:
    rpc = sorted(sim_dir.glob("*_RPC.TXT"))[0]
    other = tmp_path / "copy"
    other.mkdir()
    (other / rpc.name).write_bytes(rpc.read_bytes())
    argv = _args(sim_dir, tmp_path / "o")
    argv[argv.index("--rpc") + 1 : argv.index("--rpc") + 1] = [str(other / rpc.name)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"2 files give the image name {rpc.stem.removesuffix('_RPC')!r}" in err
    assert str(other / rpc.name) in err and str(rpc) in err


def test_gcps_without_observations_are_named_when_the_datum_is_free(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """Before: 'the block has no ground control' with the points table holding GCPs (an ASP .gcp
    without its image lines, observations naming other points)."""
    pts = [ln.split(",") for ln in (sim_dir / "points.csv").read_text().splitlines()]
    gcps = {r[0] for r in pts[1:] if r[1] == "gcp"}
    obs = (sim_dir / "obs.csv").read_text().splitlines()
    kept = [obs[0]] + [ln for ln in obs[1:] if ln.split(",")[1] not in gcps]
    (tmp_path / "obs.csv").write_text("\n".join(kept) + "\n")
    argv = _args(sim_dir, tmp_path / "o")
    argv[argv.index("--observations") + 1] = str(tmp_path / "obs.csv")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no ground control" in err and f"{len(gcps)} GCP(s) of the points table" in err, err
    assert "have no image observations" in err


def test_gcps_option_says_which_check_points_it_makes_control(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    pts = [ln.split(",") for ln in (sim_dir / "points.csv").read_text().splitlines()]
    gcps = [r[0] for r in pts[1:] if r[1] == "gcp"]
    chk = next(r[0] for r in pts[1:] if r[1] == "check")
    assert main(_args(sim_dir, tmp_path / "o", "--gcps", *gcps, chk, "--no-plots")) == 0
    err = capsys.readouterr().err
    assert f"note: --gcps makes 1 check point(s) of the points table control: {chk}" in err, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["gcps"]["count"] == len(gcps) + 1

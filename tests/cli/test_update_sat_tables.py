"""``blockgraph update`` on a satellite session: the session's sigmas are the defaults of the
new rows, corrected GCP coordinates are applied (as the batch run of the corrected table),
check points only change the evaluation, a failing covariance falls back to the batch."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block
from blockgraph.solvers.incremental import open_session


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _write(path: Path, rows: list[dict[str, str]], drop: tuple[str, ...] = ()) -> Path:
    fields = [f for f in rows[0] if f not in drop]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    """A 6-image simulated block (6 GCPs, 30 check points, 300 ties), as in test_update_cli."""
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=6, n_check=30, n_tie=300)
    )
    return write_satellite_block(simulate_zy3_block(spec, seed=5), tmp_path_factory.mktemp("sim"))


def _rpcs(d: Path) -> list[str]:
    return [str(p) for p in sorted(d.glob("*_RPC.TXT"))]


def _adjust(d: Path, points: Path, obs: Path, out: Path, *extra: str) -> Path:
    argv = ["adjust", "satellite", "--rpc", *_rpcs(d), "--points", str(points), "--observations", str(obs),
            "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip
    assert main(argv) == 0
    return out


def _biases(report: dict) -> np.ndarray:
    return np.array(
        [
            v
            for img in sorted(report["images"])
            for v in report["images"][img]["parameters_px"].values()
        ]  # fmt: skip
    )


@pytest.fixture(scope="module")
def split(sim_dir: Path, tmp_path_factory):
    """The block without 8 of its check points (their rows and observations held out, as new
    GCPs), with no sigma columns: the sigmas come from the options."""
    tmp = tmp_path_factory.mktemp("split")
    pts, obs = _rows(sim_dir / "points.csv"), _rows(sim_dir / "obs.csv")
    held = {r["id"] for r in pts if r["role"] == "check"}
    held = set(sorted(held)[:8])
    drop = ("sigma_px", "sigma_xy_m", "sigma_h_m")
    base_p = _write(tmp / "base_points.csv", [r for r in pts if r["id"] not in held], drop)
    base_o = _write(tmp / "base_obs.csv", [r for r in obs if r["point"] not in held], drop)
    new_p = _write(tmp / "new_points.csv", [r | {"role": "gcp"} for r in pts if r["id"] in held], drop)  # fmt: skip
    new_o = _write(tmp / "new_obs.csv", [r for r in obs if r["point"] in held], drop)
    full_p = _write(tmp / "full_points.csv", [r for r in pts if r["id"] not in held] + _rows(new_p), drop)  # fmt: skip
    full_o = _write(tmp / "full_obs.csv", [r for r in obs if r["point"] not in held] + _rows(new_o), drop)  # fmt: skip
    sig = ("--image-sigma", "0.6", "--gcp-sigma-xy", "1.5", "--gcp-sigma-h", "2.5")
    base = _adjust(sim_dir, base_p, base_o, tmp / "base", *sig)
    batch = _adjust(sim_dir, full_p, full_o, tmp / "batch", *sig)
    return tmp, base, batch, new_p, new_o, sorted(held)


def test_update_weights_new_rows_with_the_session_sigmas(split, tmp_path, capsys) -> None:
    """New observations without sigma_px get the session's --image-sigma (not 1 px), new GCPs
    the session's GCP sigmas: the update is the batch of the whole table with those options; the
    report keeps options.image_sigma_px."""
    _tmp, base, batch, new_p, new_o, held = split
    work = tmp_path / "w"
    shutil.copytree(base, work)
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(new_o), "--no-plots"]) == 0  # fmt: skip
    session, ctx = open_session(work)
    o = ctx["block"].observations
    new_sigma = o.sigma_px[np.isin(np.array(o.point), held)]
    assert new_sigma.size and np.all(new_sigma == 0.6)
    rep, ref = (json.loads((x / "report.json").read_text()) for x in (work, batch))
    assert rep["options"]["image_sigma_px"] == 0.6 and rep["update"]["image_sigma_px"] == 0.6
    assert sorted(rep["update"]["new_gcps"]) == held
    assert all(st["converged"] for st in rep["update"]["steps"])
    np.testing.assert_allclose(_biases(rep), _biases(ref), atol=2e-3)
    assert abs(rep["checkpoints"]["rmse_px"] - ref["checkpoints"]["rmse_px"]) < 1e-3
    assert abs(rep["gcps"]["rmse_px"] - ref["gcps"]["rmse_px"]) < 1e-3
    # a second update keeps using the session's sigma (stored again with the session)
    assert ctx["input_options"]["image_sigma_px"] == 0.6


def test_explicit_sigmas_override_the_session(split, tmp_path) -> None:
    _tmp, base, _batch, new_p, new_o, held = split
    work = tmp_path / "w"
    shutil.copytree(base, work)
    argv = ["update", str(work), "--points", str(new_p), "--observations", str(new_o), "--no-plots",
            "--image-sigma", "2", "--gcp-sigma-xy", "3", "--gcp-sigma-h", "4"]  # fmt: skip
    assert main(argv) == 0
    _session, ctx = open_session(work)
    b = ctx["block"]
    assert np.all(b.observations.sigma_px[np.isin(np.array(b.observations.point), held)] == 2.0)
    j = b.points.index_of(held)
    assert np.all(b.points.sigma_xy_m[j] == 3.0) and np.all(b.points.sigma_h_m[j] == 4.0)
    rep = json.loads((work / "report.json").read_text())
    # the session's default stays what `adjust` was run with; this update's is recorded apart
    assert rep["options"]["image_sigma_px"] == 0.6 and rep["update"]["image_sigma_px"] == 2.0
    for bad in ("0", "-1", "nan"):
        assert main(["update", str(work), "--observations", str(new_o), "--image-sigma", bad]) == 2


def test_corrected_gcp_coordinates_are_applied_as_the_batch_of_the_corrected_table(
    sim_dir: Path, tmp_path: Path, capsys
) -> None:
    """A gcp row of an existing GCP with other coordinates corrects it (remove_gcps, add_gcps):
    the solution is the batch run of the corrected table; the same row again changes nothing;
    turning a GCP into a check point is refused by name."""
    pts = _rows(sim_dir / "points.csv")
    fixed = next(r for r in pts if r["role"] == "gcp")  # the surveyed coordinates
    g = fixed | {"lat_deg": repr(float(fixed["lat_deg"]) + 2e-5), "h_m": repr(float(fixed["h_m"]) + 3.0)}  # ~2 m, 3 m off  # fmt: skip
    wrong = _write(tmp_path / "wrong_points.csv", [g if r is fixed else r for r in pts])
    # Huber: one optimum (Tukey's redescending cost has several on this block: rays at its
    # threshold are kept by one path and rejected by another, both minima)
    out = _adjust(sim_dir, wrong, sim_dir / "obs.csv", tmp_path / "out", "--robust", "huber")
    fix = _write(tmp_path / "fix.csv", [fixed])
    batch = _adjust(sim_dir, sim_dir / "points.csv", sim_dir / "obs.csv", tmp_path / "batch", "--robust", "huber")  # fmt: skip
    ref = json.loads((batch / "report.json").read_text())
    before = json.loads((out / "report.json").read_text())
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(fix), "--no-plots"]) == 0
    assert "nothing to update" not in capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    assert rep["update"]["corrected_gcps"] == [g["id"]] and rep["update"]["new_gcps"] == []
    assert [s["kind"] for s in rep["update"]["steps"]] == ["remove_gcps", "add_gcps"]
    assert np.max(np.abs(_biases(rep) - _biases(before))) > 0.05  # the correction moves the block
    np.testing.assert_allclose(_biases(rep), _biases(ref), atol=2e-3)
    for k in ("gcps", "checkpoints"):
        assert abs(rep[k]["rmse_px"] - ref[k]["rmse_px"]) < 1e-3
    _session, ctx = open_session(out)
    j = ctx["block"].points.index_of([g["id"]])[0]
    assert ctx["block"].points.lat_deg[j] == float(fixed["lat_deg"])
    # the same corrected row again (and an unchanged one): nothing to update, the same solution
    same = _write(tmp_path / "same.csv", [fixed, next(r for r in pts if r["role"] == "gcp" and r is not fixed)])  # fmt: skip
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(same), "--no-plots"]) == 0
    assert "update: nothing to update" in capsys.readouterr().out
    again = json.loads((out / "report.json").read_text())
    np.testing.assert_allclose(_biases(again), _biases(rep), atol=1e-9)
    # control is not taken away by an update
    demote = _write(tmp_path / "demote.csv", [g | {"role": "check"}])
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(demote), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{g['id']} (gcp -> check)" in err and "cannot take anything out of the solve" in err


def test_new_check_points_are_evaluated_and_unobserved_gcps_warned(
    sim_dir: Path, tmp_path: Path, capsys
) -> None:
    """A new check point with its observations changes the evaluation, not the solve, and the
    update says so (not "nothing to update"); a new GCP without image observations is accepted
    with a warning."""
    pts, obs = _rows(sim_dir / "points.csv"), _rows(sim_dir / "obs.csv")
    c = next(r for r in pts if r["role"] == "check")
    base_p = _write(tmp_path / "p.csv", [r for r in pts if r is not c])
    base_o = _write(tmp_path / "o.csv", [r for r in obs if r["point"] != c["id"]])
    out = _adjust(sim_dir, base_p, base_o, tmp_path / "out")
    before = json.loads((out / "report.json").read_text())
    session, _ = open_session(out)
    res0 = session.result(covariance=False)
    theta0 = np.concatenate([res0.image_bias(n).values for n in sorted(before["images"])])
    new_p = _write(tmp_path / "new_p.csv", [c])
    new_o = _write(tmp_path / "new_o.csv", [r for r in obs if r["point"] == c["id"]])
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(new_p), "--observations", str(new_o), "--no-plots"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "nothing to update" not in printed and "new check points" in printed
    rep = json.loads((out / "report.json").read_text())
    assert rep["update"]["new_checks"] == [c["id"]] and rep["update"]["steps"] == []
    assert rep["update"]["new_check_observations"] == len(_rows(new_o))
    assert rep["checkpoints"]["count"] == before["checkpoints"]["count"] + 1
    # not in the solve: the session's solution as it was (the saved session's own optimum)
    np.testing.assert_allclose(_biases(rep), theta0, atol=1e-9)
    # a GCP nobody sees: accepted, with a warning and its id in the report
    lonely = _write(tmp_path / "lonely.csv", [c | {"id": "lonely_gcp", "role": "gcp"}])
    assert main(["update", str(out), "--points", str(lonely), "--no-plots"]) == 0
    assert "new GCP lonely_gcp has no image observations" in capsys.readouterr().err
    assert json.loads((out / "report.json").read_text())["update"]["without_observations"] == ["lonely_gcp"]  # fmt: skip


def test_an_undetermined_covariance_falls_back_to_the_batch_with_point_ids(
    sim_dir: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    """session.result(covariance=True) raising UnderconstrainedError (singular point blocks in
    the Schur inversion, named by index) is the documented batch fallback, and its reason
    names the points by id."""
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.solvers import incremental

    out = _adjust(sim_dir, sim_dir / "points.csv", sim_dir / "obs.csv", tmp_path / "out")
    new = _write(tmp_path / "new.csv", [r | {"role": "gcp"} for r in _rows(sim_dir / "points.csv") if r["role"] == "check"][:2])  # fmt: skip
    session, _ = open_session(out)
    name5 = session.problem.point_names[5]
    real = incremental.AdjustmentSession.result

    def result(self, *, covariance: bool = True):
        if covariance:
            raise UnderconstrainedError(
                "2 ground point(s) are not determined by their observations and priors: point 5, point 7",
                free=["point 5.E"],
            )
        return real(self, covariance=covariance)

    monkeypatch.setattr(incremental.AdjustmentSession, "result", result)
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 0
    err = capsys.readouterr().err
    rep = json.loads((out / "report.json").read_text())
    fb = rep["update"]["fallback"]
    assert fb["to"] == "batch" and name5 in fb["reason"] and "point 5" not in fb["reason"]
    assert "re-solving the grown block in batch" in err
    assert rep["gcps"]["count"] == 8 and rep["options"]["image_sigma_px"] == 1.0


def test_console_lengths_print_na_for_missing_values(capsys) -> None:
    """A report without heights (null, or NaN in memory: single-image blocks) prints n/a."""
    from blockgraph.cli.update import _print_frame_report

    rep = {"update": {"summary": "s", "steps": []}, "timing": {"update_s": 0.1, "solve_s": None},
           "checkpoints": {"count": 3, "rmse_plane_m": 0.5, "rmse_h_m": float("nan")}}  # fmt: skip
    assert _print_frame_report(rep, Path("d")) == 0
    printed = capsys.readouterr().out
    assert "plane 0.500 m, height n/a" in printed and "nan" not in printed
    rep["checkpoints"]["rmse_h_m"] = None
    assert _print_frame_report(rep, Path("d")) == 0
    assert "height n/a" in capsys.readouterr().out


def test_an_update_keeps_the_batch_runs_dem_void_warnings(sim_dir: Path, split, tmp_path: Path) -> None:  # fmt: skip
    """A virtual-strip session whose shifts met DEM voids: report.json ``warnings`` said so after
    the batch run and lost it at the first update (only the rejected-control warning was kept)."""
    import dataclasses

    from blockgraph.io import read_dem
    from blockgraph.simulation.writers import write_dem_geotiff

    if not (sim_dir / "dem.tif").exists():
        pytest.skip("no dem.tif (rasterio missing)")
    dem = read_dem(sim_dir / "dem.tif")
    z = np.array(dem.heights_m, dtype=float)
    z[: z.shape[0] // 2] = np.nan  # the northern half void
    void = write_dem_geotiff(dataclasses.replace(dem, heights_m=z), tmp_path / "void.tif")
    tmp, _base, _batch, new_p, new_o, _held = split
    out = _adjust(sim_dir, tmp / "base_points.csv", tmp / "base_obs.csv", tmp_path / "s", "--strips", str(sim_dir / "strips.csv"),
                  "--dem", str(void))  # fmt: skip
    first = [w for w in json.loads((out / "report.json").read_text())["warnings"] if "have no DEM height" in w]  # fmt: skip
    assert first
    argv = ["update", str(out), "--points", str(new_p), "--observations", str(new_o), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["update"]["n_updates"] == 1 and "fallback" not in report["update"]
    assert [w for w in report["warnings"] if "have no DEM height" in w] == first


def test_a_new_mark_far_from_its_survey_is_left_to_the_batch_re_solve(sim_dir: Path, split, tmp_path: Path, capsys) -> None:  # fmt: skip
    """A new GCP's mark 3000 px off (a blunder the session cannot follow: it refuses marks more
    than 500 px from their point): the update is replaced by the batch re-solve, whose robust
    loss judges it as `blockgraph adjust` does — the same result as the batch of the tables."""
    tmp, base, _batch, new_p, new_o, _held = split
    rows = _rows(new_o)
    rows[0] = rows[0] | {"col": repr(float(rows[0]["col"]) + 3000.0)}
    bad_o = _write(tmp_path / "bad_obs.csv", rows)
    full_o = _write(tmp_path / "full_obs.csv", _rows(tmp / "base_obs.csv") + rows)
    full_p = tmp / "full_points.csv"
    sig = ("--image-sigma", "0.6", "--gcp-sigma-xy", "1.5", "--gcp-sigma-h", "2.5")
    ref = _adjust(sim_dir, full_p, full_o, tmp_path / "ref", *sig)
    work = tmp_path / "w"
    shutil.copytree(base, work)
    capsys.readouterr()
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(bad_o), "--no-plots"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "the session cannot follow the new rows" in err and f"{rows[0]['point']!r}" in err, err
    rep, want = (json.loads((x / "report.json").read_text()) for x in (work, ref))
    assert rep["update"]["fallback"]["to"] == "batch"
    assert any(w.startswith("the session cannot follow the new rows") for w in rep["warnings"])
    np.testing.assert_allclose(_biases(rep), _biases(want), rtol=0, atol=1e-6)


def test_an_update_names_a_new_gcp_whose_survey_the_robust_loss_rejected(split, tmp_path: Path, capsys, caplog) -> None:  # fmt: skip
    """A new GCP surveyed 60 m off (its marks fine): Tukey rejects its prior after the update, as
    in batch, and the update names it (warnings, gcps.rejected) — before, only a majority of
    rejected GCP marks was warned about."""
    _tmp, base, _batch, new_p, new_o, held = split
    rows = _rows(new_p)
    lat = float(rows[0]["lat_deg"]) + 60.0 / 111_320.0
    rows[0] = rows[0] | {"lat_deg": repr(lat)}
    bad_p = _write(tmp_path / "bad_points.csv", rows)
    work = tmp_path / "w"
    shutil.copytree(base, work)
    capsys.readouterr()
    assert main(["update", str(work), "--points", str(bad_p), "--observations", str(new_o), "--no-plots"]) == 0  # fmt: skip
    rep = json.loads((work / "report.json").read_text())
    assert "fallback" not in rep["update"]
    named = [w for w in rep["warnings"] if rows[0]["id"] in w]
    assert named, rep["warnings"]
    assert rows[0]["id"] in rep["gcps"]["rejected"], rep["gcps"]
    assert any(rows[0]["id"] in r.getMessage() for r in caplog.records if r.levelname == "WARNING")
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("GCPs"))
    assert f"1 rejected by the robust loss ({rows[0]['id']}" in line, line


def test_new_observations_outside_their_image_are_refused_as_adjust_refuses_them(split, tmp_path, capsys) -> None:  # fmt: skip
    """Review 9: `blockgraph update --observations` accepted a mark with col and row swapped that
    `adjust satellite` refuses (the library's check only refuses marks beyond twice the RPC box);
    now the same check, naming the file and line, and the folder is left as it was."""
    _tmp, base, _batch, new_p, new_o, _held = split
    work = tmp_path / "w"
    shutil.copytree(base, work)
    rows = _rows(new_o)
    # a mark whose swap lands past the image's 7200 rows but within twice its RPC box (rows
    # -3600..10800), which the library's own check lets pass
    big = next(q for q, r in enumerate(rows) if 7300.0 < float(r["col"]) < 10500.0)
    rows[big] = rows[big] | {"col": rows[big]["row"], "row": rows[big]["col"]}
    bad = _write(tmp_path / "swapped.csv", rows, ())
    before = (work / "report.json").read_bytes()
    assert main(["update", str(work), "--points", str(new_p), "--observations", str(bad), "--no-plots"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert f"{bad}, line {big + 2}" in err and "lies outside image" in err, err
    assert (work / "report.json").read_bytes() == before and not (work / "history").exists()

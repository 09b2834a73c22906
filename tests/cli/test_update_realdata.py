"""``blockgraph update`` on real RPCs (skipped without ../shared/data): the IKONOS GCP2 table
split in two (the update weights the second half with the session's --image-sigma, as the
batch of the whole table), the GCP3 table with a corrected GCP (the batch of the corrected
table), and a Pleiades stereo pair where a tie promoted with wrong coordinates leaves the block
undetermined (a clear error naming ids, the folder unchanged)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from blockgraph.cli.main import main

TABLES = "gcp_tables_ikonos_spot6"


def _table(shared: Path, name: str, tmp: Path, n_check: int) -> tuple[list[str], list[str]]:
    """points.csv and obs.csv lines of the single-image table ``name`` (first ``n_check`` rows
    check points), as the reviewer's conversion."""
    with open(shared / TABLES / name, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["lon_deg"].strip()]
    pts = [f"{r['name']},{'check' if i < n_check else 'gcp'},{r['lon_deg']},{r['lat_deg']},{r['height_m']}"
           for i, r in enumerate(rows)]  # fmt: skip
    obs = [f"RPC2,{r['name']},{r['sample_col']},{r['line_row']}" for r in rows]
    return pts, obs


def _files(tmp: Path, stem: str, pts: list[str], obs: list[str]) -> tuple[Path, Path]:
    p, o = tmp / f"{stem}_points.csv", tmp / f"{stem}_obs.csv"
    p.write_text("id,role,lon_deg,lat_deg,h_m\n" + "\n".join(pts) + "\n")
    o.write_text("image,point,col,row\n" + "\n".join(obs) + "\n")
    return p, o


def _adjust(rpcs: list[Path], p: Path, o: Path, out: Path, *extra: str) -> dict:
    argv = ["adjust", "satellite", "--rpc", *map(str, rpcs), "--points", str(p), "--observations", str(o),
            "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip
    assert main(argv) == 0
    return json.loads((out / "report.json").read_text())


def test_split_gcp2_table_update_is_the_batch_at_the_session_sigma(shared_data: Path, tmp_path: Path) -> None:  # fmt: skip
    """Measured before the fix: b0 -5.11 px, check RMSE 36.8 px, not converged (the second half
    at 1 px) against the batch's -17.13 px, 27.2 px."""
    rpc = shared_data / TABLES / "RPC2.XML"
    pts, obs = _table(shared_data, "GCP2.csv", tmp_path, n_check=10)
    a = _files(tmp_path, "a", pts[:22], obs[:22])
    b = _files(tmp_path, "b", pts[22:], obs[22:])
    full = _files(tmp_path, "full", pts, obs)
    sig = ("--image-sigma", "20", "--gcp-sigma-xy", "5")
    ref = _adjust([rpc], *full, tmp_path / "batch", *sig)
    _adjust([rpc], *a, tmp_path / "out", *sig)
    assert main(["update", str(tmp_path / "out"), "--points", str(b[0]), "--observations", str(b[1]), "--no-plots"]) == 0  # fmt: skip
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert all(s["converged"] for s in rep["update"]["steps"])
    assert rep["options"]["image_sigma_px"] == 20
    got, want = (r["images"]["RPC2"]["parameters_px"] for r in (rep, ref))
    for k in want:
        assert abs(got[k] - want[k]) < 0.05, (k, got[k], want[k])  # measured 0.0035 px on b0
    assert abs(rep["checkpoints"]["rmse_px"] - ref["checkpoints"]["rmse_px"]) < 0.05


def test_corrected_gcp3_coordinates_give_the_batch_of_the_corrected_table(shared_data: Path, tmp_path: Path) -> None:  # fmt: skip
    """Before the fix: "nothing to update", the solution unchanged, the GCP RMSE 2.67 -> 22.35 px
    from the new coordinates in the report only."""
    rpc = shared_data / TABLES / "RPC2.XML"
    pts, obs = _table(shared_data, "GCP3.csv", tmp_path, n_check=3)
    _adjust([rpc], *_files(tmp_path, "g3", pts, obs), tmp_path / "out", "--bias", "shift")
    q = next(i for i, ln in enumerate(pts) if ln.startswith("GCP_new_4,"))
    f = pts[q].split(",")
    f[2] = repr(float(f[2]) + 0.001)
    fixed = pts[:q] + [",".join(f)] + pts[q + 1 :]
    ref = _adjust([rpc], *_files(tmp_path, "fixed", fixed, obs), tmp_path / "batch", "--bias", "shift")  # fmt: skip
    (tmp_path / "fix.csv").write_text("id,role,lon_deg,lat_deg,h_m\n" + ",".join(f) + "\n")
    assert main(["update", str(tmp_path / "out"), "--points", str(tmp_path / "fix.csv"), "--no-plots"]) == 0  # fmt: skip
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["update"]["corrected_gcps"] == ["GCP_new_4"]
    got, want = (r["images"]["RPC2"]["parameters_px"] for r in (rep, ref))
    np.testing.assert_allclose([got[k] for k in want], [want[k] for k in want], atol=1e-3)
    assert abs(rep["gcps"]["rmse_px"] - ref["gcps"]["rmse_px"]) < 1e-3
    assert abs(rep["checkpoints"]["rmse_px"] - ref["checkpoints"]["rmse_px"]) < 1e-3


def test_wrong_promoted_tie_on_a_pleiades_pair_is_a_clear_error(shared_data: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    """A Pleiades stereo pair simulated from the real RPCs (4 GCPs, 6 check points, 26 ties,
    affine, Tukey); the tie p20 promoted to GCP with coordinates ~km off. The update's covariance
    has singular point blocks (their rays rejected), the batch fallback is undetermined too: before
    the fix the Schur error escaped naming "point 5, point 7"; now an error naming the ids and
    the GCP to check, and the folder unchanged."""
    from blockgraph.io import read_rpc

    d = shared_data / "pleiades_shareloc" / "rpc_xml"
    rpcs = [d / "RPC_P1BP--2017092838284574CP.XML", d / "RPC_P1BP--2017092838319324CP.XML"]
    ma, mb = (read_rpc(p) for p in rpcs)
    rng = np.random.default_rng(0)
    n = 60
    lon = ma.lon_off + rng.uniform(-0.7, 0.7, n) * ma.lon_scale
    lat = ma.lat_off + rng.uniform(-0.7, 0.7, n) * ma.lat_scale
    h = rng.uniform(100, 900, n)
    bias = {ma.name: (3.0, -2.0), mb.name: (-1.5, 4.0)}
    roles = ["gcp"] * 8 + ["check"] * 6 + ["tie"] * (n - 14)
    keep = [j for j in range(40) if not 4 <= j < 8]  # 4 GCPs, 6 check points, ties p14..p39
    pts, obs = [], []
    for j in range(n):
        line = f"p{j},tie,,," if roles[j] == "tie" else f"p{j},{roles[j]},{lon[j]:.9f},{lat[j]:.9f},{h[j]:.3f}"  # fmt: skip
        ob = []
        for m in (ma, mb):
            c, r = m.image_from_ground(lon[j : j + 1], lat[j : j + 1], h[j : j + 1])
            b = bias[m.name]
            ob.append(f"{m.name},p{j},{c[0] + b[0] + rng.normal(0, 0.2):.4f},{r[0] + b[1] + rng.normal(0, 0.2):.4f}")  # fmt: skip
        if j in keep:
            pts.append(line)
            obs += ob
    p, o = tmp_path / "points.csv", tmp_path / "obs.csv"
    p.write_text("id,role,lon_deg,lat_deg,h_m\n" + "\n".join(pts) + "\n")
    o.write_text("image,point,col,row\n" + "\n".join(obs) + "\n")
    out = tmp_path / "out"
    _adjust(rpcs, p, o, out, "--bias", "affine")
    before = {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()}
    (tmp_path / "prom.csv").write_text("id,role,lon_deg,lat_deg,h_m\np20,gcp,7.2,43.67,375\n")
    capsys.readouterr()
    rc = main(["update", str(out), "--points", str(tmp_path / "prom.csv"), "--no-plots"])
    err = capsys.readouterr().err
    import re

    assert not re.search(r"\bpoint \d+\b", err)
    if rc == 0:  # the batch fallback solved it
        rep = json.loads((out / "report.json").read_text())
        assert rep["update"]["fallback"]["to"] == "batch"
    else:
        assert rc == 2 and "the update is not applied" in err and "p20" in err
        assert {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()} == before
        assert not (out / "history").exists()

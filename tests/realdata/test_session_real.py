"""Incremental GCPs on real RPCs and real measured GCP tables (../shared/data; skipped without it).

The session starts from the batch solution with the first GCPs of a table, the others arrive with
``add_gcps`` (each with its measured image position); the update must equal the batch solution of
the whole table (real RPC curvature, real measurement noise, a genuinely noisy SPOT-6 table)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.factors.robust import RobustSchedule
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.incremental import AdjustmentSession
from tests.incremental.test_session import _compare, _gcp_ids, _new_gcp_args, _warm_reference
from tests.realdata.test_satellite_real import _table_block

TIGHT = dict(compute_covariance=False, stage_ftol=1e-12)


@pytest.mark.parametrize(
    ("table", "rpc", "first"),
    [("GCP_IKONOS_bgrn.csv", "RPC_IKONOS_bgrn.txt", 8), ("GCP3.csv", "RPC2.XML", 5)],
    ids=["ikonos_ms_15", "spot6_good_8"],
)
@pytest.mark.parametrize(
    "schedule", [RobustSchedule.none(), RobustSchedule.huber()], ids=["l2", "huber"]
)
def test_session_update_equals_batch_on_real_gcp_tables(shared_data, table, rpc, first, schedule) -> None:  # fmt: skip
    block = _table_block(shared_data, table, rpc)
    gcps = _gcp_ids(block)
    opts = SolverOptions(robust=schedule, **TIGHT)
    prob, _ = block.problem(gcp_ids=gcps[:first])
    session = AdjustmentSession.from_result(prob, opts, adjust(prob, opts))
    rep = session.add_gcps(**_new_gcp_args(block, gcps[first:]))
    assert rep.converged and rep.touched_points == len(gcps) - first
    prob2, _ = block.problem(gcp_ids=gcps)
    ref = adjust(prob2, opts)
    d_px, d_m, r_inc, _ = _compare(session, ref, prob2)
    assert d_px <= 1e-3 and d_m <= 1e-3
    np.testing.assert_allclose(np.concatenate(r_inc.thetas), np.concatenate(ref.thetas), atol=1e-3)


def test_session_flags_the_noisy_spot6_gcps_like_batch(shared_data) -> None:
    """SPOT-6 GCP2: 44 GCPs with 25 px affine rms (max 77 px). Half of them arrive in an update of
    a Huber session; the outliers flagged after the update are the batch's on the whole table."""
    block = _table_block(shared_data, "GCP2.csv", "RPC2.XML")
    gcps = _gcp_ids(block)
    opts = SolverOptions(robust=RobustSchedule.huber(), **TIGHT)
    prob, _ = block.problem(gcp_ids=gcps[:22])
    session = AdjustmentSession.from_result(prob, opts, adjust(prob, opts))
    rep = session.add_gcps(**_new_gcp_args(block, gcps[22:]))
    assert rep.converged
    prob2, _ = block.problem(gcp_ids=gcps)
    ref = adjust(prob2, opts)
    d_px, _d_m, r_inc, ks = _compare(session, ref, prob2)
    assert d_px <= 1e-2
    assert ref.outliers.sum() >= 10  # the noisy table has many flagged observations
    np.testing.assert_array_equal(r_inc.outliers[ks], ref.outliers)


def test_cli_update_that_ends_undetermined_is_replaced_by_the_batch(shared_data, tmp_path, capsys) -> None:  # fmt: skip
    """SPOT-6 GCP2 declared at 1 px (its noise is ~25 px) under the default L2 → Huber → Tukey:
    half the table arrives by ``blockgraph update``. Measured: the session slides to a lower
    minimum of the redescending cost that rejects every ray (bias sigma > 100 px, redundancy
    < 0); the update says so and the batch re-solve of the grown block replaces it."""
    import csv
    import json

    from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite
    from blockgraph.cli.main import main

    d = shared_data / "gcp_tables_ikonos_spot6"
    with open(d / "GCP2.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["lon_deg"]]

    def write(path, part):
        with open(path / "points.csv", "w") as fp, open(path / "obs.csv", "w") as fo:
            fp.write("id,role,lon_deg,lat_deg,h_m\n")
            fo.write("image,point,col,row,sigma_px\n")
            for r in part:
                fp.write(f"{r['name']},gcp,{r['lon_deg']},{r['lat_deg']},{r['height_m']}\n")
                fo.write(f"RPC2,{r['name']},{r['sample_col']},{r['line_row']},1.0\n")

    first, later = tmp_path / "first", tmp_path / "later"
    first.mkdir(), later.mkdir()
    write(first, rows[:22])
    write(later, rows[22:])
    out = tmp_path / "out"
    assert main(["adjust", "satellite", "--rpc", str(d / "RPC2.XML"), "--points", str(first / "points.csv"),
                 "--observations", str(first / "obs.csv"), "--out", str(out), "--quiet", "--no-plots"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(later / "points.csv"),
                 "--observations", str(later / "obs.csv"), "--no-plots"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "practically undetermined" in err and "re-solving the grown block in batch" in err
    rep = json.loads((out / "report.json").read_text())
    assert rep["update"]["fallback"]["to"] == "batch" and rep["gcps"]["count"] == 44
    assert rep["session"] == "session.pkl" and len(list((out / "history").glob("*.json"))) == 1
    # the outputs are the batch adjustment of the whole table
    block = _table_block(shared_data, "GCP2.csv", "RPC2.XML")
    full = adjust_satellite(block, SatelliteOptions(), write_back_rpcs=False)
    got = rep["images"]["RPC2"]["parameters_px"]
    est = full.result.image_bias("RPC2")
    np.testing.assert_allclose([got[n] for n in est.names], est.values, atol=1e-6)
    # and the folder is a session again
    assert main(["update", str(out), "--points", str(later / "points.csv"), "--no-plots"]) == 0


def test_tukey_session_on_a_real_table_reaches_the_warm_started_optimum(shared_data) -> None:
    """The default schedule (L2 -> Huber -> Tukey) on the SPOT-6 GCP3 table (8 GCPs, none
    flagged): its Tukey minimum is reached slowly by both engines — residuals of 2-3 sigma sit in
    Tukey's flat zone, so IRLS / the session's chord converge linearly (measured: the batch LM
    needs 70 iterations to a 1e-12 cost tolerance, the session 21). With a larger budget the
    update is the warm-started tight optimum of the grown table (from the previous solution; a
    new point from the batch re-solve's value, as benchmarks/incremental.py does), and at its
    default budget of 10 it is already within 0.01 px of it but says it stopped at its budget."""
    block = _table_block(shared_data, "GCP3.csv", "RPC2.XML")
    gcps = _gcp_ids(block)
    opts = SolverOptions(robust=RobustSchedule.tukey(), compute_covariance=False)
    prob, _ = block.problem(gcp_ids=gcps[:5])
    base = adjust(prob, opts)
    prob2, _ = block.problem(gcp_ids=gcps)
    batch = adjust(prob2, opts)
    prev = dict(zip(prob.point_names, base.points_enu, strict=True))
    p0 = np.array([prev.get(n, x) for n, x in zip(prob2.point_names, batch.points_enu, strict=True)])  # fmt: skip
    ref = _warm_reference(prob2, opts, p0, list(base.thetas), max_iterations=300)
    assert ref.termination.name.endswith("CONVERGED")
    for budget, tol_px in ((10, 1e-2), (60, 1e-3)):
        session = AdjustmentSession.from_result(prob, opts, base)
        session.max_iterations = budget
        rep = session.add_gcps(**_new_gcp_args(block, gcps[5:]))
        assert rep.converged == (budget == 60)
        d_px, d_m, r_inc, ks = _compare(session, ref, prob2)
        assert d_px <= tol_px and d_m <= 1e-3
        np.testing.assert_array_equal(r_inc.outliers[ks], ref.outliers)

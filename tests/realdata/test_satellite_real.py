"""Satellite adjustment on real RPCs and real measured GCPs (../shared/data; skipped without it)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite
from blockgraph.factors.bias import BiasModel
from blockgraph.factors.robust import RobustLoss
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.io import read_rpc


def _table_block(shared_data, table: str, rpc_file: str) -> SatelliteBlock:
    d = shared_data / "gcp_tables_ikonos_spot6"
    model = read_rpc(d / rpc_file)
    with open(d / table, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["lon_deg"]]
    ids = tuple(r["name"] for r in rows)
    n = len(ids)

    def col(k: str) -> np.ndarray:
        return np.array([float(r[k]) for r in rows])

    nan = np.full(n, np.nan)
    pts = GroundPoints(
        ids, (PointRole.GCP,) * n, col("lon_deg"), col("lat_deg"), col("height_m"), nan, nan
    )
    obs = ImageObservations((model.name,) * n, ids, col("sample_col"), col("line_row"), np.ones(n))
    return SatelliteBlock((model,), pts, obs)


def _qb2_block(shared_data) -> SatelliteBlock:
    d = shared_data / "orthority_testdata" / "rpc"
    model = read_rpc(d / "qb2_basic1b.tif")
    feats = json.loads((d / "gcps.geojson").read_text())["features"]
    ids = tuple(f["properties"]["id"] for f in feats)
    lon, lat, h = np.array([f["geometry"]["coordinates"] for f in feats]).T
    col, row = np.array([f["properties"]["ji"] for f in feats]).T
    n = len(ids)
    pts = GroundPoints(
        ids, (PointRole.GCP,) * n, lon, lat, h, np.full(n, np.nan), np.full(n, np.nan)
    )
    return SatelliteBlock(
        (model,), pts, ImageObservations((model.name,) * n, ids, col, row, np.ones(n))
    )


def test_quickbird_shift_removes_the_three_pixel_bias(shared_data) -> None:
    block = _qb2_block(shared_data)
    adj = adjust_satellite(
        block, SatelliteOptions(bias=BiasModel.SHIFT, robust=RobustLoss.L2), write_back_rpcs=True
    )
    shift = adj.result.bias[0].values
    # Raw residuals are (-2.98, -2.09) px on average (measured - projected): the shift is that.
    assert shift == pytest.approx([-2.98, -2.09], abs=0.1)
    assert adj.gcps.rmse_px <= 0.15
    assert adj.rpc_writeback_max_px < 1e-6


def test_spot6_good_table_affine_within_published_residual(shared_data) -> None:
    adj = adjust_satellite(
        _table_block(shared_data, "GCP3.csv", "RPC2.XML"),
        SatelliteOptions(robust=RobustLoss.L2),
        write_back_rpcs=False,
    )
    assert adj.gcps.count == 8
    assert adj.gcps.rmse_px <= 2.1


def test_ikonos_affine_beats_shift(shared_data) -> None:
    for table, rpc, affine_max in (
        ("GCP_IKONOS_pan1.csv", "RPC_IKONOS_pan1.txt", 12.5),
        ("GCP_IKONOS_bgrn.csv", "RPC_IKONOS_bgrn.txt", 3.3),
    ):
        block = _table_block(shared_data, table, rpc)
        shift = adjust_satellite(
            block,
            SatelliteOptions(bias=BiasModel.SHIFT, robust=RobustLoss.L2),
            write_back_rpcs=False,
        )
        affine = adjust_satellite(
            block,
            SatelliteOptions(bias=BiasModel.AFFINE, robust=RobustLoss.L2),
            write_back_rpcs=False,
        )
        assert affine.gcps.rmse_px < shift.gcps.rmse_px
        assert affine.gcps.rmse_px <= affine_max


def test_localisation_across_a_huge_domain_masks_without_warnings(shared_data) -> None:
    # SkySat's RPC has a 1-degree ground domain around a small image: far from the image the
    # ground->image polynomial is not invertible; those points must come back NaN, silently masked.
    model = read_rpc(
        shared_data
        / "rpc_samples_rpcm"
        / "20191015_073816_ssc1d3_0011_basic_l1a_panchromatic_dn_RPC.TXT"
    )
    rng = np.random.default_rng(0)
    n = 2000
    lon = model.lon_off + model.lon_scale * rng.uniform(-1, 1, n)
    lat = model.lat_off + model.lat_scale * rng.uniform(-1, 1, n)
    h = model.h_off + model.h_scale * rng.uniform(-1, 1, n)
    col, row = model.image_from_ground(lon, lat, h)
    lo, la, ok = model.localise(
        col, row, h
    )  # filterwarnings=error turns any RuntimeWarning into a failure
    assert 0 < ok.mean() < 1
    assert np.isnan(lo[~ok]).all() and np.isnan(la[~ok]).all()
    e = model.extent()
    inside = ok & (col > e.col_min) & (col < e.col_max)
    assert np.max(np.abs(lo[inside] - lon[inside])) < 1e-9


def test_spot6_noisy_table_is_flagged_by_tukey_and_the_good_table_survives(shared_data) -> None:
    # GCP2 (44 noisy points, ~25 px even after an affine) and GCP3 (8 good points, 2.05 px after
    # an affine) measure the same SPOT-6 image. Declared image sigma 3 px for all.
    d = shared_data / "gcp_tables_ikonos_spot6"
    model = read_rpc(d / "RPC2.XML")
    rows = []
    for table in ("GCP2.csv", "GCP3.csv"):
        with open(d / table, newline="") as fh:
            rows += [r for r in csv.DictReader(fh) if r["lon_deg"]]
    ids = tuple(r["name"] for r in rows)
    n = len(ids)
    good = np.array([i.startswith("GCP_new") for i in ids])
    assert good.sum() == 8 and n == 52

    def col(k: str) -> np.ndarray:
        return np.array([float(r[k]) for r in rows])

    nan = np.full(n, np.nan)
    pts = GroundPoints(
        ids, (PointRole.GCP,) * n, col("lon_deg"), col("lat_deg"), col("height_m"), nan, nan
    )
    obs = ImageObservations(
        (model.name,) * n, ids, col("sample_col"), col("line_row"), np.full(n, 3.0)
    )
    block = SatelliteBlock((model,), pts, obs)
    l2 = adjust_satellite(block, SatelliteOptions(robust=RobustLoss.L2), write_back_rpcs=False)
    tukey = adjust_satellite(
        block, SatelliteOptions(robust=RobustLoss.TUKEY), write_back_rpcs=False
    )

    def rms_good(adj) -> float:
        return float(np.sqrt(np.mean(np.sum(adj.result.residuals_px[good] ** 2, axis=1))))

    assert rms_good(l2) > 15.0  # least squares is dragged off by the noisy table
    assert tukey.result.outliers[~good].sum() >= 28  # most of the noisy table is flagged
    assert not tukey.result.outliers[good].any()  # and none of the good points
    assert rms_good(tukey) <= 3.0


def test_a_fit_that_rejects_most_of_the_control_is_warned_about(shared_data, caplog) -> None:
    """SPOT-6 GCP2 alone with the default 1 px image sigma: Tukey keeps 1 of the 44 GCP marks
    (before: exit 0, no warning, bias sigmas ~1 px while the GCPs' RMS is 29 px); the good GCP3
    table keeps most of them, naming the two it rejected. report.json carries the warnings."""
    from blockgraph.analysis.satellite import report_dict

    noisy = _table_block(shared_data, "GCP2.csv", "RPC2.XML")
    with caplog.at_level("WARNING", logger="blockgraph.analysis.satellite"):
        adj = adjust_satellite(noisy, SatelliteOptions(bias=BiasModel.SHIFT), write_back_rpcs=False)  # fmt: skip
    # the GCPs named (every mark of 43 rejected), then the majority warning
    assert len(adj.warnings) == 2 and "rejected every image mark of 43 GCP(s)" in adj.warnings[0], adj.warnings  # fmt: skip
    most = adj.warnings[1]
    assert "rejected 43 of 44 image observations of the GCPs" in most
    assert "rests on the 1 it kept (GCP2_7)" in most and "--robust huber" in most
    assert (
        all(w in caplog.text for w in adj.warnings) and report_dict(adj)["warnings"] == adj.warnings
    )
    good = adjust_satellite(_table_block(shared_data, "GCP3.csv", "RPC2.XML"),
                            SatelliteOptions(bias=BiasModel.SHIFT), write_back_rpcs=False)  # fmt: skip
    # no majority warning; the two GCPs whose marks Tukey rejected are named (silent before)
    assert not any("image observations of the GCPs" in w for w in good.warnings), good.warnings
    assert len(good.warnings) == 1 and "of 2 GCP(s) GCP_new_3, GCP_new_8" in good.warnings[0]
    assert report_dict(good)["gcps"]["rejected"] == ["GCP_new_3", "GCP_new_8"]


def test_the_residual_map_draws_rejected_gcps_apart(shared_data, tmp_path, monkeypatch) -> None:
    """residuals.png labels the GCPs the robust loss rejected "gcp (rejected)" (before: the 43
    rejected SPOT-6 GCP2 points were drawn as the one kept)."""
    import blockgraph.analysis.plots as plots
    from blockgraph.analysis.satellite import write_satellite_outputs

    seen: dict[str, list[str]] = {}
    monkeypatch.setattr(
        plots, "residual_vector_map", lambda path, *a, **k: seen.setdefault("labels", a[4])
    )
    adj = adjust_satellite(_table_block(shared_data, "GCP2.csv", "RPC2.XML"),
                           SatelliteOptions(bias=BiasModel.SHIFT), write_back_rpcs=False)  # fmt: skip
    write_satellite_outputs(adj, tmp_path / "o")
    labels = seen["labels"]
    assert labels.count("gcp (rejected)") == 43 and labels.count("gcp") == 1

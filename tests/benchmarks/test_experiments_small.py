"""Small, fast versions of the virtual-strip and GCP-distribution experiments (benchmarks/).

They run the benchmark scripts' own functions on small simulated blocks and assert the orderings
the full experiments are about (expected values from the simulation's truth, not from earlier
output): a virtual strip adjusted with 4 corner GCPs per pass is sub-pixel and matches the strip
scene, standard scenes with the same GCPs are clearly worse (under-determined without tie points);
straight-line 3-zone GCP patterns are worse than spread ones, and all 9 zones reach the noise floor.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from tests.bench_modules import load_benchmark


@pytest.fixture(scope="module")
def vs() -> ModuleType:
    return load_benchmark("virtual_strip")


@pytest.fixture(scope="module")
def gd() -> ModuleType:
    return load_benchmark("gcp_distribution")


def test_virtual_strip_ordering_with_4_corner_gcps(vs: ModuleType) -> None:
    cases = ("strip scene", "virtual strip", "standard scenes", "standard scenes, no ties")
    res = vs.run_experiment(vs.Config.quick(seed=1), patterns=("4",), cases=cases)
    runs = {r["case"]: r for r in res["runs"]}
    strip, virtual, scenes = runs["strip scene"], runs["virtual strip"], runs["standard scenes"]
    assert res["simulated_rpc_bias_px"]["rms"] > 5.0  # there is a real bias to remove
    assert strip["status"] == virtual["status"] == "ok"
    assert strip["n_gcps"] == virtual["n_gcps"] == 8  # 4 corners x 2 passes
    # Virtual strip: sub-pixel check RMSE from 4 corner GCPs per pass, and the model itself is
    # within a third of a pixel of the truth.
    assert virtual["rmse_px"] < 1.0 and virtual["truth_rmse_px"] < 0.5
    assert virtual["max_bias_sigma_px"] < 0.5
    # Strip scene ≈ virtual strip.
    assert abs(strip["rmse_px"] - virtual["rmse_px"]) < 0.05
    assert abs(strip["truth_rmse_px"] - virtual["truth_rmse_px"]) < 0.05
    # Standard scenes with the same GCPs: ill-conditioned (tie points only) and clearly worse.
    assert scenes["status"] == "ok"
    assert scenes["truth_rmse_px"] > 3 * virtual["truth_rmse_px"]
    assert scenes["rmse_px"] > 2 * virtual["rmse_px"]
    assert scenes["max_bias_sigma_px"] > 5 * virtual["max_bias_sigma_px"]
    # Without tie points, scenes with fewer than three GCPs have free bias parameters.
    nt = runs["standard scenes, no ties"]
    assert nt["status"] == "under-determined" and nt["n_free"] > 0
    assert all("." in p for p in nt["free_parameters"])


def test_zone_categories_and_subsets(gd: ModuleType) -> None:
    subsets = gd.all_subsets()
    assert len(subsets) == 511 and len(set(subsets)) == 511
    cats = [gd.category(z) for z in subsets if len(z) == 3]
    assert cats.count("row") == 3 and cats.count("column") == 3 and cats.count("diagonal") == 2
    assert gd.category((0, 2, 6)) == "spread" and gd.category((0, 2, 7)) == "spread"
    assert gd.category((0, 1, 3)) == "other"
    z = gd.zone_of(np.array([-0.5, 7999.4, 8000.0, 23999.5]), np.array([0.0, 0.0, 16000.0, 23999.5]), 24000, 24000)  # fmt: skip
    assert z.tolist() == [0, 0, 7, 8]


def test_gcp_distribution_lines_worse_than_spread(gd: ModuleType) -> None:
    cfg = gd.Config.quick(seed=3)
    sim = gd.simulate_kompsat3a_block(cfg.spec, seed=cfg.seed)
    (zb,) = gd.zone_blocks(sim, per_zone=3, seed=cfg.seed, draws=1)
    three = [z for z in gd.all_subsets((3,))]
    lines = [gd.run_subset(zb, z) for z in three if gd.category(z) in ("row", "column", "diagonal")]
    spread = [gd.run_subset(zb, z) for z in three if gd.category(z) == "spread"]
    every = gd.run_subset(zb, range(9))
    one = gd.run_subset(zb, (4,))
    assert len(lines) == 8 and len(spread) == 8
    assert all(r["status"] == "ok" for r in lines + spread + [every, one])

    def mean(rs: list[dict], key: str) -> float:
        return float(np.mean([r[key] for r in rs]))

    assert mean(lines, "truth_rmse_px") > 1.5 * mean(spread, "truth_rmse_px")
    assert mean(lines, "rmse_px") > mean(spread, "rmse_px")
    # All 9 zones: at the noise floor (check residuals include ~0.9 px/axis survey noise).
    assert every["truth_rmse_px"] < 0.6 and every["rmse_px"] < 1.8
    assert one["truth_rmse_px"] > 3 * every["truth_rmse_px"]
    # run_subset is pure: the same inputs give the same numbers.
    again = gd.run_subset(zb, range(9))
    assert {k: v for k, v in again.items() if not k.endswith("_s")} == {
        k: v for k, v in every.items() if not k.endswith("_s")
    }

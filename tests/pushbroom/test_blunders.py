"""GCP coordinate blunders: rejected by the default robust schedule when they stay inside the
image, refused with a named error when they are too many to separate.

Before: a GCP 0.5 deg off diverged (yaw 0.2 rad, checks 22926 px; now stopped before the solve,
tests/pushbroom/test_input_checks.py); six of twelve GCPs moved by up to 1.5 km gave checks of
113 px and yaw 4.3e4 µrad, "converged", written without a word.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom
from blockgraph.errors import ConvergenceError
from blockgraph.graphs.pushbroom_block import PushbroomBlock
from blockgraph.sensors.pushbroom.synthetic import CircularOrbit, synthetic_pushbroom
from tests.pushbroom.simblock import SimBlock, grid_uv, simulate

TRUTH_URAD = np.array([20.0, -10.0, 30.0])


@pytest.fixture(scope="module")
def sim() -> SimBlock:
    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    strip = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=5000, n_rows=20000, gsd_m=2.1, name="strip")  # fmt: skip
    base = strip.identity_correction(0, 0)
    v = base.to_vector()
    v[:3] = TRUTH_URAD * 1e-6
    truth = strip.with_correction(base.with_vector(v))
    rng = np.random.default_rng(21)
    return simulate([strip], [truth], rng, gcp_uv=grid_uv(strip, 3, 4), check_uv=grid_uv(strip, 3, 3, 0.2))  # fmt: skip


def _moved(sim: SimBlock, moves_m: dict[str, tuple[float, float]]) -> PushbroomBlock:
    b = sim.block
    lon, lat = b.points.lon_deg.copy(), b.points.lat_deg.copy()
    for pid, (de, dn) in moves_m.items():
        j = b.points.ids.index(pid)
        lon[j] += de / (111320.0 * np.cos(np.radians(lat[j])))
        lat[j] += dn / 110900.0
    return PushbroomBlock(b.models, replace(b.points, lon_deg=lon, lat_deg=lat), b.observations)


@pytest.mark.parametrize("move_m", [(1000.0, 0.0), (0.0, -3000.0)])
def test_one_blundered_gcp_inside_the_image_is_rejected(sim: SimBlock, move_m) -> None:
    opts = PushbroomOptions(rpc_fit=False)  # the defaults: order 0, L2 -> Huber -> Tukey
    clean = adjust_pushbroom(sim.block, opts)
    adj = adjust_pushbroom(_moved(sim, {"g4": move_m}), opts)  # 480 / 1430 px off
    o, sol = adj.block.observations, adj.solution
    assert {o.point[adj.info.obs_index[k]] for k in np.flatnonzero(sol.outliers)} == {"g4"}
    est = sol.estimates[0]
    assert np.all(np.abs(est.values - TRUTH_URAD) < 3 * est.sigmas), (est.values, est.sigmas)
    # Measured: 0.49 px with and without the blunder (5.5 px before the adjustment).
    assert adj.checkpoints.rmse_px < 1.05 * clean.checkpoints.rmse_px < 0.6


def test_too_many_blundered_gcps_are_refused(sim: SimBlock) -> None:
    # Six of the twelve GCPs moved by 0.6-1.6 km (east, north m); all still project into the image.
    moves = {"g1": (-1444.0, 622.0), "g10": (-1496.0, 10.0), "g6": (-190.0, -890.0),
             "g11": (-525.0, 919.0), "g0": (-551.0, -1053.0), "g3": (596.0, -154.0)}  # fmt: skip
    ids = set(moves)
    block = _moved(sim, moves)
    with pytest.raises(ConvergenceError, match=r"implausible solution: the robust loss rejected \d+ of the 12 image observations.*check points got worse.*GCPs are wrong") as exc:  # fmt: skip
        adjust_pushbroom(block, PushbroomOptions(rpc_fit=False))
    # The hint lists GCPs by their deviation from the median unadjusted residual: blunders first.
    hint = str(exc.value).split("unadjusted model: ")[1].split(". ")[0]
    named = [part.split(" in ")[0] for part in hint.split(", ")]
    assert len(named) == 5 and set(named) <= set(ids), (named, ids)
    # six blunders stand out through the unadjusted model: the GCPs lead the diagnosis
    assert str(exc.value).split("Most likely ")[1].startswith("several GCPs are wrong")


def test_an_order_0_fit_of_a_drifting_strip_is_said_to_underfit(sim: SimBlock) -> None:
    """A strip whose attitude drifts (a linear pitch/yaw term, 40 urad at the ends) with clean GCPs:
    order 0 leaves residuals Tukey rejects and the fit is refused — before, with the advice that
    "several GCPs are wrong"; now it says the model is too simple (and order 1 solves it)."""
    from tests.pushbroom.simblock import with_true_attitude

    strip = sim.block.models[0]
    drift = np.zeros((3, 2))
    drift[:, 0] = TRUTH_URAD * 1e-6
    drift[1:, 1] = 40e-6
    truth = with_true_attitude(strip, drift)
    rng = np.random.default_rng(5)
    drifting = simulate([strip], [truth], rng, gcp_uv=grid_uv(strip, 3, 4), check_uv=grid_uv(strip, 3, 3, 0.2))  # fmt: skip
    with pytest.raises(ConvergenceError, match="implausible solution") as exc:
        adjust_pushbroom(drifting.block, PushbroomOptions(rpc_fit=False))
    lead = str(exc.value).split("Most likely ")[1]
    assert lead.startswith("the correction model is too simple") and "--attitude-order 1" in lead, (
        lead
    )
    ok = adjust_pushbroom(drifting.block, PushbroomOptions(rpc_fit=False, attitude_order=1))
    assert ok.checkpoints.rmse_px < 1.0


def test_with_two_gcp_marks_the_refusal_ranks_neither_cause(sim: SimBlock) -> None:
    """Two marks in an image deviate from their median by the same amount: no blunder can stand
    out, so the refusal names both causes without ranking them (review: it always blamed the
    model)."""
    from types import SimpleNamespace

    from blockgraph.analysis.accuracy import AccuracySummary
    from blockgraph.analysis.pushbroom import _check_plausible

    strip = sim.block.models[0]
    two = simulate([strip], [strip], np.random.default_rng(3), gcp_uv=grid_uv(strip, 1, 2))
    summary = lambda px: AccuracySummary(4, 8, px, px, px, px, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # noqa: E731
    sol = SimpleNamespace(outliers=np.array([True, True]))  # every GCP mark rejected
    pts = two.block.points
    with pytest.raises(ConvergenceError, match="implausible solution") as exc:
        _check_plausible(two.block, pts, sol, summary(9.0), summary(1.0), 0)  # type: ignore[arg-type]
    text = str(exc.value)
    assert (
        "Either several GCPs are wrong" in text
        and "; or the correction model is too simple" in text
    ), text

"""Under-determined pushbroom set-ups stop before the solve with pushbroom advice.

An orbital position bias without a prior on one image ran to a kilometre-sized, meaningless
solution (the theta-unit sigma test's 1e4 µrad / m / ppm let it through); the shared rank
test's advice named the RPC adjustment's option (SolverOptions.bias_prior_sigma_px).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom
from blockgraph.errors import UnderconstrainedError
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.solvers.pushbroom import UNDERCONSTRAINED_ADVICE
from tests.pushbroom.simblock import SimBlock, long_strip, offset_block


@pytest.fixture(scope="module")
def strip() -> PushbroomModel:
    return long_strip()


@pytest.fixture(scope="module")
def sim(strip: PushbroomModel) -> SimBlock:
    return offset_block(strip)


def test_position_bias_without_prior_on_one_image_is_underconstrained(sim: SimBlock) -> None:
    # Before: it ran (the theta-unit test's 1e4 µrad / m / ppm passed), returning a position bias
    # of hundreds of metres traded against roll/pitch. Ground-equivalent sigma here: ~850 x the
    # median observation's 0.63 m.
    opts = PushbroomOptions(position=True, rpc_fit=False)
    with pytest.raises(UnderconstrainedError, match="ground-equivalent sigma") as exc:
        adjust_pushbroom(sim.block, opts)
    assert {"strip.across_m", "strip.roll_0_urad"} <= set(exc.value.free), exc.value.free
    assert str(exc.value).endswith(UNDERCONSTRAINED_ADVICE)
    assert "--position-prior-sigma" in str(exc.value) and "bias_prior_sigma_px" not in str(
        exc.value
    )
    # With the ephemeris accuracy as a prior it is determined and runs.
    adj = adjust_pushbroom(sim.block, replace(opts, position_prior_sigma_m=5.0))
    assert adj.solution.converged and adj.checkpoints.rmse_px < 1.0
    # The threshold is an option (inf disables the ground test; max_sigma keeps its meaning).
    adjust_pushbroom(sim.block, replace(opts, max_dilution=float("inf")))
    with pytest.raises(UnderconstrainedError, match="µrad / m / ppm"):
        adjust_pushbroom(sim.block, replace(opts, max_dilution=float("inf"), max_sigma=100.0))


def test_rank_errors_carry_pushbroom_advice(sim: SimBlock) -> None:
    # No control at all: the shared rank test raises, worded for the pushbroom corrections.
    b = sim.block
    gcp_only = PushbroomOptions(gcp_ids=("g0",), attitude_order=2, rpc_fit=False)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust_pushbroom(b, gcp_only)
    msg = str(exc.value)
    assert "free direction" in msg and msg.endswith(UNDERCONSTRAINED_ADVICE), msg
    assert "in the correction parameters" in msg and "bias" not in msg, msg
    assert (
        "bias_prior_sigma_px" not in msg
        and "--attitude-order" in msg
        and "--attitude-prior-sigma" in msg
    )
    assert any(n.endswith("_2_urad") for n in exc.value.free)

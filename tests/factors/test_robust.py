"""Robust losses: weights are rho'(s)/s, thresholds, schedule defaults."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.factors.robust import TUKEY_C, RobustLoss, RobustSchedule, robust_rho, robust_weight


@pytest.mark.parametrize(
    "loss,c", [(RobustLoss.L2, 1.0), (RobustLoss.HUBER, 1.345), (RobustLoss.TUKEY, 4.685)]
)
def test_weight_is_derivative_of_rho_over_s(loss: RobustLoss, c: float) -> None:
    s = np.linspace(0.05, 8.0, 300)
    eps = 1e-6
    drho = (robust_rho(loss, s + eps, c) - robust_rho(loss, s - eps, c)) / (2 * eps)
    np.testing.assert_allclose(robust_weight(loss, s, c), drho / s, atol=1e-6)


def test_tukey_rejects_beyond_threshold_and_default_schedule() -> None:
    sched = RobustSchedule.tukey()
    assert [st.loss for st in sched.stages] == [RobustLoss.L2, RobustLoss.HUBER, RobustLoss.TUKEY]
    assert sched.final.threshold == TUKEY_C == 4.685
    assert robust_weight(RobustLoss.TUKEY, np.array([4.7]), TUKEY_C)[0] == 0.0
    np.testing.assert_array_equal(sched.outliers(np.array([1.0, 4.6, 4.7])), [False, False, True])
    assert not RobustSchedule.none().outliers(np.array([100.0])).any()
    np.testing.assert_array_equal(
        RobustSchedule.huber().outliers(np.array([2.0, 5.0])), [False, True]
    )
    assert (
        RobustLoss.parse("tukey") is RobustLoss.TUKEY and RobustLoss.parse("none") is RobustLoss.L2
    )

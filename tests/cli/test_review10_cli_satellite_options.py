"""Review 10: ``SatelliteOptions`` holds its sigmas to the bounds of every sigma of a block
(``MIN_SIGMA_M`` for ``gcp_sigma_xy_m`` / ``gcp_sigma_h_m``, ``MIN_SIGMA_PX`` for
``bias_prior_sigma_px``) at construction, naming its own fields; before, 1e-9 was accepted and
refused downstream under ``SolverOptions`` / ``SatelliteBlock.problem`` argument names."""

from __future__ import annotations

import pytest

from blockgraph.analysis.satellite import SatelliteOptions
from blockgraph.errors import InvalidInputError
from blockgraph.graphs.observations import MIN_SIGMA_M, MIN_SIGMA_PX


@pytest.mark.parametrize(
    ("name", "bound", "unit"),
    [("gcp_sigma_xy_m", MIN_SIGMA_M, "m"), ("gcp_sigma_h_m", MIN_SIGMA_M, "m"),
     ("bias_prior_sigma_px", MIN_SIGMA_PX, "px")],
)  # fmt: skip
@pytest.mark.parametrize("value", [1e-9, 1e-300])
def test_tiny_sigmas_are_refused_under_the_options_own_names(name: str, bound: float, unit: str, value: float) -> None:  # fmt: skip
    with pytest.raises(InvalidInputError) as info:
        SatelliteOptions(**{name: value})
    msg = str(info.value)
    assert msg.startswith(f"SatelliteOptions.{name} must be at least {bound:g} {unit}, got {value:g}"), msg  # fmt: skip
    assert "SolverOptions" not in msg and "problem(" not in msg
    assert getattr(SatelliteOptions(**{name: bound}), name) == bound  # the bound itself passes


def test_non_positive_keeps_its_message_and_none_is_no_prior() -> None:
    with pytest.raises(InvalidInputError, match="option bias_prior_sigma_px must be positive or None, got -1.0"):  # fmt: skip
        SatelliteOptions(bias_prior_sigma_px=-1.0)
    with pytest.raises(InvalidInputError, match="option gcp_sigma_h_m must be positive, got 0"):
        SatelliteOptions(gcp_sigma_h_m=0.0)
    assert SatelliteOptions(bias_prior_sigma_px=None).bias_prior_sigma_px is None

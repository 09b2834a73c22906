"""Frame blocks and the UAV session refuse sigmas below any measurement (review 10, defect 1).
Before: ``adjust frame --image-sigma 1e-300`` ended "stage none: cost became non-finite", and
``FrameSession.add_gcps(..., 1e-300, 1e-300)`` returned converged=True."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.solvers.incremental import FrameSession
from tests.uav.blocks import make_block


@pytest.fixture(scope="module")
def small():
    return make_block(seed=4, n_strips=2, n_per_strip=5, n_points=250, n_gcp=4, n_check=3).block


def test_a_frame_block_names_the_tiny_sigma(small) -> None:
    b = small
    k = 7
    sig = b.obs_sigma_px.copy()
    sig[k] = 1e-300
    img, pt = b.image_names[int(b.obs_image[k])], b.point_names[int(b.obs_point[k])]
    with pytest.raises(InvalidInputError, match=rf"FrameBlock.obs_sigma_px: the observation of '{pt}' in '{img}' must be at least 0.0001 px, got 1e-300"):  # fmt: skip
        replace(b, obs_sigma_px=sig)
    j = int(np.flatnonzero(b.gcp_mask)[1])
    sv = b.control_sigma_v_m.copy()
    sv[j] = 1e-300
    with pytest.raises(InvalidInputError, match=rf"GCP '{b.point_names[j]}': control_sigma_v_m must be at least 1e-05 m"):  # fmt: skip
        replace(b, control_sigma_v_m=sv)
    sh = b.gps_sigma_h_m.copy()
    sh[2] = 1e-300
    with pytest.raises(InvalidInputError, match=rf"the GPS of image '{b.image_names[2]}': gps_sigma_h_m must be at least 1e-05 m"):  # fmt: skip
        replace(b, gps_sigma_h_m=sh)
    sv = b.control_sigma_v_m.copy()
    sv[np.flatnonzero(b.tie_mask)[0]] = 1e-300  # a tie point's control sigma is not used
    replace(b, control_sigma_v_m=sv)


def test_the_uav_session_refuses_tiny_gcp_sigmas(small) -> None:
    s = FrameSession(small)
    j = int(np.flatnonzero(small.check_mask)[0])
    x = small.control_enu[j]
    n_hist = len(s.history)
    for sh, sv, arg in ((1e-300, 0.05, "sigma_h_m"), (0.02, 1e-12, "sigma_v_m")):
        with pytest.raises(InvalidInputError, match=rf"FrameSession.add_gcps: {arg}\[0\] \(point '{small.point_names[j]}'\) must be at least 1e-05 m"):  # fmt: skip
            s.add_gcps([j], x[None], sh, sv)
    assert len(s.history) == n_hist and s.block.check_mask[j]
    rep = s.add_gcps([j], x[None], 0.02, 0.05)
    assert rep.converged and np.isfinite(s.result().points_enu[j]).all()

"""The UAV session refuses a survey that cannot be of its point, as the satellite session does
(review 10, defect 5). Before: ``FrameSession.add_gcps`` took control 1e7 m from the point, or
lon/lat passed as ENU, and returned converged=True."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.solvers.incremental import FrameSession, ImplausibleObservationError
from tests.uav.blocks import make_block


@pytest.fixture(scope="module")
def small():
    return make_block(seed=4, n_strips=2, n_per_strip=5, n_points=250, n_gcp=4, n_check=3).block


def test_surveys_far_from_the_point_are_refused_before_anything_changes(small) -> None:
    s = FrameSession(small)
    chk = int(np.flatnonzero(small.check_mask)[0])  # not in the graph: its rays' intersection
    gcp = int(np.flatnonzero(small.gcp_mask)[0])  # in the graph: the session's estimate
    x_chk, x_gcp = small.control_enu[chk], small.control_enu[gcp]
    n_hist = len(s.history)
    with pytest.raises(ImplausibleObservationError, match=rf"survey of '{small.point_names[chk]}' \(control_enu\[0\]\) lies 1.732e\+07 m from the intersection of its rays .*not lon/lat"):  # fmt: skip
        s.add_gcps([chk], (x_chk + 1e7)[None], 0.02, 0.05)
    with pytest.raises(ImplausibleObservationError, match=rf"survey of '{small.point_names[gcp]}' \(control_enu\[1\]\) lies 2\d\d\d m from where the session puts the point"):  # fmt: skip
        s.add_gcps([chk, gcp], np.stack([x_chk, x_gcp + [2000.0, 500.0, 0.0]]), 0.02, 0.05)
    lon, lat, h = small.frame.geodetic_from_enu(x_chk[None])
    lonlat = np.column_stack([lon, lat, h])
    with pytest.raises(ImplausibleObservationError, match=r"it is the point's longitude, latitude \(deg\) and height"):  # fmt: skip
        s.add_gcps([chk], lonlat, 0.02, 0.05)  # some 100 m off only: recognised as degrees
    with pytest.raises(ImplausibleObservationError, match="it is the point's longitude, latitude"):
        s.add_gcps([chk], lonlat[:, [1, 0, 2]], 0.02, 0.05)  # (lat, lon)
    assert len(s.history) == n_hist and s.block.check_mask[chk]
    # a survey tens of metres off (a GPS-only block's datum may be) is the robust solve's to judge
    rep = s.add_gcps([chk], (x_chk + [30.0, 0.0, 0.0])[None], 0.02, 0.05)
    assert rep.iterations >= 1 and s.block.gcp_mask[chk]

"""Session inputs a research user gets wrong (review 9), refused before the session changes:
lon/lat given as ENU for a point the session holds (no new marks: before, the biases moved by
6681 px, "converged" False, no error), a GCP with neither marks nor a point of the session (an
IndexError under L2, a dangling prior 3,264 km high under Huber), a new tie point with one ray
(accepted, then every result() raised "point 608 is not determined"), names given as a string
(remove_gcps("gcp_0000") answered "names given twice: ['0']")."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.solvers.incremental import AdjustmentSession, ImplausibleObservationError
from tests.incremental.test_session_atomic import l2_session  # noqa: F401  (the fixture)


def _unchanged(s: AdjustmentSession):  # type: ignore[no-untyped-def]
    return s.theta.copy(), s.points.copy(), s.problem.point_names, len(s.history)


def _same(s: AdjustmentSession, before) -> None:  # type: ignore[no-untyped-def]
    theta, points, names, n_hist = before
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    assert s.problem.point_names == names and len(s.history) == n_hist


def test_lon_lat_survey_of_an_existing_point_is_refused(l2_session) -> None:  # noqa: F811
    _block, _gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    before = _unchanged(s)
    tie = next(n for n in s.problem.point_names if n.startswith("tie"))
    lon, lat, h = prob.frame.geodetic_from_enu(s.points[[s.problem.point_names.index(tie)]])
    with pytest.raises(ImplausibleObservationError, match=rf"survey of '{tie}' lies .* m from where the session puts") as exc:  # fmt: skip
        s.add_gcps([tie], np.column_stack([lon, lat, h]), 0.5, 1.0)
    assert "not lon/lat" in str(exc.value)
    _same(s, before)
    # the same point surveyed where it is (ENU) is taken
    j = s.problem.point_names.index(tie)
    rep = s.add_gcps([tie], s.points[[j]] + 0.3, 0.5, 1.0)
    assert rep.converged


def test_a_gcp_without_marks_or_point_and_a_one_ray_tie_are_refused(l2_session) -> None:  # noqa: F811
    _block, _gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    before = _unchanged(s)
    with pytest.raises(InvalidInputError, match=r"\['GHOST'\] are neither points of the session nor given image marks"):  # fmt: skip
        s.add_gcps(["GHOST"], [[1e3, 2e3, 3e2]], 0.5, 1.0)
    with pytest.raises(
        InvalidInputError, match=r"new tie point\(s\) \['NEWTIE'\] have one observation"
    ):
        s.add_observations([0], ["NEWTIE"], [[100.0, 200.0]], new_points_enu0={"NEWTIE": np.zeros(3)})  # fmt: skip
    with pytest.raises(
        InvalidInputError, match="names must be a sequence of point names, got the string"
    ):
        s.remove_gcps("gcp_0000")  # type: ignore[arg-type]
    with pytest.raises(
        InvalidInputError, match="names must be a sequence of point names, got the string"
    ):
        s.add_gcps("g1", [[0.0, 0.0, 0.0]], 0.5, 1.0)  # type: ignore[arg-type]
    _same(s, before)
    s.result(covariance=True)  # the session still answers


def test_session_constructors_name_wrong_arguments(l2_session, tmp_path, capsys) -> None:  # noqa: F811
    from blockgraph.analysis.satellite import SatelliteOptions
    from blockgraph.cli.main import main
    from blockgraph.solvers.incremental import save_session

    block, gcps, prob, opts, base = l2_session
    with pytest.raises(InvalidInputError, match=r"expected a SolverOptions, got SatelliteOptions: .*solver_options\(\)"):  # fmt: skip
        AdjustmentSession.start(prob, SatelliteOptions())  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"expected an RpcBlockProblem, got SatelliteBlock: build it with block.problem"):  # fmt: skip
        AdjustmentSession.start(block)  # type: ignore[arg-type]
    other, _ = block.problem(gcp_ids=gcps[:5])  # other GCPs: other points in the solve
    assert other.point_names != prob.point_names
    with pytest.raises(InvalidInputError, match="the result is not of this problem"):
        AdjustmentSession.from_result(other, opts, base)  # was a numpy broadcast ValueError
    # a bare session saved by the API: blockgraph update says what it needs (was KeyError: 'block')
    save_session(AdjustmentSession.from_result(prob, opts, base), tmp_path / "bare")
    (tmp_path / "p.csv").write_text("id,role,lon_deg,lat_deg,h_m\ng_new,gcp,110.0,35.0,500.0\n")
    capsys.readouterr()
    assert main(["update", str(tmp_path / "bare"), "--points", str(tmp_path / "p.csv")]) == 2
    err = capsys.readouterr().err
    assert "is a bare AdjustmentSession" in err and "Traceback" not in err, err

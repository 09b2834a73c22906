"""A failed session update leaves the session as it was; damaged session files are named errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.robust import RobustSchedule
from blockgraph.solvers.adjust import SolverOptions, adjust
from blockgraph.solvers.incremental import AdjustmentSession, open_session, save_session
from tests.incremental.test_session import TIGHT, _compare, _gcp_ids, _new_gcp_args


@pytest.fixture(scope="module")
def l2_session(small_block):
    gcps = _gcp_ids(small_block)
    prob, _ = small_block.problem(gcp_ids=gcps[:12])
    opts = SolverOptions(robust=RobustSchedule.none(), **TIGHT)
    return small_block, gcps, prob, opts, adjust(prob, opts)


def test_removing_the_control_raises_and_leaves_the_session_unchanged(l2_session) -> None:
    # Before: GTSAM's C++ "Indeterminant linear system" RuntimeError escaped (`blockgraph update`
    # printed a traceback instead of re-solving in batch), and the session kept the removal
    # (306 -> 300 points, no GCP prior) with the old biases; result() then said "converged".
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    theta, points, names = s.theta.copy(), s.points.copy(), s.problem.point_names
    history = list(s.history)  # (the polish of the start)
    with pytest.raises(UnderconstrainedError, match=r"iSAM2 finds the reduced system indeterminate at the bias of '.+'") as exc:  # fmt: skip
        s.remove_gcps(gcps[:12])
    assert exc.value.free  # the group's parameters
    assert s.problem.point_names == names and s.problem.gcp.size == 12
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    assert s.history == history
    # and it goes on as if nothing had happened: an update matches the batch re-solve
    s.add_gcps(**_new_gcp_args(block, gcps[12:14]))
    prob2, _ = block.problem(gcp_ids=gcps[:14])
    d_px, d_m, _, _ = _compare(s, adjust(prob2, opts), prob2)
    assert d_px <= 0.01 and d_m <= 1e-3


def test_update_arguments_are_checked_before_anything_changes(l2_session) -> None:
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    with pytest.raises(InvalidInputError, match="remove_gcps: no GCP names"):
        s.remove_gcps([])  # before: a bare IndexError
    with pytest.raises(InvalidInputError, match="names given twice"):
        s.remove_gcps([gcps[0], gcps[0]])  # before: "some points have no ground prior"
    with pytest.raises(InvalidInputError, match=r"remove_gcps: 'nope' \(unknown point\)"):
        s.remove_gcps(["nope"])
    tie = next(n for n in s.problem.point_names if n.startswith("tie"))
    with pytest.raises(InvalidInputError, match=rf"remove_gcps: '{tie}' \(not a GCP\)"):
        s.remove_gcps([tie])
    with pytest.raises(InvalidInputError, match="add_gcps: no GCP names"):
        s.add_gcps([], np.zeros((0, 3)), 1.0, 1.0)  # before: recorded as an update
    args = _new_gcp_args(block, gcps[12:14])
    with pytest.raises(InvalidInputError, match=r"sigma_xy_m must be a scalar or one value per name \(2\)"):  # fmt: skip
        s.add_gcps(**{**args, "sigma_xy_m": np.ones(3)})  # before: numpy's broadcast ValueError
    with pytest.raises(InvalidInputError, match="sigma_h_m must be positive"):
        s.add_gcps(**{**args, "sigma_h_m": 0.0})
    assert [h.kind for h in s.history] == ["polish"] and s.problem.gcp.size == 12


def test_damaged_session_files_are_named(l2_session, tmp_path) -> None:
    # Before: pickle's UnpicklingError / EOFError / UnicodeDecodeError tracebacks.
    _, _, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    path = s.save(tmp_path / "s.pkl")
    data = path.read_bytes()
    for name, content in (("empty", b""), ("truncated", data[: len(data) // 3]),
                          ("flipped", data[:40] + bytes([data[40] ^ 0xFF]) + data[41:200]),
                          ("text", b"id,role,lon\n")):  # fmt: skip
        bad = tmp_path / f"{name}.pkl"
        bad.write_bytes(content)
        with pytest.raises(InvalidInputError, match=rf"{name}\.pkl: damaged or not a blockgraph satellite session .*re-run"):  # fmt: skip
            AdjustmentSession.open(bad)
    other = tmp_path / "other.pkl"
    other.write_bytes(pickle.dumps({"format": "something-else/1"}))
    with pytest.raises(InvalidInputError, match="not a blockgraph satellite session file.*found 'something-else/1'"):  # fmt: skip
        AdjustmentSession.open(other)
    with pytest.raises(InvalidInputError, match="no such file"):
        AdjustmentSession.open(tmp_path / "missing.pkl")
    # the output folder of `adjust satellite --out DIR`
    save_session(s, tmp_path / "dir")
    (tmp_path / "dir" / "session.pkl").write_bytes(data[:100])
    with pytest.raises(InvalidInputError, match=r"session\.pkl: damaged"):
        open_session(tmp_path / "dir")


def test_result_after_an_update_has_its_cost(l2_session) -> None:
    # Before: report.json final_cost was null after every update (the update stages carry NaN).
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    s.add_gcps(**_new_gcp_args(block, gcps[12:14]))
    a, b = s.result(covariance=False), s.result(covariance=True)
    assert np.isfinite(a.final_cost) and a.final_cost == pytest.approx(b.final_cost, rel=1e-12)
    prob2, _ = block.problem(gcp_ids=gcps[:14])
    assert a.final_cost == pytest.approx(adjust(prob2, opts).final_cost, rel=1e-6)


def test_new_marks_are_checked_like_the_batch_block(l2_session) -> None:
    # Before: add_gcps took a mark 1e6 px outside its image (the CLI refused it) and a repeat of
    # an existing observation was "a duplicate among the new observations".
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    args = _new_gcp_args(block, gcps[12:13])
    uv = np.array(args["uv_px"], dtype=float)
    uv[0, 0] += 1e6
    with pytest.raises(InvalidInputError, match=r"col .* lies far outside image '.+'.*mistyped"):
        s.add_gcps(**{**args, "uv_px": uv})
    o = s.problem.observations
    k = 0
    again = dict(image_index=[int(o.image_index[k])], point_names=[s.problem.point_names[int(o.point_index[k])]],
                 uv_px=o.uv_px[k : k + 1], sigma_px=1.0)  # fmt: skip
    with pytest.raises(
        InvalidInputError, match=r"observation \('.+', '.+'\) is already in the block"
    ):
        s.add_observations(**again)
    assert [h.kind for h in s.history] == ["polish"]


def test_misshapen_or_impossible_new_rows_are_refused_before_the_session_changes(l2_session) -> None:  # fmt: skip
    """Before: points_enu transposed or uv_px transposed were reshaped silently (NaN result,
    "converged"); lon/lat/h given as ENU moved the biases 415 px and rejected every GCP; a
    swapped col/row corrupted the session (result() then raised about unrelated tie points);
    image names as image_index raised ``ValueError: invalid literal for int()``."""
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    theta, points, history = s.theta.copy(), s.points.copy(), list(s.history)
    names = gcps[12:14]
    args = _new_gcp_args(block, names)
    uv = np.asarray(args["uv_px"], dtype=float)
    with pytest.raises(InvalidInputError, match=r"points_enu must have shape \(2, 3\).*got shape \(3, 2\)"):  # fmt: skip
        s.add_gcps(**{**args, "points_enu": args["points_enu"].T})
    with pytest.raises(InvalidInputError, match=rf"uv_px must have shape \({uv.shape[0]}, 2\)"):
        s.add_gcps(**{**args, "uv_px": uv.T})
    j = block.points.index_of(list(names))
    lonlath = np.column_stack([block.points.lon_deg[j], block.points.lat_deg[j], block.points.h_m[j]])  # fmt: skip
    with pytest.raises(InvalidInputError, match=r"px from its surveyed position.*not lon/lat"):
        s.add_gcps(**{**args, "points_enu": lonlath})
    with pytest.raises(InvalidInputError, match=r"col/row swapped|uv_px is \(col, row\)"):
        s.add_gcps(**{**args, "uv_px": uv[:, ::-1].copy()})
    with pytest.raises(InvalidInputError, match=r"image 'nope' is not in the session"):
        s.add_gcps(**{**args, "image_index": ["nope"] * uv.shape[0]})
    with pytest.raises(InvalidInputError, match=r"sigma_px must be a scalar or one value per observation"):  # fmt: skip
        s.add_gcps(**{**args, "sigma_px": np.ones(3 * uv.shape[0])})
    np.testing.assert_array_equal(s.theta, theta)
    np.testing.assert_array_equal(s.points, points)
    assert s.history == history
    # image names are accepted for image_index, with the same result as the indices
    by_name = {**args, "image_index": [block.image_names[i] for i in args["image_index"]]}
    s.add_gcps(**by_name)
    t = AdjustmentSession.from_result(prob, opts, base)
    t.add_gcps(**args)
    np.testing.assert_allclose(s.theta, t.theta, rtol=0, atol=1e-12)


def test_add_observations_names_a_new_tie_point_without_a_start(l2_session) -> None:
    """Review: a new tie point missing from new_points_enu0 raised a bare KeyError."""
    block, gcps, prob, opts, base = l2_session
    s = AdjustmentSession.from_result(prob, opts, base)
    o = s.problem.observations
    rows = dict(image_index=[int(o.image_index[0]), int(o.image_index[1])], point_names=["new_a", "new_a"],
                uv_px=o.uv_px[:2] + 3.0, sigma_px=1.0)  # fmt: skip
    with pytest.raises(InvalidInputError, match=r"new tie point\(s\) \['new_a'\] need a start"):
        s.add_observations(**rows, new_points_enu0={"other": [0.0, 0.0, 0.0]})
    with pytest.raises(InvalidInputError, match=r"new_points_enu0\['new_a'\] must be a finite ENU point"):  # fmt: skip
        s.add_observations(**rows, new_points_enu0={"new_a": [0.0, 0.0]})

"""FrameSession.add_gcps checks its arguments before anything in the session changes: bad indices
(out of range, negative, repeated, not integers), ENU rows that do not match the indices, sigmas
of the wrong length or not positive and finite, and tie points eliminated at the start are
InvalidInputErrors naming the argument and the value (before: IndexError, pybind TypeError, GTSAM
"key already exists" RuntimeError, or a block left with the tie point a GCP without a prior)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.graphs.observations import PointRole
from blockgraph.solvers.frame_session import block_with_gcps, open_frame_session
from tests.cli.uav_session import adjusted_uav_session


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    _sim, _d, out = adjusted_uav_session(tmp_path_factory.mktemp("uav_inputs"))
    return out


def _of(block, role: PointRole) -> list[int]:
    return [j for j, r in enumerate(block.point_roles) if r is role]


def _case(block, name: str):
    """``(point_index, control_enu, sigma_h_m, sigma_v_m, words the message names)``."""
    c = _of(block, PointRole.CHECK)
    enu = block.control_enu
    n = block.n_points
    return {
        "out_of_range": (
            [c[0], n + 5],
            enu[[c[0], c[1]]],
            0.02,
            0.05,
            ["point_index[1]", str(n + 5), "out of range"],
        ),  # fmt: skip
        "negative": ([-1], enu[[c[0]]], 0.02, 0.05, ["point_index[0]", "-1", "negative"]),
        "duplicate": (
            [c[0], c[1], c[0]],
            enu[[c[0], c[1], c[0]]],
            0.02,
            0.05,
            ["point_index", repr(block.point_names[c[0]]), "twice"],
        ),  # fmt: skip
        "not_integer": ([c[0], 1.5], enu[[c[0], c[1]]], 0.02, 0.05, ["point_index[1]", "1.5"]),
        "bool_index": ([True], enu[[c[0]]], 0.02, 0.05, ["point_index[0]", "True"]),
        "enu_rows": ([c[0], c[1]], enu[[c[0]]], 0.02, 0.05, ["control_enu", "(2, 3)", "(1, 3)"]),
        "enu_flat": (
            [c[0], c[1]],
            enu[[c[0], c[1]]].ravel(),
            0.02,
            0.05,
            ["control_enu", "(2, 3)", "(6,)"],
        ),  # fmt: skip
        "enu_nan": (
            [c[0], c[1]],
            np.vstack([enu[c[0]], [np.nan, 0.0, 0.0]]),
            0.02,
            0.05,
            ["control_enu[1]", repr(block.point_names[c[1]]), "nan"],
        ),  # fmt: skip
        "sigma_len": (
            [c[0], c[1], c[2]],
            enu[[c[0], c[1], c[2]]],
            np.array([0.02, 0.02]),
            0.05,
            ["sigma_h_m", "(3,)", "(2,)"],
        ),  # fmt: skip
        "sigma_zero": ([c[0]], enu[[c[0]]], 0.02, 0.0, ["sigma_v_m", "0.0"]),
        "sigma_negative": (
            [c[0], c[1]],
            enu[[c[0], c[1]]],
            np.array([0.02, -0.1]),
            0.05,
            ["sigma_h_m[1]", "-0.1", repr(block.point_names[c[1]])],
        ),  # fmt: skip
        "sigma_nan": ([c[0]], enu[[c[0]]], np.nan, 0.05, ["sigma_h_m", "nan"]),
        "sigma_inf": (
            [c[0], c[1]],
            enu[[c[0], c[1]]],
            0.02,
            np.array([0.05, np.inf]),
            ["sigma_v_m[1]", "inf"],
        ),  # fmt: skip
        "tie_eliminated": (
            [_of(block, PointRole.TIE)[0]],
            np.zeros((1, 3)),
            0.02,
            0.05,
            ["marginalize_ties", repr(block.point_names[_of(block, PointRole.TIE)[0]])],
        ),  # fmt: skip
    }[name]


CASES = ["out_of_range", "negative", "duplicate", "not_integer", "bool_index", "enu_rows", "enu_flat",
         "enu_nan", "sigma_len", "sigma_zero", "sigma_negative", "sigma_nan", "sigma_inf", "tie_eliminated"]  # fmt: skip


@pytest.mark.parametrize("name", CASES)
def test_add_gcps_refuses_bad_arguments_before_changing_the_session(folder, name) -> None:
    ses, _ctx = open_frame_session(folder)
    block0, slots0 = ses.block, dict(ses._prior_slot)
    pj, enu, sh, sv, words = _case(block0, name)
    with pytest.raises(InvalidInputError) as err:
        ses.add_gcps(pj, enu, sh, sv)
    msg = str(err.value)
    for w in words:
        assert w in msg, msg
    # nothing changed: the block, its GCP priors, the history
    assert ses.block is block0 and ses._prior_slot == slots0 and ses.history == []
    c = _of(block0, PointRole.CHECK)[:2]
    rep = ses.add_gcps(c, block0.control_enu[c], 0.02, 0.05)  # and the session goes on
    assert rep.converged and rep.fallback is None
    assert all(ses.block.point_roles[j] is PointRole.GCP for j in c)


def test_accepted_shapes_and_block_with_gcps(folder) -> None:
    """One point's ENU as ``(3,)``, sigmas per point; ``block_with_gcps`` checks the same."""
    ses, _ctx = open_frame_session(folder)
    b = ses.block
    c = _of(b, PointRole.CHECK)
    rep = ses.add_gcps([np.int64(c[0])], b.control_enu[c[0]], np.array([0.02]), np.array([0.05]))
    assert rep.converged
    with pytest.raises(InvalidInputError, match=r"block_with_gcps: point_index\[0\] = -3"):
        block_with_gcps(b, [-3], np.zeros((1, 3)), 0.02, 0.05)
    grown = block_with_gcps(b, c[1:3], b.control_enu[c[1:3]], 0.02, [0.05, 0.06])
    assert grown.control_sigma_v_m[c[2]] == 0.06 and grown.point_roles[c[1]] is PointRole.GCP


@pytest.mark.parametrize("damage", ["truncated", "garbage", "foreign"])
def test_a_damaged_session_file_is_named(folder, tmp_path, damage) -> None:
    """A truncated, damaged or foreign frame_session.pkl is an InvalidInputError naming the file
    and the remedy (before: pickle's bare UnpicklingError for a truncated file)."""
    import pickle
    import shutil

    work = tmp_path / "w"
    shutil.copytree(folder, work)
    f = work / "frame_session.pkl"
    if damage == "truncated":
        f.write_bytes(f.read_bytes()[:20000])
    elif damage == "garbage":
        f.write_bytes(b"not a pickle at all")
    else:
        f.write_bytes(pickle.dumps({"format": "something-else/1"}))
    with pytest.raises(InvalidInputError, match=r"frame_session\.pkl.*adjust frame"):
        open_frame_session(work)


def test_wrong_block_or_options_types_are_named() -> None:
    """Review 9: FrameSession(simulated UAV block) gave AttributeError 'point_names', and
    FrameSession(block, SolverOptions()) AttributeError 'strategy'."""
    from blockgraph.errors import InvalidInputError
    from blockgraph.solvers.adjust import SolverOptions
    from blockgraph.solvers.frame_session import FrameSession
    from tests.uav.blocks import make_block

    with pytest.raises(InvalidInputError, match="expected a FrameBlock, got dict"):
        FrameSession({"images": []})
    block = make_block(seed=3, n_strips=2, n_per_strip=4, n_points=60).block
    with pytest.raises(
        InvalidInputError, match="expected a FrameAdjustOptions .*got SolverOptions"
    ):
        FrameSession(block, SolverOptions())

"""Sigmas far below any measurement are refused where the observations and priors are built, and a
non-finite point block is an error naming the points (review 10, defect 1).

Before: ``sigma_px`` 1e-300 on one obs row, ``sigma_h_m`` 1e-300 in points.csv, ``--image-sigma``,
``--gcp-sigma-h`` or ``--bias-prior-sigma 1e-300`` passed the "> 0 and finite" checks and ended in
numpy's "Eigenvalues did not converge" traceback (solvers/schur.py invert_point_blocks);
``--image-sigma 1e-6`` said "5 ground point(s) are not determined by their observations and
priors" of GCPs that have priors."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.block_run import check_positive
from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.rpc_reprojection import RpcReprojection
from blockgraph.graphs.observations import (
    MIN_SIGMA_M,
    MIN_SIGMA_PX,
    GroundPoints,
    ImageObservations,
    PointRole,
)
from blockgraph.solvers.adjust import SolverOptions
from blockgraph.solvers.schur import invert_point_blocks
from tests.solvers.synthetic_block import make_block
from tests.solvers.test_point_blocks import _ray_info


def test_an_observation_row_with_a_tiny_sigma_is_named_with_its_line() -> None:
    with pytest.raises(
        InvalidInputError,
        match=r"obs.csv, line 3: observation \('img_b', 'p7'\): sigma_px must be at least 0.0001 px, got 1e-300",
    ):
        ImageObservations(("img_a", "img_b"), ("p7", "p7"), [10.0, 20.0], [5.0, 6.0], [0.5, 1e-300],
                          source="obs.csv", lines=(2, 3))  # fmt: skip
    # the bound itself is accepted, and zero keeps its own message
    ImageObservations(("a",), ("p",), [1.0], [2.0], [MIN_SIGMA_PX])
    with pytest.raises(InvalidInputError, match="sigma_px must be positive and finite"):
        ImageObservations(("a",), ("p",), [1.0], [2.0], [0.0])


@pytest.mark.parametrize("field", ["sigma_xy_m", "sigma_h_m"])
def test_a_point_with_a_tiny_survey_sigma_is_named(field: str) -> None:
    sig = {"sigma_xy_m": np.array([0.5, np.nan]), "sigma_h_m": np.array([1.0, np.nan])}
    sig[field][0] = 1e-300
    with pytest.raises(
        InvalidInputError, match=rf"point 'g1': {field} must be at least 1e-05 m, got 1e-300"
    ):
        GroundPoints(("g1", "t1"), (PointRole.GCP, PointRole.TIE), np.array([13.4, np.nan]),
                     np.array([52.5, np.nan]), np.array([40.0, np.nan]), **sig)  # fmt: skip
    sig[field][0] = MIN_SIGMA_M  # the bound passes; NaN (not given) too
    GroundPoints(("g1", "t1"), (PointRole.GCP, PointRole.TIE), np.array([13.4, np.nan]),
                 np.array([52.5, np.nan]), np.array([40.0, np.nan]), **sig)  # fmt: skip


@pytest.mark.parametrize(
    ("flag", "unit"),
    [("--image-sigma", "0.0001 px"), ("--bias-prior-sigma", "0.0001 px"),
     ("--gcp-sigma-xy", "1e-05 m"), ("--gcp-sigma-h", "1e-05 m"), ("--gps-sigma-v", "1e-05 m")],
)  # fmt: skip
def test_sigma_flags_have_the_bound_of_their_unit(flag: str, unit: str) -> None:
    args = argparse.Namespace(**{flag[2:].replace("-", "_"): 1e-300})
    with pytest.raises(InvalidInputError, match=rf"{flag} must be at least {unit}, got 1e-300"):
        check_positive(args, (flag,))
    check_positive(argparse.Namespace(**{flag[2:].replace("-", "_"): 1e-3}), (flag,))
    # a flag that is no sigma keeps "positive" only
    check_positive(argparse.Namespace(tukey_threshold=1e-300), ("--tukey-threshold",))


@pytest.mark.parametrize(
    ("kind", "flag"),
    [("satellite", "--image-sigma"), ("satellite", "--gcp-sigma-h"),
     ("satellite", "--bias-prior-sigma"), ("frame", "--image-sigma"), ("frame", "--gcp-sigma-h")],
)  # fmt: skip
def test_the_commands_refuse_them_before_reading_any_file(tmp_path: Path, capsys, kind: str, flag: str) -> None:  # fmt: skip
    nope = str(tmp_path / "nope")
    if kind == "satellite":
        args = ["adjust", "satellite", "--rpc", nope, "--points", nope, "--observations", nope]
    else:
        args = ["adjust", "frame", "--colmap", nope]
    assert main([*args, flag, "1e-300", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{flag} must be at least" in err and "Traceback" not in err


def test_solver_options_refuse_a_tiny_bias_prior_sigma() -> None:
    with pytest.raises(InvalidInputError, match="bias_prior_sigma_px must be at least 0.0001 px"):
        SolverOptions(bias_prior_sigma_px=1e-300)
    with pytest.raises(InvalidInputError, match="bias_prior_sigma_px must be positive"):
        SolverOptions(bias_prior_sigma_px=-1.0)


def test_a_problem_built_through_the_factors_is_checked_too() -> None:
    """The factors accept any positive sigma: the problem names the row or GCP."""
    prob = make_block(np.random.default_rng(0), n_points=60, n_gcp=4).problem
    o = prob.observations
    sig = o.sigma_px.copy()
    sig[5] = 1e-300
    obs = RpcReprojection(o.frame, o.images, o.groups, o.image_index, o.point_index, o.uv_px, sig)
    img, pt = o.images[int(o.image_index[5])].name, prob.point_names[int(o.point_index[5])]
    with pytest.raises(InvalidInputError, match=rf"observation \('{img}', '{pt}'\): sigma_px must be at least"):  # fmt: skip
        prob.replace(observations=obs)
    g = prob.gcp
    assert g is not None
    sh = g.sigma_h_m.copy()
    sh[1] = 1e-300
    name = prob.point_names[int(g.point_index[1])]
    with pytest.raises(InvalidInputError, match=rf"GCP '{name}': sigma_h_m must be at least 1e-05 m"):  # fmt: skip
        prob.replace(gcp=GroundPrior(g.point_index, g.points_enu, g.sigma_xy_m, sh))


def test_a_non_finite_point_block_is_named_not_a_numpy_traceback() -> None:
    good = _ray_info([[0.3, 0.0, -1.0], [-0.3, 0.1, -1.0]])
    for bad in (np.full((3, 3), np.inf), good * np.nan):
        h = np.stack([good, bad])
        for check in (True, False):
            with pytest.raises(InvalidInputError, match=r"normal equations of 1 ground point\(s\) are not finite.*: tie_2\. .*1/sigma² overflow"):  # fmt: skip
                invert_point_blocks(h, ["tie_1", "tie_2"], check=check)


def test_a_gcp_weighted_beyond_float64_is_not_called_undetermined() -> None:
    """One ray with an image sigma 1e-6 of its prior's: the prior determines the point along the
    ray, but the eigenvalue ratio (1e-12) is beyond what the solve resolves — said so."""
    ray = _ray_info([[0.2, 0.1, -1.0]], w=1e12)
    h = (ray + np.eye(3))[None]
    with pytest.raises(UnderconstrainedError, match=r"1 ground point\(s\) cannot be solved in float64: .*weighted so far apart.*: gcp_3\. Typically image sigmas") as exc:  # fmt: skip
        invert_point_blocks(h, ["gcp_3"])
    assert "not determined" not in str(exc.value) and exc.value.free == ["gcp_3.E", "gcp_3.N", "gcp_3.U"]  # fmt: skip
    # a ray without a prior still is "not determined", in the same message when both occur
    lone = _ray_info([[0.2, 0.1, -1.0]], w=1e6)
    with pytest.raises(UnderconstrainedError, match=r"1 ground point\(s\) are not determined .*: tie_4; 1 ground point\(s\) cannot be solved in float64"):  # fmt: skip
        invert_point_blocks(np.stack([ray + np.eye(3), lone]), ["gcp_3", "tie_4"])

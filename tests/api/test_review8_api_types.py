"""Review 8: wrong types given to the public Python API are named InvalidInputErrors (argument,
what was given, what is expected), not bare AttributeErrors from deep inside; the satellite
options take their modes as strings too."""

from __future__ import annotations

from pathlib import Path

import pytest

import blockgraph
from blockgraph import (
    BiasModel,
    BiasScope,
    InvalidInputError,
    RobustLoss,
    SatelliteBlock,
    SatelliteOptions,
    UnderconstrainedError,
    adjust_satellite,
    read_observations_csv,
    read_points_csv,
    read_rpc,
    write_satellite_outputs,
)
from blockgraph.sensors.rpc.fit import fit_rpc
from tests.satellite_files import one_scene_block_files


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("sim"))


@pytest.fixture(scope="module")
def parts(sim_dir: Path) -> tuple:
    paths = sorted(sim_dir.glob("*_RPC.TXT"))
    models = [read_rpc(p) for p in paths]
    return paths, models, read_points_csv(sim_dir / "points.csv"), read_observations_csv(sim_dir / "obs.csv")  # fmt: skip


def test_block_arguments_of_the_wrong_type_are_named(sim_dir: Path, parts: tuple) -> None:
    paths, models, points, obs = parts
    with pytest.raises(
        InvalidInputError, match=r"SatelliteBlock\(models=\.\.\.\).*got a dict.*values\(\)"
    ):
        SatelliteBlock({m.name: m for m in models}, points, obs)  # type: ignore[arg-type]
    with pytest.raises(
        InvalidInputError,
        match=r"models\[0\] is PosixPath.*expected an instance of RpcModel.*read_rpc",
    ):
        SatelliteBlock(paths, points, obs)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"models\[0\] is str.*read_rpc"):
        SatelliteBlock([str(p) for p in paths], points, obs)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"SatelliteBlock\(points=\.\.\.\): expected a GroundPoints, got str 'points.csv'.*read_points_csv"):  # fmt: skip
        SatelliteBlock(models, "points.csv", obs)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"observations=\.\.\.\).*read_observations_csv"):
        SatelliteBlock(models, points, str(sim_dir / "obs.csv"))  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"strips=\.\.\.\).*mapping"):
        SatelliteBlock(models, points, obs, "strips.csv")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"surface=\.\.\.\).*read_dem"):
        SatelliteBlock(models, points, obs, None, "dem.tif")  # type: ignore[arg-type]
    block = SatelliteBlock(models, points, obs)  # a list is fine, kept as a tuple
    assert isinstance(block.models, tuple)


def test_options_take_their_modes_as_strings() -> None:
    o = SatelliteOptions(bias="Shift-Drift", scope="virtual-strip", robust="HUBER")  # type: ignore[arg-type]
    assert o.bias is BiasModel.SHIFT_DRIFT and o.scope is BiasScope.VIRTUAL_STRIP
    assert o.robust is RobustLoss.HUBER and o.as_dict()["robust"] == "huber"
    assert SatelliteOptions(bias="affine") == SatelliteOptions(bias=BiasModel.AFFINE)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"bias": "afine"}, r"SatelliteOptions\(bias='afine'\).*'shift', 'shift-drift', 'affine', 'poly2'.*did you mean 'affine'"),
        ({"scope": "strip"}, r"SatelliteOptions\(scope='strip'\).*'scene', 'virtual-strip'"),
        ({"robust": "cauchy"}, r"SatelliteOptions\(robust='cauchy'\).*'huber', 'tukey'"),
        ({"robust": 3}, r"SatelliteOptions\(robust=\.\.\.\): expected a RobustLoss or one of the strings .*got int 3"),
        ({"gcp_ids": "gcp_0001"}, r"SatelliteOptions\(gcp_ids='gcp_0001'\): expected a sequence of point ids, got one string"),
        ({"gcp_ids": [1, 2]}, r"gcp_ids=\.\.\.\): point ids are strings, got int 1"),
        ({"tukey_threshold": "4"}, r"tukey_threshold=\.\.\.\): expected a number, got str '4'"),
        ({"max_iterations": 2.5}, r"max_iterations=\.\.\.\): expected an int, got float"),
        ({"bias_prior_sigma_px": -1.0}, r"bias_prior_sigma_px must be positive or None"),
    ],
)  # fmt: skip
def test_bad_options_are_refused_at_construction(kwargs: dict, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        SatelliteOptions(**kwargs)


def test_gcp_ids_are_kept_as_a_tuple() -> None:
    assert SatelliteOptions(gcp_ids=["a", "b"]).gcp_ids == ("a", "b")  # type: ignore[arg-type]


def test_entry_points_check_their_argument_types(parts: tuple, tmp_path: Path) -> None:
    _, models, points, obs = parts
    block = SatelliteBlock(models, points, obs)
    with pytest.raises(
        InvalidInputError,
        match=r"adjust_satellite\(options=\.\.\.\).*got dict.*SatelliteOptions\(\*\*",
    ):
        adjust_satellite(block, {"bias": "shift"})  # type: ignore[arg-type]
    with pytest.raises(
        InvalidInputError,
        match=r"adjust_satellite\(block=\.\.\.\): expected a blockgraph\.SatelliteBlock",
    ):
        adjust_satellite(models)  # type: ignore[arg-type]
    with pytest.raises(
        InvalidInputError,
        match=r"write_satellite_outputs\(adj=\.\.\.\).*got SatelliteBlock: adjust it first",
    ):
        write_satellite_outputs(block, tmp_path / "out")  # type: ignore[arg-type]
    assert not (tmp_path / "out").exists()
    with pytest.raises(
        InvalidInputError, match=r"fit_rpc\(model=\.\.\.\): expected a SensorModel.*got str 'x'"
    ):
        fit_rpc("x")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"fit_rpc\(extent=\.\.\.\)"):
        blockgraph.fit_rpc(models[0], extent=(0, 1))  # type: ignore[arg-type]


def test_the_under_constrained_advice_names_the_satellite_options(parts: tuple) -> None:
    _, models, points, obs = parts
    block = SatelliteBlock(models, points, obs)
    with pytest.raises(UnderconstrainedError) as exc:
        adjust_satellite(block, SatelliteOptions(gcp_ids=()), write_back_rpcs=False)
    assert "SatelliteOptions.bias_prior_sigma_px" in str(exc.value)
    assert "SolverOptions" not in str(exc.value)


def test_a_simulated_block_is_adjusted_through_what_it_delivers() -> None:
    """Found in review: ``adjust_satellite(simulate_zy3_block())`` said "expected a SatelliteBlock
    ..., got SatelliteBlock" (the simulation's class of the same name); the message names
    ``sim.delivered()``, which gives the block to adjust — its biases are recovered."""
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block

    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=12, n_check=10, n_tie=200)
    )
    sim = simulate_zy3_block(spec, seed=3)
    with pytest.raises(InvalidInputError, match=r"simulated block.*sim\.delivered\(\)"):
        adjust_satellite(sim)  # type: ignore[arg-type]
    block = sim.delivered()
    assert isinstance(block, SatelliteBlock)
    adj = adjust_satellite(block)
    # the delivered observations carry the truth's bias: the adjustment brings checks to noise
    assert adj.checkpoints.rmse_px < 0.5 * adj.initial_checkpoints.rmse_px


def test_a_delivered_simulated_block_keeps_its_strips() -> None:
    """Review 10: ``sim.delivered()`` dropped the strips table, and a virtual-strip adjustment
    then died on a bare AssertionError; the strips travel, and a block without them is refused
    by name."""
    from blockgraph.analysis.satellite import SatelliteOptions
    from blockgraph.graphs.satellite_block import BiasScope
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block

    spec = Zy3BlockSpec(
        scenes_per_pass=(3,), observations=ObservationSpec(n_gcp=12, n_check=10, n_tie=300)
    )
    sim = simulate_zy3_block(spec, seed=3)
    block = sim.delivered()
    assert block.strips == sim.strips
    adj = adjust_satellite(block, SatelliteOptions(scope=BiasScope.VIRTUAL_STRIP))
    assert len(adj.result.bias) == len(set(sim.strips.values()))
    bare = SatelliteBlock(block.models, block.points, block.observations)
    with pytest.raises(InvalidInputError, match="virtual strips need a strips table"):
        adjust_satellite(bare, SatelliteOptions(scope=BiasScope.VIRTUAL_STRIP))

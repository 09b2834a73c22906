"""An observation outside its image is refused by `adjust satellite` before the solve, naming its
file and line, the image's size by its RPC and, when exchanging col and row would put it inside,
the column order (review 9, defect 4): col/row swapped in obs.csv (col 20421 in an image 18609 px
wide) was solved and blamed on "a table noisier than --image-sigma" (median normalised residual
2.75e3), or ended in "only 0 fit grid points could be localised"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.adjust_satellite import check_observations_in_images
from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from blockgraph.graphs.observations import ImageObservations
from blockgraph.io import read_rpc
from tests.satellite_files import one_scene_block_files

IMAGE = "zy3_p0_fwd_s00"  # 16384 x 7200 px


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("one"))


def _argv(d: Path, obs: Path, out: Path) -> list[str]:
    return ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(d / "points.csv"),
            "--observations", str(obs), "--out", str(out), "--quiet", "--no-plots"]  # fmt: skip


def test_swapped_columns_are_named_with_file_and_line(scene: Path, tmp_path: Path, capsys) -> None:
    rows = (scene / "obs.csv").read_text().splitlines()
    swapped = [rows[0]]
    for r in rows[1:]:
        f = r.split(",")
        if f[0] == IMAGE:
            f[2], f[3] = f[3], f[2]
        swapped.append(",".join(f))
    obs = tmp_path / "obs.csv"
    obs.write_text("\n".join(swapped) + "\n")
    assert main(_argv(scene, obs, tmp_path / "o")) == 2
    err = capsys.readouterr().err
    first = next(q for q, r in enumerate(swapped) if r.startswith(IMAGE) and float(r.split(",")[3]) > 7200)  # fmt: skip
    assert f"{obs}, line {first + 1}: observation ('{IMAGE}', " in err, err
    # the range the check applies, stated as such (a W = 2·scale size was one pixel short for RPCs
    # whose box spans the pixel centres 0..W-1, e.g. Pléiades col_scale 19999.5 for 40000 px)
    assert f"lies outside image '{IMAGE}' (by its RPC: col in [-0.5, 16383.5], row in [-0.5, 7199.5]" in err  # fmt: skip
    assert "with col and row exchanged" in err and "are the two columns swapped?" in err
    assert "noisier" not in err and not (tmp_path / "o").exists()


def test_a_mistyped_coordinate_gets_the_general_hint(scene: Path, tmp_path: Path, capsys) -> None:
    rows = (scene / "obs.csv").read_text().splitlines()
    q = next(q for q, r in enumerate(rows) if r.startswith(IMAGE))
    f = rows[q].split(",")
    f[3] = "72000.5"  # row: a digit too many
    rows[q] = ",".join(f)
    obs = tmp_path / "obs.csv"
    obs.write_text("\n".join(rows) + "\n")
    assert main(_argv(scene, obs, tmp_path / "o")) == 2
    err = capsys.readouterr().err
    assert f"{obs}, line {q + 1}: " in err and "row 72000.500 lies outside image" in err, err
    assert "1 of the image's" in err and "check the col and row columns" in err and "exchanged" not in err  # fmt: skip


def test_the_image_is_pixel_centred_with_a_pixel_of_tolerance(scene: Path) -> None:
    m = read_rpc(scene / f"{IMAGE}_RPC.TXT")

    def obs(col: float, row: float) -> ImageObservations:
        return ImageObservations((IMAGE, IMAGE), ("a", "b"), np.array([100.0, col]), np.array([100.0, row]), np.ones(2))  # fmt: skip

    for c, r in ((-1.4, -1.4), (16384.4, 7200.4), (0.0, 7199.5)):
        check_observations_in_images([m], obs(c, r))  # within [-0.5, n - 0.5] +- 1 px
    for c, r in ((-1.6, 10.0), (16384.6, 10.0), (10.0, 7200.6)):
        with pytest.raises(InvalidInputError, match="lies outside image"):
            check_observations_in_images([m], obs(c, r))

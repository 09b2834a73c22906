"""Review 10: a little-endian SRTM tile read "fine" as heights of -32717..+32570 m. Heights other
than the void value outside [-12 km, +9 km] are refused, naming the file and, when the bytes
swapped would be plausible, the byte order (SRTM .hgt is big-endian)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io import read_dem
from blockgraph.io.dem import SRTM_H_MAX_M, SRTM_H_MIN_M, read_srtm_hgt
from blockgraph.io.tables import H_MIN_M


def _tile(n: int = 1201, seed: int = 0) -> np.ndarray:
    """A plausible tile (heights 0..2,700 m, a few voids), big-endian as SRTM."""
    rng = np.random.default_rng(seed)
    grid = rng.integers(0, 2700, size=(n, n)).astype(">i2")
    grid[3, 4] = grid[100, 7] = -32768
    return grid


def test_a_little_endian_tile_is_refused_naming_the_byte_order(tmp_path: Path) -> None:
    p = tmp_path / "N44E005.hgt"
    _tile().astype("<i2").tofile(p)
    for read in (read_srtm_hgt, read_dem):
        with pytest.raises(FileFormatError, match="byte order is probably wrong: SRTM .hgt is big-endian") as info:  # fmt: skip
            read(p, geoid_offset_m=49.5)
        assert info.value.path == p and info.value.field == "heights"
        assert "N44E005.hgt" in str(info.value) and "outside [-12000, +9000] m" in str(info.value)


def test_one_implausible_height_is_named(tmp_path: Path) -> None:
    grid = _tile()
    grid[10, 20] = 12_000  # neither order makes every height plausible
    p = tmp_path / "S01W002.hgt"
    grid.tofile(p)
    with pytest.raises(FileFormatError, match=r"1 of its 1,442,399 heights .*the first 12000 m at row 10, column 20") as info:  # fmt: skip
        read_srtm_hgt(p, geoid_offset_m=10.0)
    assert "or it is not an SRTM tile" in str(info.value)


def test_the_bounds_and_voids_read(tmp_path: Path) -> None:
    assert SRTM_H_MIN_M == H_MIN_M and SRTM_H_MAX_M == 9000.0  # as the surface points' bound
    grid = _tile()
    grid[0, 0], grid[-1, -1] = -12_000, 9_000  # the bounds themselves: read
    p = tmp_path / "N10E020.hgt"
    grid.tofile(p)
    dem = read_srtm_hgt(p, geoid_offset_m=0.0)
    assert dem.heights_m[0, 0] == -12_000 and dem.heights_m[-1, -1] == 9_000
    assert np.isnan(dem.heights_m[3, 4]) and np.isnan(dem.heights_m).sum() == 2


def test_the_real_ventoux_tile_byte_swapped(shared_data: Path, tmp_path: Path) -> None:
    real = shared_data / "pleiades_shareloc/ventoux/N44E005.hgt"
    assert np.nanmax(read_srtm_hgt(real, geoid_offset_m=49.5).heights_m) < 2_900
    p = tmp_path / "N44E005.hgt"
    np.fromfile(real, dtype=">i2").astype("<i2").tofile(p)
    with pytest.raises(FileFormatError, match="byte order is probably wrong") as info:
        read_srtm_hgt(p, geoid_offset_m=49.5)
    assert info.value.path == p

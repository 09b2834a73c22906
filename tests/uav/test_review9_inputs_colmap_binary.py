"""A COLMAP folder holding the binary model only says that the binary format is not read and how
to convert it (review 9: "COLMAP text model is missing cameras.txt" and no more)."""

from __future__ import annotations

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.colmap import read_colmap_text


def test_binary_model_names_the_model_converter(tmp_path):
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        (tmp_path / f).write_bytes(b"\x00")
    with pytest.raises(FileFormatError) as exc:
        read_colmap_text(tmp_path)
    assert str(exc.value) == (
        f"{tmp_path / 'cameras.txt'}: COLMAP text model is missing cameras.txt (cameras.bin is there: a "
        "binary model, which blockgraph does not read; convert it with `colmap model_converter "
        f"--input_path {tmp_path} --output_path {tmp_path} --output_type TXT`)"
    )


def test_a_missing_text_file_without_binary_says_only_that(tmp_path):
    (tmp_path / "cameras.txt").write_text("")
    with pytest.raises(FileFormatError, match=r"COLMAP text model is missing images\.txt$"):
        read_colmap_text(tmp_path)

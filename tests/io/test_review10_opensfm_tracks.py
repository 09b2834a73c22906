"""Review 10: an OpenSfM tracks file without rows is refused naming the file (before: "3 images
have no usable observation", the file not named)."""

from __future__ import annotations

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.opensfm import read_opensfm_tracks

SIZES = {"a.jpg": (400, 300)}


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [("", None, "it is empty"), ("\n \n", None, "it is empty"),
     ("OPENSFM_TRACKS_VERSION_v2\n", 1, "only its version line")],
)  # fmt: skip
def test_a_tracks_file_without_rows_is_refused(tmp_path, text, line, words):
    p = tmp_path / "tracks.csv"
    p.write_text(text)
    with pytest.raises(FileFormatError) as err:
        read_opensfm_tracks(p, SIZES)
    assert err.value.path == p and err.value.line == line
    assert f"no tracks: the file holds no rows ({words};" in str(err.value)


def test_one_row_is_read(tmp_path):
    p = tmp_path / "tracks.csv"
    p.write_text("OPENSFM_TRACKS_VERSION_v2\na.jpg\t1\t1\t0.1\t0.1\t0.01\t1\t2\t3\t-1\t-1\n")
    assert read_opensfm_tracks(p, SIZES)[0] == ("a.jpg",)

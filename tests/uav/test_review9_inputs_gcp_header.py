"""A gcp_list whose first line is not its CRS: a data row is named once, with what the first line
must be, and PROJ's internals are left out (review 9: the row three times, ending in "(Internal
Proj Error: proj_create: unrecognized format / unknown name)")."""

from __future__ import annotations

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.odm_gcp import read_odm_gcp_list

ROW = "235269.88 3811198.11 0.0 3609.37 2293.79 IMG_0037.jpg gcp02"


def test_a_list_without_its_crs_line_says_what_the_first_line_must_be(tmp_path):
    p = tmp_path / "g.txt"
    p.write_text(f"# survey\n{ROW}\n{ROW.replace('IMG_0037', 'IMG_0121')}\n")
    with pytest.raises(FileFormatError) as exc:
        read_odm_gcp_list(p)
    text = str(exc.value)
    assert text.startswith(f"{p}, line 2, field 'projection': the first line must be the CRS (e.g. 'EPSG:32611' or a PROJ string")  # fmt: skip
    assert text.count("3811198.11") == 1 and text.endswith(f"this one is a data row: {ROW!r}")
    assert "Proj" not in text and "proj_create" not in text


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("EPSG:99999", "EPSG:99999 is not in PROJ's database"),
        ("my projection", "neither an EPSG code, a PROJ string nor WKT"),
        ("+proj=nonsense", "Unknown projection"),
        ("UTM 11", "an ambiguous name (NAD83(CSRS) / UTM zone 11N"),
    ],
)
def test_an_unknown_crs_line_gives_proj_reason_without_its_internals(tmp_path, line, reason):
    p = tmp_path / "g.txt"
    p.write_text(f"{line}\n{ROW}\n")
    with pytest.raises(FileFormatError) as exc:
        read_odm_gcp_list(p)
    text = str(exc.value)
    assert text.startswith(f"{p}, line 1, field 'projection': unrecognised projection {line!r}: {reason}")  # fmt: skip
    assert (
        "Internal Proj Error" not in text and "proj_create" not in text and "'EPSG:32611'" in text
    )

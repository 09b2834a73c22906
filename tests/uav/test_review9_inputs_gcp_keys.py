"""The lines of one point in a gcp_list that give it other sigmas or roles are refused, naming
both lines, as other coordinates are (review 9: gext_sig.txt, gext_mixed.txt — the last line
given silently won, or role=check on one of a point's three lines made it a check point)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.graphs.observations import PointRole
from blockgraph.io.odm_gcp import read_odm_gcp_list

A = "235269.88 3811198.11 0.0 3609.4 2293.8 IMG_0037.jpg gcp02"
B = "235269.88 3811198.11 0.0 589.7 1026.5 IMG_0121.jpg gcp02"
C = "235269.88 3811198.11 0.0 4152.3 564.9 IMG_0043.jpg gcp02"


def _read(tmp_path, *rows: str):
    p = tmp_path / "g.txt"
    p.write_text("EPSG:32611\n" + "\n".join(rows) + "\n")
    return p, read_odm_gcp_list


@pytest.mark.parametrize(
    ("rows", "where", "text"),
    [
        ((f"{A} sigma_h_m=0.01 sigma_v_m=0.02", f"{B} sigma_h_m=3 sigma_v_m=0.02"), "line 3, field 'sigma_h_m'",
         "point 'gcp02' has sigma_h_m=3 here but sigma_h_m=0.01 on line 2: a point has one sigma_h_m"),
        ((f"{A} sigma_v_m=0.02", B, f"{C} sigma_v_m=50"), "line 4, field 'sigma_v_m'",
         "point 'gcp02' has sigma_v_m=50 here but sigma_v_m=0.02 on line 2"),
        ((f"{A} role=check", f"{B} role=gcp"), "line 3, field 'role'",
         "point 'gcp02' has role=gcp here but role=check on line 2: a point has one role"),
        ((f"{A} role=check", f"{B} sigma_h_m=3", f"{C} role=check"), "line 3, field 'role'",
         "point 'gcp02' has no role= (role gcp, the default) here but role=check on line 2: a point has one "
         "role: give role=check on every line that marks it, or on none"),
        ((A, f"{B} role=check"), "line 3, field 'role'",
         "point 'gcp02' has role=check here but no role= (role gcp, the default) on line 2"),
    ],
)  # fmt: skip
def test_other_sigmas_or_roles_on_a_points_lines_are_refused_naming_both(tmp_path, rows, where, text):  # fmt: skip
    p, read = _read(tmp_path, *rows)
    with pytest.raises(FileFormatError) as exc:
        read(p)
    assert str(exc.value).startswith(f"{p}, {where}: {text}")


def test_the_same_keys_or_keys_on_one_line_only_are_read(tmp_path):
    p, read = _read(tmp_path, f"{A} sigma_h_m=3 role=check", f"{B} role=check sigma_h_m=3.0", f"{C} role=check sigma_v_m=50")  # fmt: skip
    g = read(p)
    assert g.roles == (PointRole.CHECK,) and g.sigma_h_m[0] == 3.0 and g.sigma_v_m[0] == 50.0
    p, read = _read(tmp_path, f"{A} role=gcp", B)  # no role= is role=gcp
    g = read(p)
    assert g.roles == (PointRole.GCP,) and np.isnan(g.sigma_h_m[0])

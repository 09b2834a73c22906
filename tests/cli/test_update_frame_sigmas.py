"""``blockgraph update`` on a UAV session: new observations without a sigma get the session's
``adjust frame --image-sigma`` (not 1 px), an explicit ``--image-sigma`` overrides it, and the
rewritten report keeps ``options.image_sigma_px``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.solvers.frame_session import load_frame_session_state
from tests.cli.uav_session import adjusted_uav_session


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("uav_sigma")
    sim, d, out = adjusted_uav_session(tmp, "--image-sigma", "2.5")
    # a new GCP (the last check point under a new id) and its marks, without sigma_px
    chk = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"][-1]  # fmt: skip
    j = list(sim.points.ids).index(chk)
    lon, lat, h = (float(v[j]) for v in (sim.points.surveyed_lon_deg, sim.points.surveyed_lat_deg, sim.points.surveyed_h_m))  # fmt: skip
    (tmp / "new.csv").write_text(
        f"id,role,lon_deg,lat_deg,h_m\nbrand_new,gcp,{lon!r},{lat!r},{h!r}\n"
    )
    lines = ["image,point,col,row"] + [
        f"{t[5]},brand_new,{t[3]},{t[4]}"
        for t in (ln.split() for ln in (d / "check_list.txt").read_text().splitlines()[1:])
        if t[6] == chk
    ]
    assert len(lines) >= 3
    (tmp / "new_obs.csv").write_text("\n".join(lines) + "\n")
    return out, tmp


def _new_sigmas(out: Path) -> np.ndarray:
    saved, _ctx = load_frame_session_state(out)
    b = saved.block
    j = list(b.point_names).index("brand_new")
    return np.asarray(b.obs_sigma_px)[np.asarray(b.obs_point) == j]


@pytest.mark.parametrize("given", [None, "0.7"])
def test_frame_update_uses_the_session_image_sigma(adjusted, tmp_path, given) -> None:
    out, tmp = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    assert json.loads((work / "report.json").read_text())["options"]["image_sigma_px"] == 2.5
    argv = ["update", str(work), "--points", str(tmp / "new.csv"), "--observations", str(tmp / "new_obs.csv"), "--no-plots"]  # fmt: skip
    if given is not None:
        argv += ["--image-sigma", given]
    assert main(argv) == 0
    sig = _new_sigmas(work)
    assert sig.size >= 2 and np.all(sig == (2.5 if given is None else float(given)))
    assert json.loads((work / "report.json").read_text())["options"]["image_sigma_px"] == 2.5


@pytest.mark.parametrize(
    ("flags", "want"),
    [(("--gcp-sigma-h", "0.011", "--gcp-sigma-v", "0.033"), (0.011, 0.033)),
     (("--gcp-sigma-xy", "0.012"), (0.012, None))],
)  # fmt: skip
def test_frame_update_reads_the_gcp_sigma_flags_as_adjust_frame(adjusted, tmp_path, flags, want) -> None:  # fmt: skip
    """A UAV session takes `adjust frame`'s flags: --gcp-sigma-h horizontal, --gcp-sigma-v vertical
    (before: --gcp-sigma-h was the height sigma, the value landed on the other axis)."""
    out, tmp = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    before = json.loads((work / "report.json").read_text())["options"]
    argv = ["update", str(work), "--points", str(tmp / "new.csv"), "--observations", str(tmp / "new_obs.csv"), "--no-plots", *flags]  # fmt: skip
    assert main(argv) == 0
    b = load_frame_session_state(work)[0].block
    j = list(b.point_names).index("brand_new")
    v = want[1] if want[1] is not None else before.get("gcp_sigma_v_m", 0.05)
    assert (b.control_sigma_h_m[j], b.control_sigma_v_m[j]) == pytest.approx((want[0], v))


def test_update_refuses_sigma_flags_of_the_other_kind_of_session(
    adjusted, tmp_path, capsys
) -> None:
    out, tmp = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    argv = ["update", str(work), "--points", str(tmp / "new.csv"), "--observations", str(tmp / "new_obs.csv"), "--no-plots"]  # fmt: skip
    assert main([*argv, "--gcp-sigma-xy", "0.01", "--gcp-sigma-h", "0.02"]) == 2
    assert "give one of them, and the vertical sigma as --gcp-sigma-v" in capsys.readouterr().err


def test_gcp_sigma_flags_follow_the_command_that_made_the_session(capsys) -> None:
    from blockgraph.cli.update import _gcp_sigma_flags
    from blockgraph.errors import InvalidInputError

    sat = _gcp_sigma_flags(
        {"gcp_sigma_xy": 1.0, "gcp_sigma_h": 2.0, "gcp_sigma_v": None}, frame=False
    )
    assert sat == {"gcp_sigma_xy": 1.0, "gcp_sigma_h": 2.0}  # adjust satellite: xy, height
    uav = _gcp_sigma_flags(
        {"gcp_sigma_xy": None, "gcp_sigma_h": 0.02, "gcp_sigma_v": 0.05}, frame=True
    )
    assert uav == {"gcp_sigma_xy": 0.02, "gcp_sigma_h": 0.05}  # adjust frame: h = horizontal, v
    assert "note:" not in capsys.readouterr().err
    _gcp_sigma_flags({"gcp_sigma_xy": None, "gcp_sigma_h": 0.02, "gcp_sigma_v": None}, frame=True)
    assert (
        "reads --gcp-sigma-h as the horizontal GCP sigma" in capsys.readouterr().err
    )  # (was height)
    with pytest.raises(InvalidInputError, match="--gcp-sigma-v is for UAV sessions"):
        _gcp_sigma_flags(
            {"gcp_sigma_xy": None, "gcp_sigma_h": None, "gcp_sigma_v": 1.0}, frame=False
        )

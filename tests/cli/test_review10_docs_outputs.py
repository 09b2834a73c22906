"""Review 10: the README says what each ``adjust`` writes; a frame (UAV) run writes no posterior
sigmas (before: "every adjust writes ... parameters with sigmas")."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tests.cli.uav_session import adjusted_uav_session

README = Path(__file__).resolve().parents[2] / "README.md"


def _readme_bullet(command: str) -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index(f"- `{command}`")
    end = text.find("\n- ", start + 3)
    end2 = text.find("\n\n", start)
    return " ".join(text[start : min(e for e in (end, end2) if e > 0)].split())


def _sigma_keys(node: Any, path: str = "") -> list[str]:
    out: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            p = f"{path}.{k}" if path else str(k)
            if "sigma" in str(k):
                out.append(p)
            out += _sigma_keys(v, p)
    elif isinstance(node, list):
        for v in node:
            out += _sigma_keys(v, f"{path}[]")
    return out


def test_readme_no_longer_promises_sigmas_from_every_adjust() -> None:
    text = " ".join(README.read_text(encoding="utf-8").split())
    assert "parameters with sigmas" not in text
    assert "A frame run writes **no posterior sigmas**" in text


def test_a_frame_run_writes_the_readme_s_files_and_no_posterior_sigma(tmp_path: Path) -> None:
    _, _, out = adjusted_uav_session(tmp_path)
    bullet = _readme_bullet("adjust frame")
    written = {p.name for p in out.iterdir()}
    assert "points.csv" not in written and "no `points.csv`" in bullet
    for name in written:
        assert f"`{name}" in bullet, name  # (colmap/ as `colmap/`)
    header = (out / "cameras.csv").read_text(encoding="utf-8").splitlines()[0]
    assert header == "image,x,y,z,omega_deg,phi_deg,kappa_deg" and f"`{header}`" in bullet
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    # the only sigmas in a frame report are the input priors (options, images.*.gps_sigma_m)
    keys = _sigma_keys(report)
    assert keys and all(k.startswith("options.") or k.endswith(".gps_sigma_m") for k in keys), keys
    cams = json.loads((out / "cameras.geojson").read_text(encoding="utf-8"))
    assert not _sigma_keys(cams)


def test_readme_lists_the_satellite_outputs_with_their_sigmas() -> None:
    bullet = _readme_bullet("adjust satellite")
    for what in ("`report.json`", "`images.*.sigmas_px`", "`residuals.csv`", "`points.csv`",
                 "`sigma_x_m,sigma_y_m,sigma_h_m`", "`points.geojson`", "`rpc/<image>_RPC.TXT`",
                 "`residuals.png`", "`residuals_hist.png`", "`session.pkl`"):  # fmt: skip
        assert what in bullet, what

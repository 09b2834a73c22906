"""`blockgraph adjust frame` says when the robust loss rejected every GCP (the solution then rests
on the GPS alone) — before: exit 0 and no word, on the real Berlin block with a GCP 92 m off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from blockgraph.cli.adjust_frame import rejected_gcps
from blockgraph.cli.main import main


def _report(flagged: list[str]) -> dict[str, Any]:
    cps = [{"point": "g1", "role": "gcp", "dE_m": 3.0, "dN_m": 4.0}, {"point": "g2", "role": "gcp", "dE_m": None, "dN_m": None},
           {"point": "c1", "role": "check", "dE_m": 90.0, "dN_m": 0.0}]  # fmt: skip
    return {
        "control_points": cps,
        "outliers": [{"point": p, "kind": "gcp", "image": None} for p in flagged],
    }


def test_every_gcp_rejected_is_named_with_the_worst_residual() -> None:
    msg = rejected_gcps(_report(["g1", "g2"]))
    assert (
        msg is not None
        and "rejected every GCP (2: g1, g2)" in msg
        and "g1 is 5 m from its survey" in msg
    )
    assert rejected_gcps(_report(["g1"])) is None  # one GCP kept: no warning
    assert rejected_gcps({"control_points": [], "outliers": []}) is None  # no GCPs at all


def test_real_berlin_block_with_both_gcps_rejected_is_warned_about(shared_data: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    b = shared_data / "opensfm_berlin"
    argv = ["adjust", "frame", "--opensfm", str(b / "reconstruction_example.json"), "--tracks", str(b / "tracks_example.csv"),
            "--gps", "opensfm", "--gcps", str(b / "ground_control_points.json"), "--gps-sigma-v", "30", "--no-plots",
            "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert (
        "warning: the robust loss rejected every GCP (2: 0, 3)" in err
        and "rests on the GPS alone" in err
    )
    assert "stopped at its iteration limit" in err  # measured: 300 iterations, max_iterations


def test_bad_option_values_are_named_before_any_matching(tmp_path: Path, capsys) -> None:
    """Before: --gps-sigma-h 0 failed after the SIFT matching as "FrameBlock.gps_enu: image '01.jpg'
    has partial GPS", a missing --images folder as "0 photos in /nope have a GPS position"."""
    import time

    photos = tmp_path / "photos"
    photos.mkdir()
    base = ["adjust", "frame", "--images", str(photos), "--gps", "exif", "--no-plots", "--out", str(tmp_path / "o")]  # fmt: skip
    cases = [
        (["--gps-sigma-h", "0"], "--gps-sigma-h must be a positive number, got 0.0"),
        (["--image-sigma", "-1"], "--image-sigma must be a positive number, got -1.0"),
        (["--gcp-sigma-v", "nan"], "--gcp-sigma-v must be a positive number"),
        (["--max-iterations", "0"], "--max-iterations must be at least 1, got 0"),
        (["--outlier-probability", "1.5"], "--outlier-probability must be in (0, 1), got 1.5"),
    ]
    for extra, msg in cases:
        t0 = time.perf_counter()
        assert main([*base, *extra]) == 2
        assert msg in capsys.readouterr().err and time.perf_counter() - t0 < 5.0
    nope = ["adjust", "frame", "--images", str(tmp_path / "nope"), "--gps", "exif", "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(nope) == 2
    assert f"--images {tmp_path / 'nope'} does not exist" in capsys.readouterr().err


def test_exif_altitude_read_as_ellipsoidal_height_is_warned_about(tmp_path: Path, capsys) -> None:
    photos = tmp_path / "photos"
    photos.mkdir()
    main(
        ["adjust", "frame", "--images", str(photos), "--gps", "exif", "--out", str(tmp_path / "o")]
    )
    assert "reads the EXIF GPSAltitude as an ellipsoidal height" in capsys.readouterr().err
    main(["adjust", "frame", "--images", str(photos), "--gps", "exif", "--gps-crs", "EPSG:4326+5773",
          "--geoid-undulation", "40", "--out", str(tmp_path / "o")])  # fmt: skip
    assert "GPSAltitude" not in capsys.readouterr().err

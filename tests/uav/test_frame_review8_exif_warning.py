"""The EXIF-altitude warning of `adjust frame --images` only when EXIF GPS is used (review 8,
defect 3). Before: printed whenever --gps was not given, also for photos without any GPS (the
real COPR kite block adjusted on its GCPs alone: "warning: --gps exif with --gps-crs EPSG:4979
reads the EXIF GPSAltitude ..." though no --gps was given and no photo has a position). The SIFT
initialiser is replaced by a simulated model, as in test_cli_images_inputs."""

from __future__ import annotations

import json

from tests.uav.test_cli_images_inputs import _folder, _run, truth  # noqa: F401 (truth: a fixture)


def _exif_gps_photo(path, lon_deg: float, lat_deg: float, alt_m: float) -> None:
    from PIL import Image

    def dms(v: float) -> tuple[float, float, float]:
        d, m = int(v), int((v - int(v)) * 60)
        return float(d), float(m), (v - d - m / 60.0) * 3600.0

    exif = Image.Exif()
    exif[0x8825] = {1: "N", 2: dms(lat_deg), 3: "E", 4: dms(lon_deg), 5: b"\x00", 6: alt_m}
    Image.new("L", (8, 8)).save(path, exif=exif)


def test_no_exif_altitude_warning_for_photos_without_gps(tmp_path, truth, monkeypatch, capsys):  # noqa: F811
    _folder(tmp_path, truth, monkeypatch)  # photos without EXIF GPS
    assert _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt")) == 0  # GCP-only datum
    err = capsys.readouterr().err
    assert "GPSAltitude" not in err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert not [w for w in rep["warnings"] if "GPSAltitude" in w]


def test_exif_altitude_warning_when_the_photos_have_gps(tmp_path, truth, monkeypatch, capsys):  # noqa: F811
    _folder(tmp_path, truth, monkeypatch)
    b = truth.block
    lon, lat, h = b.frame.geodetic_from_enu(b.gps_enu)
    for q, nm in enumerate(b.image_names):
        _exif_gps_photo(tmp_path / "images" / nm, float(lon[q]), float(lat[q]), float(h[q]))
    assert _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt")) == 0
    err = capsys.readouterr().err
    n = b.n_images
    assert f"warning: the EXIF GPS of the {n} photos that have one (read as no --gps was given) with --gps-crs EPSG:4979 reads the EXIF GPSAltitude" in err  # fmt: skip
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [w for w in rep["warnings"] if "GPSAltitude" in w]
    # with the EGM96 CRS the heights are taken as orthometric: no warning
    assert _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt"), "--gps-crs", "EPSG:4326+5773",
                "--geoid-undulation", "47") == 0  # fmt: skip
    assert "GPSAltitude" not in capsys.readouterr().err

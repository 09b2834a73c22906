"""GPS rows of photos the model does not hold: a photo that did not register is said to be not in
the model, without a "did you mean" its neighbour (review 9, real Lund: "'25.jpg' (did you mean
'24.jpg'?)" for photos 25-29 that exist but did not register); a real near miss keeps its hint."""

from __future__ import annotations

import logging
from pathlib import Path

from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files


def test_gps_rows_of_unregistered_photos_get_no_neighbour_as_did_you_mean(tmp_path: Path, caplog) -> None:  # fmt: skip
    _, d = uav_block_files(tmp_path / "in")
    lines = (d / "gps.csv").read_text().splitlines()
    last = lines[-1].split(",", 1)[1]
    extra = [f"IMG_00{n}.JPG,{last}" for n in (48, 49)] + [f"img_0003.jpg,{last}"]
    gps = tmp_path / "gps.csv"
    gps.write_text("\n".join(lines + extra) + "\n")
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(gps), "--no-plots",
            "--out", str(tmp_path / "out")]  # fmt: skip
    with caplog.at_level(logging.WARNING):
        assert main(argv) == 0
    text = next(r.getMessage() for r in caplog.records if "GPS rows" in r.getMessage())
    assert text.startswith("3 of 51 GPS rows name photos that are not in the model (left out: photos that did not register")  # fmt: skip
    assert "'IMG_0048.JPG', 'IMG_0049.JPG'," in text and "IMG_0047" not in text
    assert "'img_0003.jpg' (did you mean 'IMG_0003.JPG'?)" in text

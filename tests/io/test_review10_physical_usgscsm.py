"""Review 10 (fuzzing the usgscsm line-scanner ISD reader): a single number for the radial
coefficients raised IndexError, ``image_samples: 1e12`` a MemoryError of 7.28 TiB, a negative
summing was read, ``image_lines: 0.5`` was truncated to 0 (\"got 5000 x 0\"), and radial
coefficients beyond usgscsm's three were dropped without a word. Each is a FileFormatError
naming the file and the field."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.physical.usgscsm import MAX_IMAGE_SIZE, read_usgscsm_isd
from tests.io.test_physical_models import _usgscsm_const_velocity_isd


def _set(key: str, value: Any) -> Callable[[dict], None]:
    def edit(doc: dict) -> None:
        *parents, last = key.split(".")
        node = doc
        for k in parents:
            node = node[k]
        node[last] = value

    return edit


RADIAL = "optical_distortion.radial.coefficients"
CASES = {
    "radial coefficients a single number": (_set(RADIAL, -1), RADIAL, "got the single number -1"),
    "four radial coefficients": (
        _set(RADIAL, [0.0, 0.0, 0.0, 1e-9]),
        RADIAL,
        "1 to 3 coefficients",
    ),  # fmt: skip
    "no radial coefficient": (_set(RADIAL, []), RADIAL, "1 to 3 coefficients"),
    "1e12 samples": (
        _set("image_samples", 1e12),
        "image_samples",
        f"to {MAX_IMAGE_SIZE:,}, got 1000000000000.0",
    ),  # fmt: skip
    "1e7 lines": (
        _set("image_lines", 10_000_000),
        "image_lines",
        "whole number of pixels from 1 to 1,000,000",
    ),  # fmt: skip
    "half a line": (_set("image_lines", 0.5), "image_lines", "whole number of pixels .* got 0.5"),
    "fractional samples": (_set("image_samples", 16.5), "image_samples", "got 16.5"),
    "no line": (_set("image_lines", 0), "image_lines", "got 0"),
    "one sample": (_set("image_samples", 1), "image_samples", "from 2 to"),
    "negative sample summing": (
        _set("detector_sample_summing", -1),
        "detector_sample_summing",
        "must be positive, got -1",
    ),  # fmt: skip
    "zero sample summing": (
        _set("detector_sample_summing", 0),
        "detector_sample_summing",
        "must be positive, got 0",
    ),  # fmt: skip
    "negative line summing": (
        _set("detector_line_summing", -1),
        "detector_line_summing",
        "must be positive, got -1",
    ),  # fmt: skip
    "zero line summing": (
        _set("detector_line_summing", 0),
        "detector_line_summing",
        "must be positive, got 0",
    ),  # fmt: skip
    "position times a single number": (
        _set("instrument_position.ephemeris_times", 1000.0),
        "instrument_position.ephemeris_times",
        "single number",
    ),  # fmt: skip
}


def _refused(doc: dict, tmp_path: Path, field: str, message: str) -> None:
    bad = tmp_path / "bad_isd.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=message) as info:
        read_usgscsm_isd(bad)
    assert info.value.path == bad and info.value.field == field, (info.value.path, info.value.field)
    assert "bad_isd.json" in str(info.value) and field in str(info.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_isd_values_are_named(tmp_path: Path, case: str) -> None:
    edit, field, message = CASES[case]
    doc = _usgscsm_const_velocity_isd()
    edit(doc)
    _refused(doc, tmp_path, field, message)


def test_valid_sizes_and_short_radial_lists_still_read(tmp_path: Path) -> None:
    """A whole number written as a float, and 1 or 2 radial coefficients (the missing higher
    terms are zero): the same model as 3 with zeros."""
    path = tmp_path / "isd.json"
    ref_doc = _usgscsm_const_velocity_isd()
    ref_doc["optical_distortion"]["radial"]["coefficients"] = [1e-3, 2e-4, 0.0]
    path.write_text(json.dumps(ref_doc))
    ref = read_usgscsm_isd(path)
    doc = copy.deepcopy(ref_doc)
    doc["optical_distortion"]["radial"]["coefficients"] = [1e-3, 2e-4]
    doc["image_lines"], doc["image_samples"] = 16.0, 16.0
    del doc["detector_line_summing"]  # not used: not required
    path.write_text(json.dumps(doc))
    m = read_usgscsm_isd(path)
    assert (m.n_cols, m.n_rows) == (16, 16)
    at = ([0.5, 15.5], [3.0, 3.0])
    np.testing.assert_allclose(m.look_vectors_ecef(*at), ref.look_vectors_ecef(*at), atol=1e-15)


def test_real_ctx_isd_with_four_radial_coefficients(shared_data: Path, tmp_path: Path) -> None:
    doc = json.loads((shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json").read_text())
    assert (
        read_usgscsm_isd(shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json").n_cols == 5000
    )
    doc["optical_distortion"]["radial"]["coefficients"].append(1e-12)
    _refused(doc, tmp_path, RADIAL, "got 4")
    doc = json.loads((shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json").read_text())
    doc["image_lines"] = 0.5
    _refused(doc, tmp_path, "image_lines", "got 0.5")

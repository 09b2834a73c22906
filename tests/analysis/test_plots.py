"""Plots are written as real PNG images with content."""

from __future__ import annotations

import numpy as np

from blockgraph.analysis.plots import footprint_enu, residual_histogram, residual_vector_map
from blockgraph.frames.geodesy import LocalFrame
from tests.sensors.test_intersection import _stereo


def test_vector_map_and_histogram_are_pngs(tmp_path) -> None:
    rng = np.random.default_rng(0)
    models = _stereo(rng)
    a = models["a"]
    frame = LocalFrame(a.lon_off, a.lat_off, a.h_off)
    fp = footprint_enu(a, frame)
    assert fp.shape[0] == 36 and np.ptp(fp[:, 0]) > 5000  # a ~13 km wide footprint
    pts = rng.uniform(-5000, 5000, size=(30, 2))
    err = rng.normal(scale=0.5, size=(30, 2))
    residual_vector_map(tmp_path / "r.png", models, frame, pts, err, ["check"] * 15 + ["gcp"] * 15)
    residual_histogram(tmp_path / "h.png", {"check": np.abs(rng.normal(size=100))})
    for name in ("r.png", "h.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_plots_of_a_block_without_control_warn_nothing_and_say_why(tmp_path) -> None:
    """A tie-only block has no check points or GCPs: the plots are still written, without
    matplotlib's "No artists with labels" warnings leaking to the console."""
    import warnings

    rng = np.random.default_rng(1)
    models = _stereo(rng)
    a = models["a"]
    frame = LocalFrame(a.lon_off, a.lat_off, a.h_off)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        residual_vector_map(
            tmp_path / "r.png", models, frame, np.zeros((0, 2)), np.zeros((0, 2)), []
        )
        residual_histogram(tmp_path / "h.png", {"check": np.zeros(0), "gcp": np.zeros(0)})
    for name in ("r.png", "h.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_views_of_one_scene_share_one_footprint_label(tmp_path, monkeypatch) -> None:
    """The forward/nadir/backward views of a scene have nearly the same footprint centre: their
    names were printed over each other; now one label lists them, and a scene apart has its own."""
    import dataclasses

    from matplotlib.axes import Axes

    rng = np.random.default_rng(0)
    a = _stereo(rng)["a"]
    far = dataclasses.replace(a, name="far", lon_off=a.lon_off + 0.5)
    models = {"fwd": dataclasses.replace(a, name="fwd"), "nad": dataclasses.replace(a, name="nad"), "far": far}  # fmt: skip
    frame = LocalFrame(a.lon_off, a.lat_off, a.h_off)
    texts: list[str] = []
    real = Axes.text

    def spy(self, x, y, s, *args, **kwargs):  # type: ignore[no-untyped-def]
        texts.append(str(s))
        return real(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(Axes, "text", spy)
    residual_vector_map(tmp_path / "r.png", models, frame, np.zeros((1, 2)), np.ones((1, 2)), ["check"])  # fmt: skip
    assert "fwd\nnad" in texts and "far" in texts, texts

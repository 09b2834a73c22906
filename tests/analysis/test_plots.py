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


def test_a_small_crop_is_zoomed_and_footprints_take_the_points_height(
    tmp_path, monkeypatch
) -> None:
    """Review 9: points over 300 m of a 13 km scene were one dot (the vectors invisible): the view
    is zoomed to the points and says so. Footprints are localised at the given height per image
    (before: the middle of the model's height range, 0.85 km off a Pleiades block's points)."""
    from matplotlib.axes import Axes

    rng = np.random.default_rng(2)
    models = _stereo(rng)
    a = models["a"]
    frame = LocalFrame(a.lon_off, a.lat_off, a.h_off)
    e = a.extent()
    fp_lo, fp_hi = footprint_enu(a, frame, e.h_min_m), footprint_enu(a, frame, e.h_max_m)
    assert np.abs(fp_lo - fp_hi).max() > 1.0  # off-nadir: the height moves the footprint
    limits: list[tuple[float, float]] = []
    texts: list[str] = []
    real_title, real_text = Axes.set_title, Axes.text

    def spy_title(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        limits.append(tuple(float(v) for v in self.get_xlim()))  # (the title is set after the view)
        return real_title(self, *args, **kwargs)

    def spy_text(self, x, y, s, *args, **kwargs):  # type: ignore[no-untyped-def]
        texts.append(str(s))
        return real_text(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(Axes, "set_title", spy_title)
    monkeypatch.setattr(Axes, "text", spy_text)
    pts = rng.uniform(-150, 150, size=(12, 2))  # a 300 m crop
    residual_vector_map(tmp_path / "r.png", models, frame, pts, rng.normal(scale=0.3, size=(12, 2)), ["check"] * 12,
                        heights_m={n: e.h_min_m for n in models})  # fmt: skip
    assert limits and limits[-1][1] - limits[-1][0] < 1.0  # km: the view spans the crop, not 13 km
    assert any("zoomed to the points" in t for t in texts)
    limits.clear()
    texts.clear()
    spread = rng.uniform(-5000, 5000, size=(12, 2))  # points over the scene: no zoom
    residual_vector_map(
        tmp_path / "s.png", models, frame, spread, rng.normal(size=(12, 2)), ["check"] * 12
    )
    assert not any("zoomed" in t for t in texts)


def test_residual_histogram_gives_each_role_its_own_count_axis(tmp_path, monkeypatch) -> None:
    """Found in review: 95 check and 51 GCP residuals were a few pixels high behind 4,252 tie
    residuals on one count axis; each role now has its panel, and one far outlier does not
    squash the px axis (it is counted in the corner)."""
    import matplotlib.pyplot as plt

    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    rng = np.random.default_rng(4)
    tie = np.abs(rng.normal(scale=0.3, size=4252))
    tie[0] = 400.0  # one gross outlier
    series = {"tie": tie, "check": np.abs(rng.normal(scale=0.5, size=95)),
              "gcp": np.abs(rng.normal(scale=0.4, size=51))}  # fmt: skip
    residual_histogram(tmp_path / "h.png", series)
    (fig,) = figs
    axes = fig.get_axes()
    assert len(axes) == 3
    for ax, v in zip(axes, series.values(), strict=True):
        heights = [p.get_height() for p in ax.patches]
        assert ax.get_ylim()[1] < 1.2 * max(heights) + 1  # its own scale: its bars fill the panel
        assert sum(heights) == np.count_nonzero(v <= ax.get_xlim()[1])
    assert axes[0].get_xlim()[1] < 5.0  # not stretched to the 400 px outlier
    assert axes[0].get_xlim()[1] >= max(series["check"].max(), series["gcp"].max())  # all drawn
    assert any("beyond" in t.get_text() and "max 400" in t.get_text() for t in axes[0].texts)
    plt.close(fig)

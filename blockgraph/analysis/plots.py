"""Residual plots saved as PNG (matplotlib with the non-interactive Agg backend).

* :func:`residual_vector_map`: image footprints on the ground with the planimetric error vector
  of each check point / GCP, exaggerated by a scale factor shown in the legend (as in the plates of
  the virtual-strip paper);
* :func:`residual_histogram`: distribution of the radial image residuals per role.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.base import SensorModel

F64 = NDArray[np.float64]

__all__ = ["footprint_enu", "residual_vector_map", "residual_histogram"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def footprint_enu(
    model: SensorModel, frame: LocalFrame, h_m: float | None = None, n: int = 9
) -> F64:
    """The image border localised at ``h_m`` (default mid height), as ``(M, 2)`` east/north metres."""
    e = model.extent()
    h = 0.5 * (e.h_min_m + e.h_max_m) if h_m is None else h_m
    t = np.linspace(0.0, 1.0, n)
    cols = np.concatenate(
        [
            e.col_min + t * e.width_px,
            np.full(n, e.col_max),
            e.col_max - t * e.width_px,
            np.full(n, e.col_min),
        ]
    )
    rows = np.concatenate(
        [
            np.full(n, e.row_min),
            e.row_min + t * e.height_px,
            np.full(n, e.row_max),
            e.row_max - t * e.height_px,
        ]
    )
    lon, lat = model.ground_from_image(cols, rows, np.full(cols.size, h))
    ok = np.isfinite(lon) & np.isfinite(lat)
    return frame.enu_from_geodetic(lon[ok], lat[ok], np.full(int(ok.sum()), h))[:, :2]


#: The points spanning less than this fraction of the image footprints: the map is zoomed to them.
ZOOM_FRACTION = 0.1


def residual_vector_map(
    path: str | Path,
    models: Mapping[str, SensorModel],
    frame: LocalFrame,
    points_en_m: F64,
    errors_en_m: F64,
    labels: list[str],
    *,
    title: str = "planimetric residuals (intersected − surveyed)",
    heights_m: Mapping[str, float] | None = None,
) -> None:
    """Save a vector map: footprints, and one arrow per point coloured by its label (role).

    Footprints whose centres nearly coincide (the views of one scene: forward, nadir, backward)
    share one label listing their names (before: the names were printed over each other); the
    figure takes the block's aspect ratio (a long strip was a band in a square of white).
    ``heights_m``: per image, the height its footprint is localised at (default the middle of
    the model's height range). When the points cover less than :data:`ZOOM_FRACTION` of the
    footprints (a small crop of a large scene), the map is zoomed to the points and says so."""
    plt = _pyplot()
    hs = heights_m or {}
    fps = {name: footprint_enu(m, frame, hs.get(name)) / 1000.0 for name, m in models.items()}
    fps = {n: fp for n, fp in fps.items() if fp.shape[0] >= 3 and np.isfinite(fp).all()}
    pts = np.asarray(points_en_m, dtype=float) / 1000.0
    err = np.asarray(errors_en_m, dtype=float)
    finite = np.isfinite(err).all(axis=1) & np.isfinite(pts).all(axis=1)
    xy = np.concatenate([*fps.values(), pts[finite].reshape(-1, 2)]) if fps or finite.any() else np.zeros((1, 2))  # fmt: skip
    zoom: tuple[F64, F64] | None = None
    if finite.sum() > 1 and fps:
        p_span = float(np.ptp(pts[finite], axis=0).max())
        f_span = float(np.ptp(np.concatenate(list(fps.values())), axis=0).max())
        if p_span < ZOOM_FRACTION * f_span:
            # the points would be one dot in the scene: the view is theirs (the footprints run
            # off it); before, a crop's arrows could not be seen (real Ventoux crop, 20 km scene)
            lo, hi = pts[finite].min(axis=0), pts[finite].max(axis=0)
            pad = 0.15 * max(float((hi - lo).max()), 1e-3)
            zoom = (lo - pad, hi + pad)
            xy = np.array([zoom[0], zoom[1]])
    span = np.maximum(np.ptp(xy, axis=0), 1e-9)
    aspect = float(np.clip(span[1] / span[0], 0.3, 2.5))
    fig, ax = plt.subplots(figsize=(9.0, min(max(9.0 * aspect + 1.6, 4.5), 11.0)), dpi=110)
    groups: list[tuple[F64, list[str]]] = []
    for name, fp in fps.items():
        ax.fill(fp[:, 0], fp[:, 1], facecolor=(0.5, 0.5, 0.5, 0.06), edgecolor="0.3", linewidth=0.8)  # fmt: skip
        c = fp.mean(axis=0)
        near = next((g for g in groups if np.hypot(*(g[0] - c)) < 0.03 * float(span.max())), None)
        if near is None:
            groups.append((c, [name]))
        else:
            near[1].append(name)
    for c, names in groups:
        shown = names[:4] + ([f"+{len(names) - 4} more"] if len(names) > 4 else [])
        ax.text(
            c[0],
            c[1],
            "\n".join(shown),
            fontsize=7,
            color="0.35",
            ha="center",
            va="center",
            clip_on=True,
        )
    extent_km = float(np.ptp(pts[finite], axis=0).max()) if finite.sum() > 1 else 1.0
    max_err = float(np.nanmax(np.hypot(err[finite, 0], err[finite, 1]))) if finite.any() else 0.0
    # Exaggerate so the largest vector is about 8 % of the block's extent.
    scale = (0.08 * extent_km * 1000.0 / max_err) if max_err > 0 else 1.0
    colors = {
        "check": "tab:red",
        "gcp": "tab:blue",
        "gcp (rejected)": "tab:orange",
        "tie": "tab:gray",
    }
    for lab in dict.fromkeys(labels):
        sel = finite & np.array([x == lab for x in labels])
        if not sel.any():
            continue
        ax.quiver(
            pts[sel, 0], pts[sel, 1], err[sel, 0] * scale / 1000.0, err[sel, 1] * scale / 1000.0,
            angles="xy", scale_units="xy", scale=1.0, color=colors.get(lab, "k"), width=0.003, label=f"{lab} ({int(sel.sum())})",
        )  # fmt: skip
        ax.plot(pts[sel, 0], pts[sel, 1], ".", color=colors.get(lab, "k"), markersize=3)
    if max_err > 0:
        ref = 10 ** np.floor(np.log10(max_err))
        ax.plot(
            [],
            [],
            " ",
            label=f"vectors ×{scale:.0f} (max {max_err:.3g} m; {ref:g} m = {ref * scale / 1000:.3g} km)",
        )
    ax.set_aspect("equal")
    if zoom is not None:
        ax.set_xlim(zoom[0][0], zoom[1][0])
        ax.set_ylim(zoom[0][1], zoom[1][1])
        ax.set_autoscale_on(False)  # (the footprints' patches would re-expand it at draw time)
        ax.text(0.99, 0.99, "zoomed to the points (image footprints extend beyond)", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color="0.35")  # fmt: skip
    ax.set_xlabel("east (km, local ENU)")
    ax.set_ylabel("north (km, local ENU)")
    ax.set_title(title)
    ax.grid(True, linewidth=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.08), fontsize=8, ncol=2, frameon=False)
    else:  # e.g. a tie-only block: say why the map has no vectors
        ax.text(0.5, 0.02, "no check points or GCPs with ground errors to draw", transform=ax.transAxes,
                ha="center", va="bottom", fontsize=9, color="0.3")  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def residual_histogram(
    path: str | Path, radial_px: Mapping[str, F64], *, title: str = "image residuals"
) -> None:
    """Save histograms of radial image residuals (px): one panel per label (its own count axis:
    95 check residuals stay visible beside 4,000 tie residuals), on one shared px axis that ends
    at the largest residual of any label, outliers aside; those (beyond both the label's 99.5th
    percentile and ~7 sigma of its bulk) are counted in the panel's corner, not drawn (one
    400 px tie outlier would squash the rest)."""
    plt = _pyplot()
    vals = {lab: np.asarray(v, dtype=float) for lab, v in radial_px.items()}
    vals = {lab: v[np.isfinite(v)] for lab, v in vals.items()}
    drawn = {lab: v for lab, v in vals.items() if v.size}
    n_rows = max(len(drawn), 1)
    fig, axes = plt.subplots(n_rows, 1, figsize=(7, 1.2 + 1.6 * n_rows), dpi=110, sharex=True,
                             squeeze=False)  # fmt: skip
    axs = axes[:, 0]
    if drawn:
        # per label: its largest residual, unless beyond both its 99.5th percentile and ~7
        # sigma of its bulk (4 x 1.4826 x median) — an outlier, counted but not drawn
        top = max(
            min(
                float(v.max()), max(float(np.percentile(v, 99.5)), 4 * 1.4826 * float(np.median(v)))
            )
            for v in drawn.values()
        )
        top = top if top > 0 else 1.0
        bins = np.linspace(0.0, top, 41)
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for q, (ax, (lab, v)) in enumerate(zip(axs, drawn.items(), strict=True)):
            rms_v = float(np.sqrt(np.mean(v**2)))
            ax.hist(v[v <= top], bins=bins, color=colours[q % len(colours)], alpha=0.8,
                    label=f"{lab} (n={v.size}, rms {rms_v:.3g} px)")  # fmt: skip
            if rms_v <= top:
                ax.axvline(rms_v, color="0.2", lw=0.8, ls="--")
            beyond = int(np.count_nonzero(v > top))
            if beyond:
                ax.text(0.99, 0.6, f"{beyond} beyond {top:.3g} px (max {float(v.max()):.3g})",
                        transform=ax.transAxes, ha="right", fontsize=7, color="0.3")  # fmt: skip
            ax.set_ylabel("observations")
            ax.legend(fontsize=8, loc="upper right")
        axs[-1].set_xlim(0.0, top)
        axs[-1].set_xlabel("radial residual (px); dashed: RMS")
    else:
        axs[0].text(0.5, 0.5, "no residuals to draw", transform=axs[0].transAxes, ha="center",
                    color="0.3")  # fmt: skip
        axs[0].set_xlabel("radial residual (px)")
    axs[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

"""Tracks: union-find over pairwise matches, vectorised.

Nodes are ``(image, keypoint)`` pairs; each verified match joins two nodes. A track with two
different keypoints in one image is inconsistent and is dropped (as COLMAP and OpenSfM do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Tracks", "UnionFind", "build_tracks"]

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


class UnionFind:
    """Disjoint sets over ``0..n-1`` with path halving and union by size."""

    def __init__(self, n: int) -> None:
        self.parent = np.arange(n, dtype=np.int64)
        self.size = np.ones(n, dtype=np.int64)

    def find(self, a: int) -> int:
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = int(p[a])
        return a

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return
        if self.size[ra] < self.size[rb]:
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.size[ra] += self.size[rb]

    def roots(self) -> I64:
        return np.array([self.find(a) for a in range(len(self.parent))], np.int64)


@dataclass(frozen=True)
class Tracks:
    """Observations ``(K,)`` of tracks: ``track (K,)`` 0..T-1, ``image (K,)``, ``keypoint (K,)``
    and ``uv_px (K, 2)``."""

    track: I64
    image: I64
    keypoint: I64
    uv_px: F64

    @property
    def n_tracks(self) -> int:
        return int(self.track.max()) + 1 if self.track.size else 0


def build_tracks(
    n_keypoints: list[int],
    matches: list[tuple[int, int, I64]],
    uv_px: list[F64],
    min_length: int = 2,
) -> Tracks:
    """Tracks from ``matches`` = ``[(i, i2, idx (M, 2))]`` with keypoints ``uv_px[i] (N_i, 2)``."""
    offset = np.concatenate([[0], np.cumsum(n_keypoints)]).astype(np.int64)
    uf = UnionFind(int(offset[-1]))
    used = np.zeros(int(offset[-1]), bool)
    for i, i2, idx in matches:
        a = offset[i] + idx[:, 0]
        b = offset[i2] + idx[:, 1]
        used[a] = True
        used[b] = True
        for x, y in zip(a.tolist(), b.tolist(), strict=True):
            uf.union(x, y)
    nodes = np.flatnonzero(used)
    if not nodes.size:
        return Tracks(
            np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2))
        )
    root = np.array([uf.find(int(a)) for a in nodes], np.int64)
    image = np.searchsorted(offset, nodes, side="right") - 1
    kp = nodes - offset[image]
    # Drop tracks with two keypoints in one image, and short tracks.
    key = np.unique(np.column_stack([root, image]), axis=0, return_counts=True)
    bad_roots = set(key[0][key[1] > 1, 0].tolist())
    length = dict(zip(*np.unique(root, return_counts=True), strict=True))
    keep = np.array([r not in bad_roots and length[r] >= min_length for r in root.tolist()], bool)
    root, image, kp = root[keep], image[keep], kp[keep]
    _, track = np.unique(root, return_inverse=True)
    uv = np.array(
        [uv_px[i][k] for i, k in zip(image.tolist(), kp.tolist(), strict=True)], float
    ).reshape(-1, 2)
    order = np.lexsort((image, track))
    return Tracks(
        track[order].astype(np.int64),
        image[order].astype(np.int64),
        kp[order].astype(np.int64),
        uv[order],
    )

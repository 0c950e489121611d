"""How much of each station's keystone contour the scan saw, and which of its sides and corners.

The contour (:mod:`geometry.contour`: four flats and four corner arcs of the part's edge radius)
is cut into COVERAGE_BINS bins of equal length; a station's coverage is the share of them that
hold inlier points. A side counts as seen when SIDE_SEEN of its SIDE_BINS bins hold points, a
corner's arc when that share of its CORNER_BINS does. The passes (:mod:`geometry.passes`) keep a
cut as a section from MIN_SECTION_COVERAGE of its contour on, and take its center as placed where
it saw each axis bounded (:meth:`Coverage.bounded`) or most of its contour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.contour import Distance, inner_vertices

#: contour bins for the coverage (and per side, for the sides seen)
COVERAGE_BINS = 32
SIDE_BINS = 6
CORNER_BINS = 4
#: a side counts as seen when this share of its bins holds points
SIDE_SEEN = 0.5


@dataclass
class Coverage:
    """What of each station's contour was seen: fraction (n_sec,) of the contour (length bins)
    holding inliers, sides (n_sec, 4) bool: edge 0 right, 1 top, 2 left, 3 bottom seen, and
    corners (n_sec, 4) bool: the arc of corner k (0 top right, 1 top left, 2 bottom left, 3
    bottom right) seen along half of it or more."""

    fraction: np.ndarray
    sides: np.ndarray
    corners: np.ndarray

    def bounded(self) -> np.ndarray:
        """(n_sec, 2) bool: whether the station's position across its width (column 0) and its
        height (column 1) is seen: a face across that axis, or a face along it with both of its
        ends' arcs (they bound it: the top flat's corners place the flanks)."""
        s, k = self.sides, self.corners
        across_w = s[:, 0] | s[:, 2] | (s[:, 1] & k[:, 0] & k[:, 1]) | (s[:, 3] & k[:, 2] & k[:, 3])
        across_h = s[:, 1] | s[:, 3] | (s[:, 0] & k[:, 3] & k[:, 0]) | (s[:, 2] & k[:, 1] & k[:, 2])
        return np.stack([across_w, across_h], 1)


def coverage(
    dist: Distance, sec: np.ndarray, shape: np.ndarray, r: float, inlier: np.ndarray
) -> Coverage:
    """The coverage of the stations' contours (shape (n_sec, 4), edge radius r mm) by the
    inlier points (m,) bool of a :class:`Distance` (features and positions along them of the
    points of stations sec (m,))."""
    n_sec = len(shape)
    feat, along, s = dist.feature[inlier], dist.along[inlier], sec[inlier]
    verts = inner_vertices(shape, r)
    flats = np.linalg.norm(verts - np.roll(verts, 1, axis=1), axis=2)  # edge k: corner k-1 -> k
    pieces = np.empty((n_sec, 8))
    pieces[:, 0::2], pieces[:, 1::2] = flats, 0.5 * np.pi * r
    start = np.cumsum(pieces, axis=1) - pieces
    piece = np.where(feat < 4, 2 * feat, 2 * (feat - 4) + 1)
    at = s * 8 + piece
    position = (np.take(start, at) + along * np.take(pieces, at)) / np.take(pieces.sum(axis=1), s)
    bins = np.minimum((position * COVERAGE_BINS).astype(int), COVERAGE_BINS - 1)
    held = np.bincount(s * COVERAGE_BINS + bins, minlength=n_sec * COVERAGE_BINS) > 0
    seen = held.reshape(n_sec, COVERAGE_BINS).sum(axis=1)
    flat = feat < 4
    sbin = np.minimum((along[flat] * SIDE_BINS).astype(int), SIDE_BINS - 1)
    skey = (s[flat] * 4 + feat[flat]) * SIDE_BINS + sbin
    held = np.bincount(skey, minlength=4 * n_sec * SIDE_BINS) > 0
    side_seen = held.reshape(n_sec, 4, SIDE_BINS).sum(axis=2)
    arc = ~flat
    cbin = np.minimum((along[arc] * CORNER_BINS).astype(int), CORNER_BINS - 1)
    ckey = (s[arc] * 4 + feat[arc] - 4) * CORNER_BINS + cbin
    arc_held = np.bincount(ckey, minlength=4 * n_sec * CORNER_BINS) > 0
    arc_seen = arc_held.reshape(n_sec, 4, CORNER_BINS).sum(axis=2)
    return Coverage(
        seen / COVERAGE_BINS,
        side_seen >= SIDE_SEEN * SIDE_BINS,
        arc_seen >= SIDE_SEEN * CORNER_BINS,
    )

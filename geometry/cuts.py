"""Cutting a wire's surface samples into sections along its current centerline (paper 4.3.1,
steps 3 and 4).

Every surface sample belongs to its nearest centerline sample (so a neighbouring leg never
enters a section); in bends the point is "unbent" about the local curvature center into the
section plane (exact for a torus, so the slab thickness causes no bias). A cut's 2-D points are
in the plane's transport frame (e1, e2); the section model (:mod:`geometry.section`) fits them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from geometry import rows
from geometry.curve import derivatives, resample, transport_frame


def section_coordinates(
    points: np.ndarray,
    samples: np.ndarray,
    t: np.ndarray,
    k: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    spacing_mm: float,
    reach_mm: float,
    slab_mm: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Assign surface samples (m, 3) to their nearest centerline sample and map them into its plane.

    Returns (uv (m', 2) mm in (e1, e2), sec (m',) int, index (m',) into points), ordered by
    sec (each section's points are one run). Points farther than reach_mm from the sample or off
    its slab are dropped.
    """
    dist, sec = nearest_sample(samples, points, reach_mm)
    idx = np.flatnonzero(np.isfinite(dist))
    sec = np.take(sec, idx)
    d = rows.take(points, idx) - rows.take(samples, sec)
    tt = rows.take(t, sec)
    a = rows.dot(d, tt)
    # only the points in their sample's slab are unbent
    slab = np.flatnonzero(np.abs(a) <= (0.75 * spacing_mm if slab_mm is None else slab_mm))
    # sorted by section, stably (on 16 bits a radix sort: cuts are fewer than 65536)
    key = np.take(sec, slab)
    slab = slab[
        np.argsort(key.astype(np.uint16) if len(samples) <= 1 << 16 else key, kind="stable")
    ]
    idx, sec, d, tt, a = (
        np.take(idx, slab),
        np.take(sec, slab),
        rows.take(d, slab),
        rows.take(tt, slab),
        np.take(a, slab),
    )
    kv = rows.take(k, sec)
    kap = rows.norm(kv)
    n = kv / np.maximum(kap, 1e-12)[:, None]
    un = rows.dot(d, n)
    # exact unbending about the local curvature center (stable form, -> un for kap -> 0)
    un2 = (2.0 * un - kap * (un * un + a * a)) / (
        1.0 + np.sqrt((1.0 - kap * un) ** 2 + (kap * a) ** 2)
    )
    inplane = d - a[:, None] * tt + (un2 - un)[:, None] * n
    uv = np.stack([rows.dot(inplane, rows.take(e1, sec)), rows.dot(inplane, rows.take(e2, sec))], 1)
    return uv, sec, idx


def nearest_sample(
    samples: np.ndarray, points: np.ndarray, bound_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each point (m, 3) mm its nearest sample of samples (n, 3) mm within bound_mm:
    (distance (m,) mm, inf beyond; index (m,) int, n beyond), as ``cKDTree.query`` gives them.

    The cut's largest single step, on both cores. Asked in the order of the points along the
    cloud's longest extent, where each query walks the tree near where the last one did (a
    quarter less time than in the points' random order on an 80k-point cut), the answers put
    back in the points' order: each query's answer is its own, the same whatever the order."""
    axis = int(np.argmax(rows.column_max(points) - rows.column_min(points))) if len(points) else 0
    order = np.argsort(points[:, axis])
    dist_o, near_o = cKDTree(samples).query(
        rows.take(points, order), k=1, distance_upper_bound=bound_mm, workers=2
    )
    dist, near = np.empty_like(dist_o), np.empty_like(near_o)
    dist[order], near[order] = dist_o, near_o
    return dist, near


@dataclass
class Cuts:
    """The sections of one pass.

    samples (n, 3) mm on the current centerline, t (n, 3) unit tangents, e1, e2 (n, 3) the
    transport frame, curvature (n, 3) 1/mm the curvature vectors the cut was unbent with (0 for a
    straight cut), spacing_mm between samples; points (p, 3) mm the surface samples of the
    pass; for those inside a section's slab: uv (m, 2) mm in (e1, e2), sec (m,) int their
    section (sorted), index (m,) int their row in the whole cloud.
    """

    samples: np.ndarray
    t: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    curvature: np.ndarray
    spacing_mm: float
    points: np.ndarray
    uv: np.ndarray
    sec: np.ndarray
    index: np.ndarray

    @property
    def n_sec(self) -> int:
        return len(self.samples)

    def centers(self, center: np.ndarray) -> np.ndarray:
        """Section centers (n, 2) mm in the planes -> (n, 3) mm."""
        return self.samples + center[:, :1] * self.e1 + center[:, 1:] * self.e2

    def width_axes(self, theta: np.ndarray) -> np.ndarray:
        """Section angles theta (n,) rad -> width axes a_w (n, 3) unit."""
        return np.cos(theta)[:, None] * self.e1 + np.sin(theta)[:, None] * self.e2

    def _toward(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per section (angle theta (n,) rad) its a_w, a_h (n, 3) and the signs s_w, s_h (n,)
        that turn them toward the curvature center of its cut."""
        a_w = self.width_axes(theta)
        a_h = np.cross(self.t, a_w)
        s_w = np.where(np.sum(self.curvature * a_w, 1) < 0, -1.0, 1.0)
        s_h = np.where(np.sum(self.curvature * a_h, 1) < 0, -1.0, 1.0)
        return a_w, a_h, s_w, s_h

    def toward_center(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point of the cuts the signs (m,) that turn its x and y in its section's frame
        (angle theta (n,) rad) toward the curvature center of its cut."""
        _, _, s_w, s_h = self._toward(theta)
        return s_w[self.sec], s_h[self.sec]

    def toward_axes(self, theta: np.ndarray) -> np.ndarray:
        """Per section the directions (n, 2, 3) of its x and y as :meth:`toward_center` turns
        them (a_w and a_h, each times its sign)."""
        a_w, a_h, s_w, s_h = self._toward(theta)
        return np.stack([s_w[:, None] * a_w, s_h[:, None] * a_h], axis=1)

    def angles_of(self, a_w: np.ndarray) -> np.ndarray:
        """Width axes a_w (n, 3) (projected into the planes) -> section angles theta (n,) rad."""
        return np.arctan2(np.sum(a_w * self.e2, 1), np.sum(a_w * self.e1, 1))


def cut(
    points: np.ndarray,
    index: np.ndarray,
    poly: np.ndarray,
    spacing_mm: float,
    reach_mm: float,
    slab_mm: float | None,
    curved: bool,
) -> Cuts:
    """Cut the surface samples points[index] (p, 3) mm normal to the polyline poly (k, 3) mm every
    spacing_mm (steps 3/4); ``curved=False`` cuts without unbending (a guess too rough for
    curvature)."""
    samples, _ = resample(poly, spacing_mm)
    t, k = derivatives(samples, spacing_mm)
    if not curved:
        k = np.zeros_like(k)
    e1, e2 = transport_frame(t)
    pts = rows.take(points, index)
    uv, sec, used = section_coordinates(pts, samples, t, k, e1, e2, spacing_mm, reach_mm, slab_mm)
    return Cuts(samples, t, e1, e2, k, spacing_mm, pts, uv, sec, index[used])

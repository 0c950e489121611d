"""A bend's mid-width plane seen from one side: the mirror image of its seen edge arcs.

A bent section is symmetric about the bending plane. A part on a table shows one of the two
faces across that plane (the other lies on the table), so the widths across it are today the
seen face's taper about the nominal (:mod:`geometry.bent_section`), and a bend's mean narrowing
is missed. But the faces in the bending plane (the inner and outer side) are seen from the
oblique views down to where their lower edge arcs start turning away, and their upper arcs
whole: the mirror image of the upper arc about the plane at ``d`` must lie on the seen start of
the lower arc. One parameter per bend core, pooled over its stations and both sides, with the
arc's own (stretched) shape from the seen upper arc; the widths are then measured from that
plane.

Coordinates of a station's points: ``toward`` (mm, in the bending plane, toward the curvature
center) and ``across`` (mm, across the bending plane), about the station's center.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: how deep into the edge arcs (departure from the side's face, mm) the mirror match reaches
DEPTH_MM = 0.2
#: residuals beyond this (mm) count as this much (spikes, seams, a hole's rim)
CLIP_MM = 0.03
#: the bins (mm, across) of the upper arc's points whose means its shape is fitted to
BIN_MM = 0.02
#: offsets of the plane tried (mm) before the parabola through the best three
D_GRID_MM = np.arange(-0.15, 0.15 + 1e-9, 0.0025)
#: a measure needs this many points past the mirrored start of a lower arc and this standard
#: error or less (mm)
MIN_POINTS = 10
MAX_SE_MM = 0.01


@dataclass(frozen=True)
class MidPlane:
    """The mid-width plane: its offset d_mm from the stations' centers toward the seen face
    across the bending plane, its standard error se_mm and the points that place it."""

    d_mm: float
    se_mm: float
    n_points: int


def arc_departure(v0: float | np.ndarray, rho: float | np.ndarray, v: np.ndarray) -> np.ndarray:
    """How far (mm) an edge arc that leaves its face at v0 (mm, across) with radius rho (mm)
    lies inside that face's line at v (mm); shapes broadcast."""
    t = np.clip(v - v0, 0.0, rho)
    return rho - np.sqrt(np.maximum(rho * rho - t * t, 0.0))


def _seen_face_up(
    station: np.ndarray, toward: np.ndarray, across: np.ndarray, half_w: float, flat_end: float
) -> np.ndarray:
    """The across coordinates (m,) mm turned per station so that the seen face across the
    bending plane (the one with more points on its flat) is at +half_w."""
    flat = np.abs(toward) < flat_end
    n = int(station.max()) + 1
    up = np.bincount(station, weights=(flat & (across > 0.5 * half_w)).astype(float), minlength=n)
    down = np.bincount(
        station, weights=(flat & (across < -0.5 * half_w)).astype(float), minlength=n
    )
    return across * np.where(up >= down, 1.0, -1.0)[station]


def _station_median(
    station: np.ndarray, values: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per station (n of them) the median (n,) of values (m,) and how many it has (n,)."""
    order = np.lexsort((values, station))
    count = np.bincount(station, minlength=n)
    start = np.cumsum(count) - count
    mid = values[order][np.minimum(start + count // 2, max(len(values) - 1, 0))]
    return np.where(count > 0, mid, np.nan), count


def _departures(
    station: np.ndarray, u: np.ndarray, v: np.ndarray, half_w: float, r_mm: float, flat_end: float
) -> tuple[np.ndarray, np.ndarray]:
    """The points of one side (u (m,) mm toward that side, v (m,) across) beyond the across
    faces' flats: (their departure (k,) mm inward from their station's face, v (k,)), within
    DEPTH_MM of it. A station's face lies at the median of the middle of its points."""
    side = u > flat_end
    s, u, v = station[side], u[side], v[side]
    if len(s) == 0:
        return np.zeros(0), np.zeros(0)
    middle = np.abs(v) < half_w - r_mm - 0.2
    if not middle.any():
        return np.zeros(0), np.zeros(0)
    level, count = _station_median(s[middle], u[middle], int(station.max()) + 1)
    ok = count[s] >= 3
    dep = level[s[ok]] - u[ok]
    keep = (dep < DEPTH_MM) & (dep > -CLIP_MM)
    return dep[keep], v[ok][keep]


def _arc_shape(v: np.ndarray, dep: np.ndarray, half_w: float) -> tuple[float, float]:
    """The upper arc's start v0 (mm, across) and radius rho (mm) that fit the departures dep
    (k,) mm at v (k,) best (truncated squares, on their means in BIN_MM bins of v, weighted by
    their counts): a coarse grid, then finer ones about its best."""
    key = np.floor(v / BIN_MM).astype(int)
    key -= key.min()
    count = np.bincount(key)
    held = np.flatnonzero(count)
    w = count[held].astype(float)
    mean_dep = np.bincount(key, weights=dep)[held] / w
    at = (np.bincount(key, weights=v)[held] / w)[None]

    def best(v0s: np.ndarray, rhos: np.ndarray) -> tuple[float, float]:
        g0, g1 = np.meshgrid(v0s, rhos, indexing="ij")
        pred = arc_departure(g0.reshape(-1, 1), g1.reshape(-1, 1), at)
        cost = (w * np.minimum((pred - mean_dep) ** 2, CLIP_MM**2)).sum(axis=1)
        i = int(np.argmin(cost))
        return float(g0.reshape(-1)[i]), float(g1.reshape(-1)[i])

    v0, rho = best(np.arange(half_w - 1.3, half_w - 0.2, 0.04), np.arange(0.4, 1.4, 0.1))
    for step in (0.008, 0.002):  # finer grids about the best, 2.5 mm of rho per mm of v0
        v0, rho = best(v0 + step * np.arange(-5, 6), rho + 2.5 * step * np.arange(-5, 6))
    return v0, rho


def mid_plane(
    station: np.ndarray,
    toward: np.ndarray,
    across: np.ndarray,
    across_mm: float,
    extent_mm: float,
    r_mm: float,
) -> MidPlane | None:
    """The mid-width plane of a bend core's stations from their points (station (m,) int,
    toward and across (m,) mm, see the module doc), its section across_mm x extent_mm (across
    and in the bending plane, mm) with edge radius r_mm; None where the lower arcs' seen starts
    do not place it (fewer than MIN_POINTS, a standard error above MAX_SE_MM)."""
    if len(station) == 0:
        return None
    half_w, flat_end = 0.5 * across_mm, 0.5 * extent_mm - r_mm
    v_all = _seen_face_up(station, toward, across, half_w, flat_end)
    cost = np.zeros(len(D_GRID_MM))
    lowers = []
    for sign in (1.0, -1.0):  # the inner side, then the outer
        dep, v = _departures(station, sign * toward, v_all, half_w, r_mm, flat_end)
        up, lo = v > 0.0, v < 0.0
        if up.sum() < 20 or lo.sum() < 3:
            continue
        v0, rho = _arc_shape(v[up], dep[up], half_w)
        pred = arc_departure(v0, rho, 2.0 * D_GRID_MM[:, None] - v[lo][None])
        cost += np.minimum((pred - dep[lo][None]) ** 2, CLIP_MM**2).sum(axis=1)
        lowers.append((v0, rho, v[lo], dep[lo]))
    if not lowers:
        return None
    d = _parabola_minimum(cost)
    slopes, residuals = [], []
    for v0, rho, v, dep in lowers:  # d(departure)/dd of the lower points at the plane found
        t = np.clip(2.0 * d - v - v0, 0.0, 0.999 * rho)
        res = arc_departure(v0, rho, 2.0 * d - v) - dep
        inlier = np.abs(res) < CLIP_MM
        slopes.append(np.where(inlier, 2.0 * t / np.sqrt(rho * rho - t * t), 0.0))
        residuals.append(res[inlier])
    slope, res = np.concatenate(slopes), np.concatenate(residuals)
    n = int(np.sum(slope > 0.0))
    if n < MIN_POINTS:
        return None
    sigma = max(1.4826 * float(np.median(np.abs(res))), 1e-3)
    se = sigma / float(np.sqrt(np.sum(slope * slope)))
    return MidPlane(d, se, n) if se <= MAX_SE_MM else None


def _parabola_minimum(cost: np.ndarray) -> float:
    """The offset (mm) of D_GRID_MM where cost is least, refined by the parabola through the
    grid's best point and its neighbours."""
    i = int(np.argmin(cost))
    if 0 < i < len(cost) - 1:
        y0, y1, y2 = cost[i - 1 : i + 2]
        den = y0 - 2.0 * y1 + y2
        step = float(D_GRID_MM[1] - D_GRID_MM[0])
        return float(D_GRID_MM[i] + (0.5 * (y0 - y2) / den * step if den > 0 else 0.0))
    return float(D_GRID_MM[i])

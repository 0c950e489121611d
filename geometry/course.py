"""The course between two passes: which of a pass's stations lie on it and the polyline across gaps.

A section pass fits every station, but not every fit is a section of this wire: :func:`in_line`
keeps the stations whose section angle follows the valid ones' (a near-square section fitted
turned by a quarter is not), :func:`on_course` those whose center lies on the smooth course of
their neighbours; :func:`fill_gaps` makes the next pass's polyline from the valid centers, a gap
of invalid ones bridged by a cubic tangent to the course on both sides; :func:`bridge_straight_gaps`
bridges the finished centerline's long gaps in a straight the same way. All lengths mm.
"""

from __future__ import annotations

import math

import numpy as np

from geometry.curve import arc_length
from geometry.elements import fit_line
from geometry.smoothing import savgol

#: a gap of invalid cuts up to this long is bridged by a cubic, a longer one by the last course
#: (8 mm kept a tight bend's 9 mm gap on the box passes' course, 0.7 to 0.9 mm off the wire)
HERMITE_MAX_MM = 12.0
#: the finished centerline's gaps longer than this are bridged when their sides are in line, mm
BRIDGE_MM = 1.0
#: a gap's sides are the lines fitted over this length of centers either side of it, mm
SIDE_LINE_MM = 2.0
#: ... in line: within this angle of each other, deg (a gap inside a bend keeps the spline's
#: curvature: without the bound a spatial part's bend read worse)
SIDE_TURN_DEG = 5.0


def fill_gaps(samples: np.ndarray, centers: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The next polyline's points (k, 3) mm from the first valid station to the last: the valid
    stations' centers (n, 3), and across a gap of invalid ones a cubic (Hermite) from the last
    valid center to the next, tangent to the course on either side (a gap longer than
    HERMITE_MAX_MM: the samples, shifted by the offsets at its ends). So a bend whose sections a
    pass could not fit keeps its turn (a chord would cut its corner, and the next cuts through
    it would be oblique), and a straight its line. samples (n, 3) mm: the cuts' samples, whose
    spacing parameterizes the cubic."""
    iv = np.flatnonzero(valid)
    idx = np.arange(iv[0], iv[-1] + 1)
    out = centers[idx].copy()
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))]
    gaps = np.flatnonzero(np.diff(iv) > 1)
    for g in gaps:
        i0, i1 = iv[g], iv[g + 1]
        if arc[i1] - arc[i0] > HERMITE_MAX_MM:  # a long gap keeps the last pass's course
            u = ((arc[i0 + 1 : i1] - arc[i0]) / (arc[i1] - arc[i0]))[:, None]
            shift = (1 - u) * (centers[i0] - samples[i0]) + u * (centers[i1] - samples[i1])
            out[i0 + 1 - idx[0] : i1 - idx[0]] = samples[i0 + 1 : i1] + shift
            continue
        t0 = _course_tangent(centers, iv, int(g), -1)
        t1 = _course_tangent(centers, iv, int(g) + 1, +1)
        u = (arc[i0 + 1 : i1] - arc[i0]) / max(arc[i1] - arc[i0], 1e-9)
        out[i0 + 1 - idx[0] : i1 - idx[0]] = hermite(centers[i0], t0, centers[i1], t1, u)
    return out


def hermite(
    p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """The cubic (Hermite) from p0 (3,) mm to p1 (3,) mm, leaving along the unit direction t0 (3,)
    and arriving along t1 (3,) (both scaled by the chord), at the parameters u (j,) in (0, 1):
    points (j, 3) mm."""
    span = float(np.linalg.norm(p1 - p0))
    u = u[:, None]
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * span * t0 + h01 * p1 + h11 * span * t1


def _course_tangent(centers: np.ndarray, iv: np.ndarray, k: int, side: int) -> np.ndarray:
    """The unit direction of travel (3,) at the valid station iv[k], from it and the valid
    stations up to 4 before it (side -1) or after it (side +1)."""
    j = iv[max(k - 4, 0)] if side < 0 else iv[min(k + 4, len(iv) - 1)]
    d = centers[iv[k]] - centers[j] if side < 0 else centers[j] - centers[iv[k]]
    if np.linalg.norm(d) < 1e-9:
        d = centers[iv[min(k + 1, len(iv) - 1)]] - centers[iv[max(k - 1, 0)]]
    return d / max(float(np.linalg.norm(d)), 1e-12)


def in_line(theta: np.ndarray, valid: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Stations (n,) bool whose section angle theta (n,) rad lies within 30 deg (mod 180) of
    the running median of the valid ones' over 5 mm: a near-square section fitted turned by a
    quarter (its width taken for its height) is no section of this wire."""
    iv = np.flatnonzero(valid)
    if len(iv) < 5:
        return np.ones(len(theta), bool)
    doubled = np.unwrap(2.0 * theta[iv])
    half = max(int(round(2.5 / spacing_mm)), 1)
    pad = np.pad(doubled, half, mode="edge")
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=1)
    ref = np.interp(np.arange(len(theta)), iv, med)
    dev = (2.0 * theta - ref + np.pi) % (2.0 * np.pi) - np.pi  # doubled: mod 180 deg
    return np.abs(dev) < np.radians(60.0)


def on_course(centers: np.ndarray, valid: np.ndarray, spacing_mm: float) -> np.ndarray:
    """valid (n,) without the centers (n, 3) mm off the smooth course of their neighbours (a bad
    cut: few points, strays)."""
    valid = valid.copy()
    iv = np.flatnonzero(valid)
    if len(iv) > 15:
        # cubic over ~1.5 mm: follows arcs and their ends to ~0.01 mm
        win = min(max(int(round(0.75 / spacing_mm)) * 2 + 1, 5), (len(iv) // 2) * 2 - 1)
        sm = savgol(centers[iv], win, 3)
        dev = np.linalg.norm(centers[iv] - sm, axis=1)
        # (a cubic over more than ~2 mm departs from a tight bend: lenient at coarse spacing)
        lim = max(6.0 * float(np.median(dev)), 0.04 if win * spacing_mm <= 2.0 else 0.3)
        valid[iv[dev > lim]] = False
    return valid


def bridge_straight_gaps(points: np.ndarray, spacing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The ordered centers points (k, 3) mm with a cubic (:func:`hermite`), sampled about
    spacing_mm apart, across each gap longer than BRIDGE_MM whose sides (lines fitted over
    SIDE_LINE_MM of centers each side, at least 3) lie within SIDE_TURN_DEG of each other,
    tangent to them. An interpolating spline through the centers alone carries the curvature
    of the noisy centers at a gap's ends across it: over 9.5 mm of a straight no view saw it
    bowed 0.51 mm off the wire, the cubic 0.025 mm.

    Returns (points (j, 3) mm, index (k,) of each input point among them).
    """
    arc = arc_length(points)
    order = np.arange(len(points))
    inserted = np.zeros(len(points), np.int64)
    parts, prev = [], 0
    for g in np.flatnonzero(np.diff(arc) > BRIDGE_MM).tolist():
        before = points[(arc >= arc[g] - SIDE_LINE_MM) & (order <= g)]
        after = points[(arc <= arc[g + 1] + SIDE_LINE_MM) & (order > g)]
        if len(before) < 3 or len(after) < 3:
            continue
        t0, t1 = fit_line(before)[1], fit_line(after)[1]
        if float(t0 @ t1) < math.cos(math.radians(SIDE_TURN_DEG)):
            continue
        n = max(math.ceil(float(np.linalg.norm(points[g + 1] - points[g])) / spacing_mm), 2)
        parts += [
            points[prev : g + 1],
            hermite(points[g], t0, points[g + 1], t1, np.arange(1, n) / n),
        ]
        inserted[g + 1 :] += n - 1
        prev = g + 1
    parts.append(points[prev:])
    return np.concatenate(parts), order + inserted

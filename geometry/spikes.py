"""A scanner's spikes that hold a cut's bounding box: found before the box passes place boxes.

A spike (a vertex or a sample thrown 0.3 to 2 mm along its normal) is, in a cut, a narrow line
of points standing out of a face. The box passes place a cut by its bounding box, whose sides
rest on the outermost points: one spike moves its box by half its length (on a realistic
profile's 3-D part the box passes' course lay 0.2 mm off the wire in the median, 0.03 mm without
spikes, and up to 0.8 mm off at a tight bend, farther than a section pass can pull a station
from). A side held by a spike is told by its support: the points within BAND_MM of it span less
than WIDE_MM without a gap, and lie inside the cut's extent along the side (a face's end seen
edge-on, a flank's last arc or a strip, lies at the end of that extent, not inside it); peeled a
band at a time, the side comes down to a face whose points span WIDE_MM, the points peeled lying
along the side's normal (a face oblique to the box, peeled so, lies across it). Seen from above,
a 3-D part's loop scan read with a fifth bend (a 60 deg bend split into 46.8 and 13.7 deg) and a
near-square paper part's with a torsion of 180 deg in a leg: both started from such boxes. All
lengths mm.
"""

from __future__ import annotations

import numpy as np

from geometry.section import box_poses

#: a side's support: the points within this of it; a spike's foot stands this far above a face
BAND_MM, FOOT_MM = 0.1, 0.03
#: a face's support spans this without a gap of more than GAP_MM (or three times the cut's mean
#: spacing of points along its box, when sparser: the box passes' cuts hold 50 to 150); a
#: spike's less
WIDE_MM, GAP_MM = 0.4, 0.12
#: a spike stands this far inside the cut's extent along its side, or more
INSIDE_MM = 0.3
#: a spike is no longer than this (the scanner throws them up to 2 mm)
REACH_MM = 2.2
#: a box turned by more than this from its neighbours' is looked at along theirs too, deg
TURN_DEG = 4.0
#: a side's bands (the outermost one first) peeled for all sides at once; the few sides
#: left are peeled one by one
PEELED = 4


def spike_free_boxes(
    uv: np.ndarray, sec: np.ndarray, n_sec: int
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The points that are no spikes (m,) bool (:func:`spike_points`) and the boxes of the cuts
    without the spikes (:func:`geometry.section.box_poses` of ``uv[keep]``): the boxes of the
    cuts that held no spike are the ones the search for spikes started from (a cut's box is its
    points' alone), so only the cuts that lost points are boxed again."""
    boxes = box_poses(uv, sec, n_sec)
    keep = ~spike_points(uv, sec, n_sec, boxes[1])
    changed = np.zeros(n_sec, bool)
    changed[sec[~keep]] = True
    if changed.any():
        again = keep & changed[sec]
        redone = box_poses(uv[again], sec[again], n_sec)
        for whole, part in zip(boxes, redone):
            whole[changed] = part[changed]
    return keep, boxes


def spike_points(
    uv: np.ndarray, sec: np.ndarray, n_sec: int, theta: np.ndarray | None = None
) -> np.ndarray:
    """(m,) bool: the points of the cuts (uv (m, 2) mm in cut sec (m,) of n_sec, in order along
    the wire) that stand out of a face beyond a side of their cut's box
    (:func:`geometry.section.box_poses`) as a spike does. Looked for along the box's axes and,
    where they turn from its neighbours' by more than TURN_DEG, along theirs too: a spike turns
    its cut's smallest box (by 15 deg for an L seen from above), and across a side turned so
    far from its face the face's points show no WIDE_MM. The sides that hold no spike by their
    outermost band (most of them), and then by their first PEELED bands, are told so for all
    cuts at once; the rest are peeled one by one. theta (n_sec,) rad: the boxes' angles when
    known (:func:`geometry.section.box_poses` of these points)."""
    if theta is None:
        theta = box_poses(uv, sec, n_sec)[1]
    along = _neighbours_axes(theta)
    turned = np.abs((theta - along + np.pi / 4) % (np.pi / 2) - np.pi / 4) > np.radians(TURN_DEG)
    out = np.zeros(len(uv), bool)
    order = np.argsort(sec, kind="stable")
    full = np.bincount(sec, minlength=n_sec) >= 10
    for axes, cuts in ((theta, full), (along, full & turned)):
        if not cuts.any():
            continue
        # these cuts' points alone, in cut order (a cut's sides are its own points')
        mine = order[cuts[sec[order]]]
        ss = sec[mine]
        bounds = np.searchsorted(ss, np.arange(n_sec + 1))
        c, sn = np.cos(axes)[ss], np.sin(axes)[ss]
        a = uv[mine, 0] * c + uv[mine, 1] * sn
        b = -uv[mine, 0] * sn + uv[mine, 1] * c
        perimeter = 2.0 * (_ptp(a, bounds) + _ptp(b, bounds))
        gap = np.maximum(GAP_MM, 3.0 * perimeter / np.maximum(np.diff(bounds), 1))
        directions = ((a, b), (-a, b), (b, a), (-b, a))
        # the cuts whose side is not at rest, of each direction
        sides = [np.flatnonzero(cuts & ~_resting(o, lat, ss, gap, bounds)) for o, lat in directions]
        which = np.repeat(np.arange(len(sides)), [len(s) for s in sides])
        cut = np.concatenate(sides)
        x, y = np.stack([o for o, _ in directions]), np.stack([lat for _, lat in directions])
        held = _peel_to_face(x, y, gap, bounds, which, cut)
        for d, s in zip(which[held], cut[held]):
            lo, hi = bounds[s], bounds[s + 1]
            out[mine[lo:hi]] |= _protrusion(x[d, lo:hi], y[d, lo:hi], float(gap[s]))
    return out


def _neighbours_axes(theta: np.ndarray, half: int = 3) -> np.ndarray:
    """(n,) rad: the box axes (mod 90 deg) of each cut's neighbours, half on either side (the
    mean of 4 theta on the circle; theta (n,) rad)."""
    z = np.pad(np.exp(4j * theta), half, mode="edge")
    kernel = np.ones(2 * half + 1)
    kernel[half] = 0.0
    return np.angle(np.convolve(z, kernel, "valid")) / 4.0


def _ptp(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """The extent of x (m,) over each cut's run bounds[s]:bounds[s + 1] -> (n_sec,), 0 when
    empty."""
    return _per_cut(np.maximum, x, bounds, 0.0) - _per_cut(np.minimum, x, bounds, 0.0)


def _resting(
    x: np.ndarray, y: np.ndarray, ss: np.ndarray, gap: np.ndarray, bounds: np.ndarray
) -> np.ndarray:
    """(n_sec,) bool: the cuts (points x outward, y lateral (m,) mm, in cuts ss (m,) sorted,
    cut s the run bounds[s]:bounds[s + 1], gap (n_sec,) mm) whose side at their largest x holds
    no spike, as its outermost band (the points within BAND_MM of it) shows: it spans WIDE_MM
    without a gap over gap (a face), or it reaches within INSIDE_MM of an end of the cut's
    lateral extent (no spike's tip)."""
    n_sec = len(gap)
    top = _per_cut(np.maximum, x, bounds, -np.inf)
    lo, hi = _per_cut(np.minimum, y, bounds, np.inf), _per_cut(np.maximum, y, bounds, -np.inf)
    band = np.flatnonzero(x >= top[ss] - BAND_MM)
    g, yb = ss[band], y[band]
    o = np.lexsort((yb, g))
    g, yb = g[o], yb[o]
    # runs: consecutive lateral positions of one cut closer than its gap
    first = np.flatnonzero(np.r_[True, (g[1:] != g[:-1]) | (np.diff(yb) > gap[g[1:]])])
    length = np.maximum.reduceat(yb, first) - yb[first]
    out = np.zeros(n_sec, bool)
    out[g[first][length >= WIDE_MM]] = True
    out[g[(yb < lo[g] + INSIDE_MM) | (yb > hi[g] - INSIDE_MM)]] = True
    return out


def _peel_to_face(
    x: np.ndarray,
    y: np.ndarray,
    gap: np.ndarray,
    bounds: np.ndarray,
    which: np.ndarray,
    cut: np.ndarray,
) -> np.ndarray:
    """(p,) bool: of the sides not at rest (:func:`_resting`; cut ``cut`` (p,) along direction
    ``which`` (p,): points x[which] outward, y[which] lateral, x and y (d, m) mm, cut s the run
    bounds[s]:bounds[s + 1], gap (n_sec,) mm), those whose peeling as :func:`_protrusion` peels
    them comes down to a face in their bands 2 to PEELED or is not decided by then: the only
    ones it can find a spike on (the others end on the side's end seen edge-on or past
    REACH_MM, with none). The same bands and the same tests, all sides at once."""
    if not len(cut):
        return np.zeros(0, bool)
    count = bounds[cut + 1] - bounds[cut]
    start = np.concatenate(([0], np.cumsum(count)[:-1])).astype(int)
    side = np.repeat(np.arange(len(cut)), count)
    at = (which[side], bounds[cut][side] + np.arange(len(side)) - start[side])
    xs, ys, gap = x[at], y[at], gap[cut]
    top = np.maximum.reduceat(xs, start)  # count >= 10
    lo, hi = np.minimum.reduceat(ys, start), np.maximum.reduceat(ys, start)
    # band by band, as _protrusion peels (its points sorted by x descending): a band holds the
    # points left from the highest one left down to BAND_MM below it
    # the outermost band decides none of them (they are not at rest: its tests are _resting's)
    above, live, out = top - BAND_MM, np.arange(len(cut)), np.zeros(len(cut), bool)
    for _ in range(1, PEELED):
        left = xs < above[side]
        highest = np.maximum.reduceat(np.where(left, xs, -np.inf), start)
        live = live[highest[live] > -np.inf]  # a point left
        live = live[top[live] - highest[live] <= REACH_MM]
        if not len(live):
            return out
        level = np.full(len(cut), np.inf)
        level[live] = highest[live] - BAND_MM
        band = np.flatnonzero(left & (xs >= level[side]))
        wide, low, high = _wide_bands(ys[band], side[band], gap[live])
        edge = (low < lo[live] + INSIDE_MM) | (high > hi[live] - INSIDE_MM)
        out[live] = wide
        above[live] = level[live]
        live = live[~(wide | edge)]
    out[live] = True  # left to _protrusion
    return out


def _wide_bands(
    y: np.ndarray, band: np.ndarray, gap: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the bands (points y (k,) mm in bands band (k,), ascending, p of them; gap (p,) mm):
    whether each spans WIDE_MM without a gap over its gap (as :func:`_protrusion` tells, with
    :func:`_run_mm`) (p,) bool, and each one's least and largest y (p,) mm."""
    first = np.flatnonzero(np.r_[True, band[1:] != band[:-1]])
    low, high = np.minimum.reduceat(y, first), np.maximum.reduceat(y, first)
    y = y[np.lexsort((y, band))]
    which = np.repeat(np.arange(len(first)), np.diff(np.r_[first, len(band)]))
    run = np.flatnonzero(np.r_[True, (band[1:] != band[:-1]) | (np.diff(y) > gap[which[1:]])])
    length = np.maximum.reduceat(y, run) - y[run]
    longest = np.maximum.reduceat(length, np.flatnonzero(np.r_[True, np.diff(band[run]) != 0]))
    return (high - low >= WIDE_MM) & (longest >= WIDE_MM), low, high


def _per_cut(ufunc: np.ufunc, x: np.ndarray, bounds: np.ndarray, empty: float) -> np.ndarray:
    """``ufunc.reduce`` (np.maximum, np.minimum) of x (m,) over each cut's run bounds[s]:bounds[s
    + 1] -> (n_sec,), ``empty`` for a cut without points."""
    out = np.full(len(bounds) - 1, empty)
    full = np.flatnonzero(np.diff(bounds) > 0)
    if len(full):
        out[full] = ufunc.reduceat(x, bounds[full])
    return out


def _protrusion(x: np.ndarray, y: np.ndarray, gap_mm: float) -> np.ndarray:
    """(k,) bool: the points of one cut beyond the side at its largest x (k,) mm that stand out
    of a face as a spike (lateral coordinate y (k,) mm; a face's points lie closer than gap_mm):
    peeled a band at a time down to a face, they lie along a line within 45 deg of the side's
    normal (a face oblique to the side, peeled so, lies across it). None when the side rests
    on a face, or on a narrow support at the end of the cut's lateral extent."""
    order = np.argsort(-x, kind="stable")
    down = -x[order]  # (x from the largest down, negated: ascending for searchsorted)
    xs, ys = -down, y[order]
    lo, hi = float(ys.min()), float(ys.max())
    none = np.zeros(len(x), bool)
    k, n = 0, len(xs)
    while k < n and xs[0] - xs[k] <= REACH_MM:
        j = int(down.searchsorted(-(xs[k] - BAND_MM), side="right"))
        band = ys[k:j]
        low, high = band.min(), band.max()
        if high - low >= WIDE_MM and _run_mm(band, gap_mm) >= WIDE_MM:
            if k == 0 or not _along_normal(xs[:k], ys[:k]):
                return none
            # and the spike's foot: above the face, in the band, below the spike
            level = float(np.median(xs[k:j]))
            below = (ys >= ys[:k].min() - gap_mm) & (ys <= ys[:k].max() + gap_mm)
            out = none.copy()
            out[order[: max(k, 1)]] = True
            out[order[k:j][(xs[k:j] > level + FOOT_MM) & below[k:j]]] = True
            return out
        if low < lo + INSIDE_MM or high > hi - INSIDE_MM:
            return none  # the side's end seen edge-on (a flank, an arc, a strip): no spike
        k = j
    return none


def _along_normal(x: np.ndarray, y: np.ndarray) -> bool:
    """Whether the points (x (k,), y (k,) mm) lie along a line within 45 deg of the x axis, to
    within BAND_MM: a spike, not a face."""
    if len(x) < 3 or np.ptp(x) < 1e-9:
        return len(x) < 3
    slope, icpt = np.polyfit(x, y, 1)
    return bool(abs(slope) <= 1.0 and np.max(np.abs(y - (slope * x + icpt))) <= BAND_MM)


def _run_mm(y: np.ndarray, gap_mm: float) -> float:
    """The longest stretch (mm) of the lateral positions y (k,) without a gap over gap_mm."""
    ys = np.sort(y)
    breaks = np.flatnonzero(np.diff(ys) > gap_mm)
    if len(breaks) == 0:
        return float(ys[-1] - ys[0])
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [len(ys) - 1]))
    return float((ys[ends] - ys[starts]).max())

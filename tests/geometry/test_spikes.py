"""A scanner's spikes in a cut: what holds a box's side (issue 9: the box passes' course of a
one-sided 3-D part lay up to 0.8 mm off the wire at a spiked tight bend, and the part was read
with a fifth bend). Truth: the section the samples are drawn on, the spike drawn apart."""

from __future__ import annotations

import math

import numpy as np

from geometry import accuracy, artifacts, io
from geometry.centerline import BOX_SLAB_MM
from geometry.cuts import cut
from geometry.graph_guess import initial_guess
from geometry.section import box_poses
from geometry.spikes import (
    BAND_MM,
    GAP_MM,
    INSIDE_MM,
    WIDE_MM,
    _neighbours_axes,
    _peel_to_face,
    _protrusion,
    _resting,
    spike_free_boxes,
    spike_points,
)
from geometry.wire import rounded_rectangle

HW, HH, R = 2.35, 1.28, 0.8  # the coated paper wire's half sizes and edge radius, mm


def _seen_from_above(rng: np.random.Generator, theta: float) -> np.ndarray:
    """One cut's samples (k, 2) mm, as a box pass sees them (about 100): the section's upper
    flat, its arcs and one flank down to its lower arc (an L seen from above), noise 0.01 mm,
    turned by theta rad."""
    poly = rounded_rectangle(
        {"width_mm": 2 * HW, "height_mm": 2 * HH, "edge_radius_mm": R},
        segments_per_corner=16,
        spacing_mm=0.1,
    )
    seen = poly[(poly[:, 1] > 0.0) | ((poly[:, 0] > 0.0) & (poly[:, 1] > -HH + 0.3))]
    pts = seen + rng.normal(0.0, 0.01, seen.shape)
    c, s = math.cos(theta), math.sin(theta)
    return pts @ np.array([[c, s], [-s, c]])


def _spike(at_mm: float, length_mm: float, theta: float, n: int = 25) -> np.ndarray:
    """A spike's samples (n, 2) mm: a line out of the upper flat at x = at_mm, up to
    length_mm above it, turned by theta rad."""
    line = np.c_[np.full(n, at_mm), HH + np.linspace(0.02, length_mm, n)]
    c, s = math.cos(theta), math.sin(theta)
    return line @ np.array([[c, s], [-s, c]])


def test_a_spike_out_of_a_face_is_found_and_the_box_comes_back_to_the_face():
    """Seven cuts along a leg seen from above (an L: one flat and one flank); a 1.5 mm spike out
    of the middle one's flat holds its box's upper side (and turns it); the spike's samples
    more than 0.2 mm off the flat are found, none of the L's, and the box without them is the
    L's (center within 0.05 mm, against 0.5 with the spike)."""
    rng = np.random.default_rng(5)
    theta = 0.3
    cuts = [_seen_from_above(rng, theta) for _ in range(7)]
    spike = _spike(-0.9, 1.5, theta)
    spiked = np.concatenate([cuts[3], spike])
    uv = np.concatenate(cuts[:3] + [spiked] + cuts[4:])
    sec = np.repeat(
        np.arange(7), [len(c) for c in cuts[:3]] + [len(spiked)] + [len(c) for c in cuts[4:]]
    )
    found = spike_points(uv, sec, 7)
    mine = sec == 3
    off_flat = np.linspace(0.02, 1.5, len(spike)) > 0.2
    assert found[mine][len(cuts[3]) :][off_flat].all()
    assert not found[mine][: len(cuts[3])].any() and not found[~mine].any()
    one = np.zeros(len(spiked), int)
    clean = box_poses(cuts[3], np.zeros(len(cuts[3]), int), 1)[0]
    cleaned = box_poses(spiked[~found[mine]], one[~found[mine]], 1)[0]
    assert np.linalg.norm(box_poses(spiked, one, 1)[0] - clean) > 0.5  # what the spike did
    assert np.linalg.norm(cleaned - clean) < 0.05


def test_a_section_without_spikes_keeps_every_sample():
    """The L itself: its flank's free end (seen edge-on by the box's lower side) and its arcs
    are no spikes, in any pose; nor is a whole section's contour."""
    rng = np.random.default_rng(8)
    for theta in np.linspace(0.0, math.pi, 7):
        section = _seen_from_above(rng, float(theta))
        sec = np.zeros(len(section), int)
        assert not spike_points(section, sec, 1).any()
    poly = rounded_rectangle(
        {"width_mm": 2 * HW, "height_mm": 2 * HH, "edge_radius_mm": R}, spacing_mm=0.1
    )
    whole = poly + rng.normal(0.0, 0.01, poly.shape)
    sec = np.zeros(len(whole), int)
    assert not spike_points(whole, sec, 1).any()


def _resting_loop(x, y, ss, gap):
    """What :func:`geometry.spikes._resting` says, one cut at a time (the straightforward form)."""
    out = np.zeros(len(gap), bool)
    for s in np.unique(ss):
        xs, ys = x[ss == s], y[ss == s]
        band = np.sort(ys[xs >= xs.max() - BAND_MM])
        runs = np.split(band, np.flatnonzero(np.diff(band) > gap[s]) + 1)
        wide = max(r[-1] - r[0] for r in runs) >= WIDE_MM
        edge = (band < ys.min() + INSIDE_MM) | (band > ys.max() - INSIDE_MM)
        out[s] = wide or bool(edge.any())
    return out


def test_the_batched_forms_equal_the_straightforward_ones_on_a_spiked_scan():
    """On a scan of an independent generator (geometry.scanner: spikes thrown along the
    normals, noise, holes), cleaned and cut as the first box pass cuts it: the spike-free boxes are the
    boxes of the points that are no spikes, bit for bit (only the spiked cuts boxed again), and
    the sides at rest are those a loop over the cuts finds."""
    els, wire = accuracy.CASES["paper_3x60"]
    scan = artifacts.make_scan(els, wire, artifacts.ARTIFACTS["spikes"], seed=2, point_cloud=True)
    points = io.point_budget(io.keep_largest_component(scan.result.points))  # as analyzed
    index = np.random.default_rng(12345).permutation(len(points))[:20_000]
    c = cut(points, index, initial_guess(points), 2.0, 6.0, BOX_SLAB_MM, curved=False)
    keep, boxes = spike_free_boxes(c.uv, c.sec, c.n_sec)
    assert 0 < (~keep).sum() < 0.05 * len(keep)  # spikes found, the faces kept
    assert np.array_equal(keep, ~spike_points(c.uv, c.sec, c.n_sec))
    for got, want in zip(boxes, box_poses(c.uv[keep], c.sec[keep], c.n_sec)):
        assert np.array_equal(got, want)
    bounds = np.searchsorted(c.sec, np.arange(c.n_sec + 1))
    gap = np.full(c.n_sec, 0.12)
    for x, y in ((c.uv[:, 0], c.uv[:, 1]), (-c.uv[:, 1], c.uv[:, 0])):
        assert np.array_equal(_resting(x, y, c.sec, gap, bounds), _resting_loop(x, y, c.sec, gap))


def test_the_sides_peeled_at_once_keep_every_side_a_spike_holds():
    """Nine cuts of a leg seen from above (an L), one with a 1.5 mm spike out of its flat (its
    face reached past the bands peeled at once), one with a 0.15 mm one (reached at once), one
    turned by 20 deg from its neighbours (looked at along their axes, its faces lie oblique to
    the sides), one a whole section: of every side along both axes, those at rest and the ones
    not at rest that :func:`geometry.spikes._peel_to_face` passes over are ones
    :func:`_protrusion` finds no spike on; the spiked sides are passed on and found, and most
    sides are passed over."""
    rng = np.random.default_rng(21)
    theta = 0.3
    cuts = [_seen_from_above(rng, theta) for _ in range(9)]
    cuts[4] = np.concatenate([cuts[4], _spike(-0.9, 1.5, theta)])
    cuts[7] = np.concatenate([cuts[7], _spike(0.5, 0.15, theta, n=4)])
    cuts[6] = _seen_from_above(rng, theta + math.radians(20.0))
    poly = rounded_rectangle(
        {"width_mm": 2 * HW, "height_mm": 2 * HH, "edge_radius_mm": R}, spacing_mm=0.1
    )
    cuts[1] = poly + rng.normal(0.0, 0.01, poly.shape)
    uv = np.concatenate(cuts)
    sec = np.repeat(np.arange(len(cuts)), [len(c) for c in cuts])
    bounds = np.searchsorted(sec, np.arange(len(cuts) + 1))
    box_theta = box_poses(uv, sec, len(cuts))[1]
    x, y = [], []
    for axes in (box_theta, _neighbours_axes(box_theta)):
        c, sn = np.cos(axes)[sec], np.sin(axes)[sec]
        a, b = uv[:, 0] * c + uv[:, 1] * sn, -uv[:, 0] * sn + uv[:, 1] * c
        x += [a, -a, b, -b]
        y += [b, b, a, a]
    gap = np.full(len(cuts), GAP_MM)
    which, cut = np.divmod(np.arange(8 * len(cuts)), len(cuts))
    rest = np.stack([_resting(xd, yd, sec, gap, bounds) for xd, yd in zip(x, y)])[which, cut]
    held = np.zeros(len(cut), bool)
    held[~rest] = _peel_to_face(np.stack(x), np.stack(y), gap, bounds, which[~rest], cut[~rest])
    found = np.array(
        [
            _protrusion(
                x[d][bounds[s] : bounds[s + 1]], y[d][bounds[s] : bounds[s + 1]], GAP_MM
            ).any()
            for d, s in zip(which, cut)
        ]
    )
    assert not (found & (rest | ~held)).any()  # no spike passed over
    spiked = (cut == 4) | (cut == 7)
    assert found[cut == 4].any() and found[cut == 7].any() and not found[~spiked].any()
    assert not found[(cut == 6) & (which >= 4)].any()  # the oblique faces: no spike
    assert held.sum() < 0.5 * len(held)

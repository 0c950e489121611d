"""A leg's end and a straight's small wiggles: what a spike on an end face and micrometre noise
on a straight must not do (issue 9: a mesh's spike threw a leg 0.5 mm long; a straight's noisy
tangents made a 2 deg bend on a stripped end).

Truth: the end face and the straight line the samples are drawn on.
"""

from __future__ import annotations

import numpy as np

from geometry import segment
from geometry.leg_ends import end_position

HW, HH, R = 2.35, 1.28, 0.8  # the coated paper wire's half sizes and edge radius, mm


def _leg_end_samples(rng: np.random.Generator, end_mm: float = 0.0) -> np.ndarray:
    """Samples (n, 3) mm of a leg along +x ending at x = end_mm: its four sides over the last
    10 mm and its end face, noise 0.01 mm."""
    sides = []
    for _ in range(4):
        x = rng.uniform(end_mm - 10.0, end_mm, 3000)
        sides.append(np.c_[x, rng.uniform(-HW, HW, 3000), np.full(3000, HH)])
        sides.append(np.c_[x, np.full(3000, HW), rng.uniform(-HH, HH, 3000)])
    face = np.c_[np.full(4000, end_mm), rng.uniform(-HW, HW, 4000), rng.uniform(-HH, HH, 4000)]
    side = np.concatenate(sides)
    side[:, 1:] *= rng.choice([-1.0, 1.0], (len(side), 2))
    pts = np.concatenate([side, face])
    return pts + rng.normal(0.0, 0.01, pts.shape)


def test_a_spike_on_the_end_face_does_not_lengthen_the_leg():
    """Two spikes on the end face, each a cone of 80 samples up to 1.4 mm beyond the end (what a
    coarse end cap's faces around a thrown vertex give), move the end by less than 0.02 mm."""
    rng = np.random.default_rng(3)
    pts = _leg_end_samples(rng)
    cones = []
    for tip_mm, at in ((1.4, (0.8, -1.1)), (1.1, (-0.8, -0.4))):
        u = rng.random(80)
        spread = (1.0 - u)[:, None] * rng.uniform(-0.6, 0.6, (80, 2))
        cones.append(np.c_[tip_mm * u, np.array(at) + spread])
    with_spikes = np.concatenate([pts] + cones)
    d, anchor = np.array([1.0, 0.0, 0.0]), np.array([-5.0, 0.0, 0.0])
    aw = np.array([0.0, 1.0, 0.0])
    for cells_reach in (False, True):  # a pass's course, the finished centerline
        clean = end_position(pts, anchor, d, 4.0, aw, (HW, HH, R), cells_reach)
        spiked = end_position(with_spikes, anchor, d, 4.0, aw, (HW, HH, R), cells_reach)
        assert clean is not None and spiked is not None
        assert abs(clean - 5.0) < 0.01
        assert abs(spiked - 5.0) < 0.02, spiked


def test_four_spikes_over_a_third_of_the_cells_do_not_lengthen_the_finished_end():
    """Four spikes on the end face, cones of 80 samples up to 0.9 to 1.2 mm beyond it, reach
    past it in 34 % of the section's lateral cells (as on a realistic scan's end, 5.00 x 2.00
    torsion seed 4: 23 %): as far as a fifth of the cells reach is on a spike's flank, 0.37 mm
    beyond the end; the end face's sheet below it places the finished centerline's end within
    0.02 mm."""
    rng = np.random.default_rng(0)
    pts = _leg_end_samples(rng)
    cones = []
    for tip_mm, at in (
        (1.2, (1.2, 0.5)),
        (1.0, (-1.2, -0.5)),
        (1.1, (0.0, 0.6)),
        (0.9, (1.3, -0.7)),
    ):
        u = rng.random(80)
        spread = (1.0 - u)[:, None] * rng.uniform(-0.6, 0.6, (80, 2))
        cones.append(np.c_[tip_mm * u, np.array(at) + spread])
    d, anchor, aw = np.array([1.0, 0.0, 0.0]), np.array([-5.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    end = end_position(np.concatenate([pts] + cones), anchor, d, 4.0, aw, (HW, HH, R), True)
    assert end is not None and abs(end - 5.0) < 0.02, end


def test_a_leg_seen_from_above_ends_where_its_surface_ends():
    """A leg seen from above (its lower flat never seen) whose last 2 mm show one flank and a
    part of the upper flat (a hole there, the end face cut away): most of its lateral cells
    end early, yet the finished centerline's end is where the surface seen ends (within
    0.05 mm; their median read it 1.1 mm short)."""
    rng = np.random.default_rng(11)
    pts = _leg_end_samples(rng)
    x, y, z = pts.T
    seen = (z > -HH + 0.05) & (x < -0.1)  # no lower flat nor end face: the surface ends at -0.1
    early = (x > -2.0) & ((y < -HW + 0.05) | ((z > HH - 0.05) & (y < 0.6)))
    d, anchor = np.array([1.0, 0.0, 0.0]), np.array([-5.0, 0.0, 0.0])
    aw = np.array([0.0, 1.0, 0.0])
    end = end_position(pts[seen & ~early], anchor, d, 4.0, aw, (HW, HH, R), cells_reach=True)
    assert end is not None
    assert abs(end - 4.9) < 0.05, end


class _Line:
    """A straight centerline with micrometre wiggles, as the section passes leave one."""

    def __init__(self, rng: np.random.Generator, length_mm: float = 60.0, step_mm: float = 0.25):
        s = np.arange(0.0, length_mm, step_mm)
        wiggle = 0.005 * rng.standard_normal((len(s), 2))
        self.points_mm = np.c_[s, wiggle]
        self.arc_mm = s
        d = np.gradient(self.points_mm, step_mm, axis=0)
        self.tangents = d / np.linalg.norm(d, axis=1, keepdims=True)
        self.curvature = np.gradient(self.tangents, step_mm, axis=0)
        self.valid = np.ones(len(s), bool)


def test_micrometre_noise_on_a_straight_turns_no_bend():
    """Tangents turned by a degree or two by 5 um of noise are no bend: the course before and
    after a curvature region is taken from 2 mm chords."""
    rng = np.random.default_rng(7)
    line = _Line(rng)
    tangent_turns = [segment._turn_deg(line, i, i + 5) for i in range(10, len(line.arc_mm) - 20, 5)]
    assert max(tangent_turns) > segment.MIN_BEND_DEG  # the noise alone would make bends
    hi = len(line.arc_mm) - 1
    chord_turns = [
        segment._net_turn_deg(line, i, i + 5, 0, hi) for i in range(10, len(line.arc_mm) - 20, 5)
    ]
    assert max(chord_turns) < 0.5 * segment.MIN_BEND_DEG


def test_a_sparse_leg_whose_cells_end_early_is_not_read_short():
    """A cloud's leg seen from above, no end face, its surface sparse (a few hundred samples a
    side) and 60 % of its lateral cells ending 0.5 to 8 mm early (holes, faces no view sees):
    under 40 % of the cells reach past any band below the end, but no band is a sheet; the end
    is where the surface ends (within 0.05 mm; counting the sides above a band into its sheet
    read it 0.5 mm short here, and the realistic profile's 4.50 x 2.36 3-D part's last leg 0.37
    mm short, cloud, seed 413)."""
    rng = np.random.default_rng(5)
    sides = []
    for _ in range(2):
        x = rng.uniform(-10.0, 0.0, 900)
        sides.append(np.c_[x, rng.uniform(-HW, HW, 900), np.full(900, HH)])
        sides.append(np.c_[x, np.full(900, HW), rng.uniform(-HH, HH, 900)])
    pts = np.concatenate(sides)
    pts += rng.normal(0.0, 0.01, pts.shape)
    cell = np.floor(pts[:, 1:] / 0.4).astype(int)
    keys, inv = np.unique(cell[:, 0] * 1000 + cell[:, 1], return_inverse=True)
    early = rng.permutation(len(keys)) < round(0.6 * len(keys))
    stop = np.where(early, -rng.uniform(0.5, 8.0, len(keys)), 0.0)
    pts = pts[pts[:, 0] < stop[inv.ravel()]]
    d, anchor = np.array([1.0, 0.0, 0.0]), np.array([-5.0, 0.0, 0.0])
    aw = np.array([0.0, 1.0, 0.0])
    end = end_position(pts, anchor, d, 4.0, aw, (HW, HH, R), cells_reach=True)
    assert end is not None
    assert abs(end - 5.0) < 0.05, end

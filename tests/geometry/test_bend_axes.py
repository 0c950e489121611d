"""A bend's section axes by the course (geometry.bend_axes): the bend's own binormal, the
straights' width axis choosing which of its two axes is the width, a keystone's shape carried
through quarter turns of its frame, and a near-square section's stations a quarter off by the
sizes of the faces they see whole.

Truth: the courses are drawn here from circles and lines (not from the passes' cuts), the
quarter turns checked against the keystone distance of the same points in both frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from geometry.bend_axes import (
    KEEP_DEG,
    VOTE_MM,
    continuous_angles,
    quarter_off,
    quarter_turns,
    section_angles,
)
from geometry.curve import derivatives, transport_frame
from geometry.keystone import frame_points, keystone_distance

SPACING_MM = 0.25


def _course(angle_deg: float = 60.0, rho_mm: float = 5.5, out_of_plane: bool = False):
    """A line, an arc of angle_deg about the z axis (or, out_of_plane, about the y axis) and a
    line: samples (n, 3) mm SPACING_MM apart, their tangents, turning (n, 3) 1/mm (the exact
    curvature) and transport frame."""
    s = np.arange(0.0, 30.0, SPACING_MM)
    arc = np.radians(angle_deg) * rho_mm
    pts = []
    for si in np.r_[s, 30.0 + np.arange(0.0, arc, SPACING_MM), 30.0 + arc + s]:
        if si < 30.0:
            p = np.array([si, 0.0, 0.0])
        elif si < 30.0 + arc:
            phi = (si - 30.0) / rho_mm
            p = np.array([30.0 + rho_mm * np.sin(phi), rho_mm * (1 - np.cos(phi)), 0.0])
        else:
            phi = arc / rho_mm
            end = np.array([30.0 + rho_mm * np.sin(phi), rho_mm * (1 - np.cos(phi)), 0.0])
            p = end + (si - 30.0 - arc) * np.array([np.cos(phi), np.sin(phi), 0.0])
        pts.append(p)
    pts = np.array(pts)
    if out_of_plane:
        pts = pts[:, [0, 2, 1]]
    t, k = derivatives(pts, SPACING_MM)
    e1, e2 = transport_frame(t)
    return t, k, e1, e2


@pytest.mark.parametrize("out_of_plane", [False, True])
@pytest.mark.parametrize("straights_deg", [0.0, 6.0, 90.0, 176.0])
def test_a_bend_takes_its_own_axis_on_the_straights_quarter(out_of_plane, straights_deg):
    """The straights' stations lie at straights_deg (+-3 deg of fitting noise; the bend turns
    about the axis at 0 deg), the bend's stations anywhere (a near-square section fitted turned
    by a quarter, or by 40 deg): each bend station comes out along the bend's axis or across it,
    whichever the straights are nearer, exactly where it was fitted farther off than KEEP_DEG;
    a station nearer keeps its own fit."""
    t, k, e1, e2 = _course(out_of_plane=out_of_plane)
    rng = np.random.default_rng(1)
    n = len(t)
    kappa = np.linalg.norm(k, axis=1)
    bent = kappa > 0.03
    theta = np.radians(straights_deg + rng.normal(0.0, 3.0, n))
    theta[bent] = rng.uniform(-np.pi, np.pi, bent.sum())  # the bend's stations misfitted
    out = section_angles(k, t, e1, e2, theta, np.ones(n, bool), SPACING_MM)
    b = np.cross(t, k) / np.maximum(kappa, 1e-12)[:, None]
    a_w = np.cos(out)[:, None] * e1 + np.sin(out)[:, None] * e2
    # the straights' width axis, carried along the transport frame, meets b at the bend or
    # stands across it (the straight lies in the plane z = 0, or y = 0)
    ref = np.cos(np.radians(straights_deg)) * e1[0] + np.sin(np.radians(straights_deg)) * e2[0]
    h_bend = abs(np.dot(ref, b[bent][len(b[bent]) // 2])) > np.sqrt(0.5)
    off_deg = np.degrees(np.arccos(np.clip(np.abs(np.sum(a_w * b, 1)), 0.0, 1.0)))[bent]
    off_deg = off_deg if h_bend else 90.0 - off_deg
    kept = out[bent] == theta[bent]
    assert kept.mean() < 0.3 and off_deg[~kept].max() < 1.0 and off_deg[kept].max() < KEEP_DEG
    # the straights keep their own angles (those off by more than KEEP_DEG: on their line)
    straight = (out[~bent] - np.radians(straights_deg) + np.pi / 2) % np.pi - np.pi / 2
    assert np.abs(straight).max() < np.radians(KEEP_DEG)


def test_a_wobble_and_a_legs_end_keep_their_angles():
    """A course that turns and turns back (a rough course's wobble) or hooks at its end is no
    bend: its stations keep their angles, whatever they are."""
    n = 200
    s = np.arange(n) * SPACING_MM
    y = np.where(np.abs(s - 20.0) < 2.0, 0.05 * np.cos(np.pi * (s - 20.0) / 2.0) ** 2, 0.0)
    y = y + np.where(s > 47.0, 0.3 * (s - 47.0) ** 2, 0.0)  # the end hooks
    pts = np.stack([s, y, np.zeros(n)], 1)
    t, k = derivatives(pts, SPACING_MM)
    e1, e2 = transport_frame(t)
    bent = np.linalg.norm(k, axis=1) > 0.03
    assert bent[:100].any() and bent[150:].any()  # both turn more than a bend's threshold
    rng = np.random.default_rng(2)
    theta = np.where(bent, rng.uniform(-np.pi, np.pi, n), 0.3 + rng.normal(0.0, 0.02, n))
    out = section_angles(k, t, e1, e2, theta, np.ones(n, bool), SPACING_MM)
    assert np.array_equal(out, theta)


def test_a_straights_stations_take_the_quarter_most_of_them_fit():
    """Along a straight that twists by 90 deg over 12 mm (a torsion), a third of the stations
    fitted a quarter off (and some by a half turn, the same axis), and every one of them by up
    to 2 deg: all come out on the twisting line (the flipped ones turned onto it, the others
    kept)."""
    n = 160
    s = np.arange(n) * SPACING_MM
    t = np.tile([1.0, 0.0, 0.0], (n, 1))
    e1, e2 = transport_frame(t)
    rng = np.random.default_rng(4)
    truth = 0.2 + np.radians(90.0) * np.clip((s - 14.0) / 12.0, 0.0, 1.0)
    noise = rng.uniform(-1.0, 1.0, n) * np.radians(2.0)
    flip = rng.random(n) < 0.33
    theta = truth + noise + np.where(flip, np.pi / 2, 0.0) + np.pi * rng.integers(0, 2, n)
    out = section_angles(np.zeros((n, 3)), t, e1, e2, theta, np.ones(n, bool), SPACING_MM)
    dev = (out - truth + np.pi / 2) % np.pi - np.pi / 2
    assert np.abs(dev).max() < np.radians(2.0)
    assert np.array_equal(out[~flip], theta[~flip])


@pytest.mark.parametrize("side", ["before", "after"])
def test_a_torsion_the_scan_does_not_see_keeps_each_sides_quarter(side):
    """A straight twisting by 90 deg over 12 mm whose torsion no station sees (the views missed
    it), one side of it longer than the other, a few stations fitted a quarter off: each side
    keeps its own quarter. Its angles mod 90 deg cannot show the torsion, and one vote over the
    whole straight put the shorter side a quarter off."""
    n = 200
    s = np.arange(n) * SPACING_MM
    t = np.tile([1.0, 0.0, 0.0], (n, 1))
    e1, e2 = transport_frame(t)
    rng = np.random.default_rng(6)
    at = 14.0 if side == "before" else 24.0  # the shorter side before or after the torsion
    truth = 0.2 + np.radians(90.0) * np.clip((s - at) / 12.0, 0.0, 1.0)
    noise = rng.uniform(-1.0, 1.0, n) * np.radians(1.0)
    flip = rng.random(n) < 0.1
    theta = truth + noise + np.where(flip, np.pi / 2, 0.0)
    seen = (s < at) | (s > at + 12.0)
    out = section_angles(np.zeros((n, 3)), t, e1, e2, theta, seen, SPACING_MM)
    dev = (out - truth + np.pi / 2) % np.pi - np.pi / 2
    assert np.abs(dev[seen]).max() < np.radians(2.0)


def test_a_torsion_a_rough_course_turns_is_no_bend():
    """A course that turns by 8 deg where the section twists by 90 deg (a first pass's boxes
    in a torsion), its stations fitted along the twist: they keep their angles (carrying one
    straight's axis through it started the stations before the torsion 70 deg off), while a
    bend of 60 deg between the same straights still takes its axis."""
    for angle_deg, keeps in ((8.0, True), (60.0, False)):
        t, k, e1, e2 = _course(angle_deg=angle_deg, rho_mm=12.0)
        n = len(t)
        bent = np.linalg.norm(k, axis=1) > 0.03
        i0, i1 = np.flatnonzero(bent)[[0, -1]]
        ramp = np.clip((np.arange(n) - i0) / (i1 - i0), 0.0, 1.0)
        theta = 0.2 + np.radians(90.0) * ramp
        out = section_angles(k, t, e1, e2, theta, ~bent, SPACING_MM)
        assert np.array_equal(out[bent], theta[bent]) == keeps, angle_deg


def test_a_quarter_turned_frame_sees_the_same_keystone():
    """Points at their distances from a keystone in one frame are at the same distances from
    the quarter-turned shape in a frame turned by 90, 180 or 270 deg (and by 90 + 5 deg: the
    nearest whole quarter turns)."""
    rng = np.random.default_rng(3)
    shape = np.array([[1.7, 1.5, 0.06, -0.18]])
    uv = rng.uniform(-2.5, 2.5, (4000, 2))
    sec = np.zeros(len(uv), int)
    theta0 = np.array([0.4])
    q0 = frame_points(uv, np.zeros((1, 2)), theta0, sec)[0]
    d0 = keystone_distance(q0, shape, sec, 0.5, jacobian=False).sd
    for turn_deg in (90.0, 180.0, 270.0, -90.0):
        theta1 = theta0 + np.radians(turn_deg)
        turned = quarter_turns(theta0, theta1, shape)
        q1 = frame_points(uv, np.zeros((1, 2)), theta1, sec)[0]
        d1 = keystone_distance(q1, turned, sec, 0.5, jacobian=False).sd
        assert np.abs(d1 - d0).max() < 1e-9, turn_deg
    assert np.array_equal(quarter_turns(theta0, theta0 + np.radians(95.0), shape),
                          quarter_turns(theta0, theta0 + np.radians(90.0), shape))  # fmt: skip
    assert np.array_equal(quarter_turns(theta0, theta0 + 0.3, shape), shape)


@pytest.mark.parametrize("twist_deg", [0.0, 90.0, -180.0])
def test_stations_fitted_a_quarter_off_do_not_twist_the_section(twist_deg):
    """A section twisting by twist_deg over 12 mm (none for 0) in the middle of 60 mm, its
    angle known mod 180 deg (a random half turn at each sample) and, at two consecutive
    samples in a plain stretch and one in the ramp, fitted a quarter turn off (a near-square
    section): the continuous angle follows the twist within the noise, no half turn added."""
    rng = np.random.default_rng(3)
    s = np.arange(0.0, 60.0, SPACING_MM)
    true = np.radians(25.0 + twist_deg * np.clip((s - 24.0) / 12.0, 0.0, 1.0))
    theta = true + np.radians(rng.normal(0.0, 1.0, len(s))) + np.pi * rng.integers(0, 2, len(s))
    off = [int(10.0 / SPACING_MM), int(10.0 / SPACING_MM) + 1, int(30.0 / SPACING_MM)]
    theta[off] += np.array([1.0, -1.0, 1.0]) * 0.5 * np.pi
    got = continuous_angles(theta)
    err = got - true
    err -= np.pi * np.round(np.median(err) / np.pi)  # the section's sign is free
    assert np.max(np.abs(np.degrees(err))) < 5.0


@pytest.mark.parametrize("aspect, kept", [(2.5, True), (1.14, False)])
def test_a_torsion_unseen_over_a_long_gap_keeps_its_step(aspect, kept):
    """A 90 deg torsion over 12 mm whose middle 10.5 mm no station saw: the samples there take
    the nearest measured section's angle, so the angle steps by the twist hidden in the gap
    (82.5 deg, within 15 deg of a quarter) between two of them. A section 2.5 times wider than
    high (the 5.00 x 2.00 wire) does not fit a quarter off: the step stays and the twist reads
    90 deg (taken out, it read 0 and the part no torsion: independent scan generators, seed 15);
    a near-square one (3.20 x 2.80) keeps having such a step taken out."""
    s = np.arange(0.0, 60.0, SPACING_MM)
    true = np.radians(25.0 + 90.0 * np.clip((s - 24.0) / 12.0, 0.0, 1.0))
    valid = (s < 25.0) | (s > 35.5)
    seen = np.flatnonzero(valid)
    nearest = seen[np.abs(s[:, None] - s[seen][None, :]).argmin(axis=1)]
    got = continuous_angles(true[nearest], valid, SPACING_MM, aspect)
    twist_deg = np.degrees(got[-1] - got[0])
    assert abs(twist_deg - (90.0 if kept else 0.0)) < 1.0, twist_deg


#: the 3.20 x 2.80 wire's section as scanned (coating 0.1 mm), half sizes, mm
NEAR_SQUARE = (1.7, 1.5)


def _stations_seen_from_above(rng, n: int, half_mm: tuple[float, float]):
    """n stations SPACING_MM apart that see their flanks whole and one flat (a view from
    above), the flanks' half size measured as half_mm[0] with 0.01 mm of noise: half sizes (n,
    2) mm (the flats' the prior's), whole (n, 2) bool, arc (n,) mm."""
    half = np.tile(np.array(half_mm, float), (n, 1))
    half[:, 0] += rng.normal(0.0, 0.01, n)
    whole = np.tile([True, False], (n, 1))
    return half, whole, np.arange(n) * SPACING_MM


def test_a_near_square_stretch_whose_flanks_measure_the_height_is_a_quarter_off():
    """40 mm of a near-square wire whose stations see their flanks whole; over 10 mm of it the
    frames lie a quarter off (the pair they call the flanks measures the half height), and in
    its inner 8 mm every fifth station sees no pair whole: the stretch flags (its one-sided
    stations with it), the rest does not, nor does any station of a section 1.9 times wider
    than high whose flanks measure the other half size."""
    rng = np.random.default_rng(5)
    half, whole, arc = _stations_seen_from_above(rng, 160, NEAR_SQUARE)
    off = (arc >= 15.0) & (arc < 25.0)
    half[off, 0] = NEAR_SQUARE[1] + rng.normal(0.0, 0.01, off.sum())
    one_sided = (arc >= 16.0) & (arc < 24.0) & (np.arange(len(arc)) % 5 == 2)
    whole[one_sided] = False
    got = quarter_off(half, whole, arc, NEAR_SQUARE, np.zeros(len(arc), bool))
    assert np.array_equal(got, off)
    wide = (2.35, 1.28)
    half_w, whole_w, _ = _stations_seen_from_above(rng, 160, wide[::-1])
    assert not quarter_off(half_w, whole_w, arc, wide, np.zeros(len(arc), bool)).any()


def test_stations_that_measure_both_sizes_shrunk_or_are_spared_do_not_flag():
    """A near-square wire's stations whose flanks measure the half height: where they also see
    their flats whole and those measure the half height less the same 0.2 mm (a stripped end:
    both sizes shrink by the coating) they tell nothing (they follow tellers within VOTE_MM);
    where the flats measure the half width (a quarter off) they flag, unless spared."""
    rng = np.random.default_rng(6)
    hw, hh = NEAR_SQUARE
    half, whole, arc = _stations_seen_from_above(rng, 80, (hh, hh))
    whole[:, 1] = True
    half[:, 1] = np.where(arc < 10.0, hh - (hw - hh), hw)
    spared = arc >= 15.0
    got = quarter_off(half, whole, arc, NEAR_SQUARE, spared)
    assert np.array_equal(got, (arc >= 10.0 - VOTE_MM) & ~spared)

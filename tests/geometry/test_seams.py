"""A straight's line through a registration seam (geometry.seams): the seam's step taken out,
its direction kept; a straight without one left as it is.

Truth: centerline points drawn here on a known line, stepped where a view changes.
"""

from __future__ import annotations

import warnings

import numpy as np

from geometry.elements import fit_line_robust
from geometry.seams import angle_se_rad, fit_straight, straight_line

DIRECTION = np.array([0.6, 0.64, 0.48])  # unit


def _straight(step_mm: np.ndarray, at_mm: float, seed: int) -> np.ndarray:
    """A 20 mm straight's centerline points (80, 3) mm, noise 0.004 mm, those past at_mm moved by
    step_mm (3,) (across the line)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 20.0, 80)
    pts = 10.0 + s[:, None] * DIRECTION + rng.normal(0.0, 0.004, (80, 3))
    return pts + (s > at_mm)[:, None] * step_mm


def _angle_deg(d: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(abs(float(d @ DIRECTION)), 1.0))))


def test_a_seams_step_does_not_tilt_the_line():
    """A step of 0.02 mm across the line 5 mm along it (the realistic scanner's seam at seed
    412) tilts the plain robust line by 0.06 deg or more; the line with steps is within 0.025
    deg (what the noise leaves of a line whose step is not known: 0.005 to 0.02 deg)."""
    across = np.cross(DIRECTION, [0.0, 0.0, 1.0])
    for seed in range(4):
        pts = _straight(0.02 * across / np.linalg.norm(across), 5.0, seed)
        assert _angle_deg(fit_line_robust(pts)[1]) > 0.05
        assert _angle_deg(fit_straight(pts)[1]) < 0.025


def test_a_straight_without_a_seam_keeps_its_line():
    """No step: the same line as the plain robust fit, for a few noise draws."""
    for seed in range(5):
        pts = _straight(np.zeros(3), 5.0, seed)
        c0, d0 = fit_line_robust(pts)
        c1, d1 = fit_straight(pts)
        assert np.allclose(c0, c1) and np.allclose(d0, d1)


def _z_scores(noise: np.ndarray, step_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Per noise draw (k, 80, 3) mm on the 20 mm straight (a step of step_mm across it at 5 mm):
    the line's direction error along one axis across it in its reported standard error, and
    that standard error (rad), of the draws whose step (if any) the line found."""
    across = np.cross(DIRECTION, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    s = np.linspace(0.0, 20.0, 80)
    z, se = [], []
    for e in noise:
        pts = 10.0 + s[:, None] * DIRECTION + e + (s > 5.0)[:, None] * step_mm * across
        line = straight_line(pts)
        if len(line.steps_mm) != (step_mm > 0.0):
            continue
        se.append(float(np.sqrt(across @ line.direction_cov @ across)))
        z.append(float(line.direction @ across) / se[-1])
    return np.array(z), np.array(se)


def test_a_lines_direction_se_is_what_its_noise_leaves():
    """Over 300 noise draws the direction's error across the line is its reported standard
    error's size (rms of their ratio within 0.85 to 1.25), for white noise and for noise whose
    neighbours share half their draw (lag-1 correlation 0.5, as neighbouring section centers
    share surface points: twice the white noise's slope variance)."""
    rng = np.random.default_rng(7)
    white = rng.normal(0.0, 0.004, (300, 81, 3))
    shared = (white[:, 1:] + white[:, :-1]) / np.sqrt(2.0)
    for noise in (white[:, :80], shared):
        z, _ = _z_scores(noise, 0.0)
        assert 0.85 < np.sqrt(np.mean(z * z)) < 1.25


def test_a_seams_step_widens_the_lines_se_and_it_still_covers_the_error():
    """A step of 0.02 mm at 5 mm, once found, is a free parameter of the line: the direction's
    standard error grows (by more than a tenth) and still is the error's size. (A step not
    found, 7 of these 300 draws, tilts the line by 0.07 deg, which no standard error says.)"""
    rng = np.random.default_rng(8)
    noise = rng.normal(0.0, 0.004, (300, 80, 3))
    z_plain, se_plain = _z_scores(noise, 0.0)
    z_step, se_step = _z_scores(noise, 0.02)
    assert np.median(se_step) > 1.1 * np.median(se_plain)
    assert 0.85 < np.sqrt(np.mean(z_step * z_step)) < 1.25


def test_an_angle_from_a_line_of_too_few_points_has_no_standard_error_and_no_warning():
    """A line fitted on too few points has an infinite direction covariance: the angle's standard
    error is None, said without computing with inf (inf times an axis' zero component is nan,
    a RuntimeWarning in the test run of a machine-model loop)."""
    d1, d2, normal = np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    finite = np.diag([1e-8, 1e-8, 1e-8])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert angle_se_rad(np.full((3, 3), np.inf), finite, d1, d2, normal) is None
        se = angle_se_rad(finite, finite, d1, d2, normal)
    assert se is not None and abs(se - np.sqrt(2e-8)) < 1e-12

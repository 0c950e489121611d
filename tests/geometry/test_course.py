"""The finished centerline across a stretch no view sees (issue 9: the spline through the kept
centers bowed 0.51 mm off a straight across a 9.5 mm gap of the torsion part's scan).

Truth: the line and the arc the centers are drawn on.
"""

from __future__ import annotations

import numpy as np

from geometry.centerline import _spline

SPACING_MM = 0.25  # the final pass's station spacing


def test_a_long_gap_in_a_straight_is_bridged_along_its_line():
    """Centers 0.25 mm apart on a straight, noise 0.004 mm, none over 9.5 mm: the centerline
    across the gap stays within 0.02 mm of the line (the spline alone: 0.09 mm)."""
    rng = np.random.default_rng(1)
    x_mm = np.r_[np.arange(0.0, 20.0, SPACING_MM), np.arange(29.5, 50.0, SPACING_MM)]
    centers = np.c_[x_mm, np.zeros((len(x_mm), 2))] + rng.normal(0.0, 0.004, (len(x_mm), 3))
    points, _, _ = _spline(centers, SPACING_MM)
    off_mm = np.linalg.norm(points[:, 1:], axis=1)
    assert off_mm.max() < 0.02, off_mm.max()


def test_a_gap_inside_a_bend_keeps_the_spline_s_arc():
    """Centers on a 90 deg arc of radius 5 mm with 2 mm of it unseen: the gap's sides turn by
    46 deg, so it is no straight's; the centerline keeps the arc within 0.005 mm (a cubic tangent
    to the sides' 2 mm lines: 0.08 mm inside it)."""
    angle_rad = np.r_[np.arange(0.0, 0.9, 0.02), np.arange(1.3, np.pi / 2, 0.02)]
    centers = np.c_[5.0 * np.cos(angle_rad), 5.0 * np.sin(angle_rad), np.zeros(len(angle_rad))]
    points, _, _ = _spline(centers, SPACING_MM)
    off_mm = np.abs(np.linalg.norm(points[:, :2], axis=1) - 5.0)
    assert off_mm.max() < 0.005, off_mm.max()

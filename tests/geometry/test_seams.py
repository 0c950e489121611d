"""A straight's line through a registration seam (geometry.seams): the seam's step taken out,
its direction kept; a straight without one left as it is.

Truth: centerline points drawn here on a known line, stepped where a view changes.
"""

from __future__ import annotations

import numpy as np

from geometry.elements import fit_line_robust
from geometry.seams import fit_straight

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

"""Registration seams in a straight's centerline: steps to take out before its line gives angles.

A scanner that sees the part from several views registers each view with a small error (about
0.01 mm), so where a face passes from one view to the next its surface steps by the views'
difference. A straight seen on one face by one view and further on by another has its section
centers step there too: on the 3-D part's 5.00 x 2.00 wire (independent scan generators, seed
412) the top flat passed from view 1 to view 2 five millimetres into a 20 mm straight, the
centers stepped 0.019 mm along the height, and the straight's regression line tilted by 0.071
deg, its bend's angle read 0.073 deg off. A straight does not step, so the line is fitted with
steps: the perpendicular offsets of its points from the line get up to MAX_STEPS steps, each
kept only where it lowers their sum of squares by STEP_GAIN noise variances and is at least
MIN_STEP_MM; the points less the steps give the line.

:func:`step_offsets` finds the steps, :func:`unstepped` takes them out, :func:`straight_line` is
the line and :func:`direction_cov` its direction's covariance, the steps found counted as free
parameters (a step not found, or a view's small turn, is in the line and not in it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geometry.elements import fit_line_robust, line_weights
from geometry.frames import perpendicular_pair

#: at most this many seams along one straight (three views: two changes of view on a face)
MAX_STEPS = 2
#: a step is searched this far from the line's ends at least (a bend's transition is no step), mm
MIN_SIDE_MM = 2.0
#: the fall of the offsets' sum of squares, in noise variances, that a step must bring
STEP_GAIN = 40.0
#: a step smaller than this is left in the line, mm: the views' shifts part by about 0.01 mm,
#: while a smoothed centerline wanders by a few thousandths (a paper part's straight, noise 0.003
#: mm, showed a step of 0.006 mm that tilted its line by 0.008 deg)
MIN_STEP_MM = 0.008
#: rounds of steps and line (see fit_straight)
STEP_ROUNDS = 2


def step_offsets(s_mm: np.ndarray, offsets_mm: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The seams' steps in a straight's perpendicular offsets: s_mm (m,) the points' positions
    along the line, sorted; offsets_mm (m, 2) their offsets from it (two axes across it);
    weights (m,) in [0, 1] (0: an outlier) -> (m, 2) mm, each point's share of the steps (zero
    before the first step; a mean of zero over the weighted points, so the line's centroid does
    not move)."""
    out = np.zeros((len(s_mm), 2))
    basis = _step_basis(s_mm, offsets_mm, weights)
    if basis.shape[1] == 2:
        return out
    w = np.sqrt(np.clip(weights, 0.0, 1.0))
    coef = np.linalg.lstsq(w[:, None] * basis, w[:, None] * offsets_mm, rcond=None)[0]
    out = basis[:, 2:] @ coef[2:]
    wsum = max(float(np.sum(weights)), 1e-12)
    return out - (weights @ out) / wsum


def _step_basis(s_mm: np.ndarray, offsets_mm: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The regressors of :func:`step_offsets`' line with steps, (m, 2 + steps): ones, s_mm less
    its mean, and per step found the indicator of the points past it."""
    m = len(s_mm)
    w = np.sqrt(np.clip(weights, 0.0, 1.0))
    cand = np.flatnonzero(
        (s_mm[1:] - s_mm[0] >= MIN_SIDE_MM) & (s_mm[-1] - s_mm[1:] >= MIN_SIDE_MM)
    )
    basis = np.stack([np.ones(m), s_mm - s_mm.mean()], 1)
    if m < 12 or len(cand) == 0:
        return basis
    var = _noise_variance(offsets_mm, weights)
    if var is None:
        return basis
    for _ in range(MAX_STEPS):
        q, _ = np.linalg.qr(w[:, None] * basis)
        r = w[:, None] * offsets_mm
        r = r - q @ (q.T @ r)
        # each candidate's step (1 past it), weighted and made orthogonal to the basis
        steps = w[None, :] * (np.arange(m)[None, :] > cand[:, None])
        steps = steps - (steps @ q) @ q.T
        norm2 = np.maximum(np.sum(steps * steps, 1), 1e-12)
        proj = steps @ r  # (k, 2)
        gain = np.sum(proj * proj, 1) / norm2 / var
        k = int(np.argmax(gain))
        size = np.linalg.norm(proj[k]) / norm2[k]
        if gain[k] < STEP_GAIN or size < MIN_STEP_MM:
            break
        basis = np.column_stack([basis, (np.arange(m) > cand[k]).astype(float)])
        cand = np.delete(cand, k)
    return basis


def _noise_variance(offsets_mm: np.ndarray, weights: np.ndarray) -> float | None:
    """The noise variance (mm^2) of one offset per axis from the differences of neighbouring
    offsets (m, 2) mm, robustly (a step is one difference); None with fewer than 5 pairs of
    weighted (weights (m,) > 0) neighbours."""
    diffs = np.diff(offsets_mm, axis=0)[weights[1:] * weights[:-1] > 0]
    if len(diffs) < 5:
        return None
    mad = float(np.median(np.abs(diffs - np.median(diffs, 0))))
    return max((mad / 0.6745) ** 2 / 2.0, 1e-8)


def unstepped(
    points_mm: np.ndarray, center: np.ndarray, direction: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A straight's points (m, 3) mm, in order along it, with the seams' steps taken out
    (:func:`step_offsets`) relative to its line (center (3,) mm, unit direction (3,)); weights
    (m,) the line fit's (0: an outlier). The points themselves when there is no step; and the
    steps' places along the line (k,) mm (from center)."""
    rel = points_mm - center
    s = rel @ direction
    e1, e2 = perpendicular_pair(direction)
    order = np.argsort(s)
    off = np.stack([rel @ e1, rel @ e2], 1)
    steps = np.zeros((len(s), 2))
    steps[order] = step_offsets(s[order], off[order], weights[order])
    if not steps.any():
        return points_mm, np.zeros(0)
    jumps = np.flatnonzero(np.any(np.diff(steps[order], axis=0) != 0.0, axis=1))
    places = 0.5 * (s[order][jumps] + s[order][jumps + 1])
    return points_mm - steps[:, :1] * e1 - steps[:, 1:] * e2, places


@dataclass(frozen=True)
class StraightLine:
    """A straight's line: center (3,) mm, unit direction (3,) from its first point toward the
    last, direction_cov (3, 3) rad^2, the covariance of the direction (across it) that the
    points' scatter about the line leaves (:func:`direction_cov`; a step not found is not in
    it), and the steps taken out."""

    center: np.ndarray
    direction: np.ndarray
    direction_cov: np.ndarray
    steps_mm: np.ndarray  # (k,) where along the line (from center) a seam's step was taken out


def straight_line(points_mm: np.ndarray) -> StraightLine:
    """A straight's line through its centerline points (m, 3) mm, in order, seams' steps taken
    out, as :func:`geometry.elements.fit_line_robust`. Twice: the robust fit's weights on the
    line through the steps fall with the distance the steps put the points at, and steps found
    with them came out 0.014 mm for 0.02."""
    c, d = fit_line_robust(points_mm)
    flat, places = points_mm, np.zeros(0)
    weighed = points_mm
    for _ in range(STEP_ROUNDS):
        new, new_places = unstepped(points_mm, c, d, line_weights(weighed, c, d))
        weighed = new
        if new is points_mm:
            break
        flat, places = new, new_places
        c, d = fit_line_robust(flat)
    return StraightLine(c, d, direction_cov(flat, c, d, places), places)


def fit_straight(points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`straight_line`'s (center (3,) mm, unit direction (3,))."""
    line = straight_line(points_mm)
    return line.center, line.direction


def direction_cov(
    points_mm: np.ndarray, center: np.ndarray, direction: np.ndarray, places_mm: np.ndarray
) -> np.ndarray:
    """The covariance (3, 3) rad^2 of a fitted line's direction (center (3,) mm, unit direction
    (3,)) from its points (m, 3) mm, in order along it, steps taken out at places_mm (k,) (mm
    along the line from center; each a free parameter of the fit, so the slope is pinned by
    the points' spread within the runs between them): the weighted regression's slope variance
    times the scatter's covariance across the line, the scatter's lag-1 correlation counted
    (neighbouring section centers share surface points: 1 + 2 rho1 more variance)."""
    rel = points_mm - center
    s = rel @ direction
    across = rel - np.outer(s, direction)
    w = line_weights(points_mm, center, direction)
    x = np.column_stack([np.ones(len(s)), s, *(s[:, None] > places_mm[None, :]).T])
    inliers = w > 0.0
    dof = int(np.sum(inliers)) - x.shape[1]
    if dof < 2:
        return np.full((3, 3), np.inf)
    xtw = x.T * w
    slope = np.linalg.lstsq(xtw @ x, xtw, rcond=None)[0][1]  # (m,): the slope's weights
    # the scatter of the points the line keeps, unweighted (the weights shrink its tails)
    scatter = across[inliers].T @ across[inliers] / dof
    lagged = float(np.sum(w[1:] * w[:-1] * np.sum(across[1:] * across[:-1], 1)))
    rho1 = lagged / max(float(np.sum(w * np.sum(across * across, 1))), 1e-300)
    return (1.0 + 2.0 * max(rho1, 0.0)) * float(slope @ slope) * scatter


def angle_se_rad(
    cov1: np.ndarray, cov2: np.ndarray, d1: np.ndarray, d2: np.ndarray, normal: np.ndarray
) -> float | None:
    """The standard error (rad) of the angle between two lines' unit directions d1, d2 (3,) in
    their plane (unit normal (3,)) from their direction covariances cov1, cov2 (3, 3) rad^2:
    only each line's error across it in that plane turns the angle. None when a covariance is
    not finite (a line of too few points)."""
    if not (np.all(np.isfinite(cov1)) and np.all(np.isfinite(cov2))):
        return None  # said, not computed: inf times an axis' zero component is nan
    across1, across2 = np.cross(normal, d1), np.cross(normal, d2)
    var = float(across1 @ cov1 @ across1 + across2 @ cov2 @ across2)
    return math.sqrt(var) if math.isfinite(var) else None

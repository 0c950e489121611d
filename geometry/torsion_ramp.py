"""A torsion inside a straight (4.3.2): the ramp of the section angle theta(s), found from its
derivative and fitted as level, ramp, level (the torsion tool's linear twist) through the
stations the scan saw, gaps and all (:func:`torsion_ramp`), with the standard errors of its ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from geometry.smoothing import savgol

MIN_TWIST_DEG = 3.0
TWIST_RATE_MIN = 0.2  # deg/mm


@dataclass(frozen=True)
class Ramp:
    """A torsion's ramp of the section angle along the arc: where it starts and ends (mm), its
    twist (deg, end level minus start level) and the standard errors of its ends and of its
    length (mm)."""

    s0_mm: float
    s1_mm: float
    twist_deg: float
    s0_se_mm: float
    s1_se_mm: float
    length_se_mm: float


def torsion_ramp(s_mm: np.ndarray, theta_deg: np.ndarray) -> Ramp | None:
    """A torsion inside a straight: theta (deg) at the measured stations s (mm), both (m,),
    increasing (the unmeasured ones left out: gaps may hide part of the ramp).

    None when the section does not turn (less than MIN_TWIST_DEG between its ends, or no
    TWIST_RATE_MIN anywhere); else the :class:`Ramp` of the piecewise linear profile (level,
    ramp, level: :func:`_ramp_fit`) that fits theta, its ends where the ramp's line meets the
    levels, within [s[0], s[-1]] (the straight's ends when the ramp touches them).
    """
    s, theta = np.asarray(s_mm, float), np.asarray(theta_deg, float)
    if len(s) < 12:
        return None
    rate, total = _turning(s, theta)
    if float(np.max(np.abs(rate))) < TWIST_RATE_MIN:
        return None
    if abs(total) < MIN_TWIST_DEG:  # perhaps a quarter lost in a gap
        theta = _quarter_past_gap(s, theta)
        rate, total = _turning(s, theta)
        if abs(total) < MIN_TWIST_DEG:
            return None
    idx = np.flatnonzero(np.abs(rate) > 0.5 * float(np.max(np.abs(rate))))
    if idx[-1] - idx[0] < 2:  # a step of the angle (a lone station), no ramp
        return None
    return _ramp_fit(s, theta)


def _turning(s: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, float]:
    """The section angle's rate (m,) deg/mm at the stations (s (m,) mm, theta (m,) deg; a
    Savitzky-Golay derivative over about 2 mm) and its change (deg) between the straight's
    ends (the medians of their tenths)."""
    m = len(s)
    spacing = float(np.median(np.diff(s)))
    win = max(int(round(1.0 / spacing)) * 2 + 1, 5)
    win = min(win, (m // 2) * 2 - 1)
    rate = savgol(theta, win, 2, deriv=1, delta=spacing)
    end = max(m // 10, 3)
    return rate, float(np.median(theta[-end:]) - np.median(theta[:end]))


#: a gap between a straight's measured stations this long may put a near-square section's far
#: side a quarter off, mm
QUARTER_GAP_MM = 1.0
#: ... when the angle ramps at this rate or more over a run of QUARTER_RUN stations somewhere
#: (a torsion's ramp seen, not a straight's noise: 6 standard errors of such a run's slope)
QUARTER_RATE, QUARTER_RUN = 2.0, 9
#: a quarter turn past a gap is taken when it divides the ramp fit's sum of squares by this
QUARTER_GAIN = 4.0
#: ... and the ramp then has this many stations on each side of the gap
QUARTER_SIDE = 4


def _seen_ramp(s: np.ndarray, theta: np.ndarray) -> bool:
    """Whether the angle (theta (m,) deg at s (m,) mm) ramps at QUARTER_RATE or more along a
    run of QUARTER_RUN consecutive stations with no gap of QUARTER_GAP_MM (lines fitted)."""
    if len(s) < QUARTER_RUN:
        return False
    ws = np.lib.stride_tricks.sliding_window_view(s, QUARTER_RUN)
    wt = np.lib.stride_tricks.sliding_window_view(theta, QUARTER_RUN)
    ds = ws - ws.mean(axis=1, keepdims=True)
    slope = np.sum(ds * (wt - wt.mean(axis=1, keepdims=True)), axis=1) / np.sum(ds * ds, axis=1)
    whole = np.max(np.diff(ws, axis=1), axis=1) < QUARTER_GAP_MM
    return bool(np.any(whole & (np.abs(slope) >= QUARTER_RATE)))


def _quarter_past_gap(s: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """theta (m,) deg at the stations s (m,) mm, with the stations past one gap of
    QUARTER_GAP_MM or more turned by a quarter where that makes one ramp of what the scan saw
    on both sides of it: the level-ramp-level fit's sum of squares falls QUARTER_GAIN times,
    its ramp holding QUARTER_SIDE stations each side of the gap (else theta). A near-square
    section fits a quarter off as well, and past a gap its stations may keep that quarter: the
    3.20 x 2.80 torsion part's seed 7 (independent scan generators) read its angle ramping 58
    deg up to a 2.5 mm gap, stepping -72 deg across it and ramping on by 14 deg, where the
    ramp's slope says +18: both levels alike, no torsion read."""
    gaps = np.flatnonzero(np.diff(s) >= QUARTER_GAP_MM).tolist()
    if not gaps or not _seen_ramp(s, theta):
        return theta
    best, best_sse = theta, _grid_fit(s, theta)[4]
    for g in gaps:
        for quarter in (90.0, -90.0):
            turned = theta + np.where(np.arange(len(s)) > g, quarter, 0.0)
            s0, length, _, _, sse = _grid_fit(s, turned)
            on = (s > s0) & (s < s0 + length)
            sides = min(int(np.sum(on[: g + 1])), int(np.sum(on[g + 1 :])))
            if sides >= QUARTER_SIDE and sse * QUARTER_GAIN < best_sse:
                best, best_sse = turned, sse
    return best


#: the breakpoints' first grid, mm (then refined): a torsion's ramp is millimetres long
RAMP_GRID_MM = 1.0
#: a station this many robust standard deviations off the profile counts less (Huber's loss)
RAMP_HUBER = 2.0
#: the shortest ramp the fit may give, mm
RAMP_MIN_MM = 0.5


def _ramp_fit(s: np.ndarray, theta: np.ndarray) -> Ramp:
    """The level-ramp-level profile theta(s) = a + b clip((s - s0) / L, 0, 1) fitted to the
    stations (s (m,) mm, theta (m,) deg): every breakpoint pair of a RAMP_GRID_MM grid by least
    squares (a and b in closed form), then the best refined with Huber's loss (a station a bad
    section fit placed degrees off counts less). One line through the whole ramp: where a gap
    hides part of it (the three views above the part see nothing of the section there), the
    seen parts on either side still pin its slope and so its ends, which a rate threshold put
    millimetres off (the 3.20 x 2.80 wire's seed 0, independent scan generators: the ramp's
    end unseen over 3 mm, its length read 3.7 mm long). The ends' standard errors come from
    the fit's Jacobian, its residual variance scaled by the residuals' correlation along the
    stations (neighbouring sections share their scan points: :func:`_correlation_factor`)."""
    s0, length, a, b, _ = _grid_fit(s, theta)
    r = theta - _profile(s, s0, length, a, b)
    sigma = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-3)
    lo, hi = float(s[0]), float(s[-1])

    def residuals(p: np.ndarray) -> np.ndarray:
        return _profile(s, *p) - theta

    def jacobian(p: np.ndarray) -> np.ndarray:
        s0, length, _, b = p
        f = (s - s0) / length
        on = (f > 0.0) & (f < 1.0)
        jac = np.zeros((len(s), 4))
        jac[on, 0] = -b / length
        jac[on, 1] = -b * f[on] / length
        jac[:, 2] = 1.0
        jac[:, 3] = np.clip(f, 0.0, 1.0)
        return jac

    start = np.array([s0, length, a, b])
    bounds = ([lo - hi, RAMP_MIN_MM, -np.inf, -np.inf], [hi, 2.0 * (hi - lo), np.inf, np.inf])
    fit = least_squares(
        residuals,
        start,
        jac=jacobian,
        bounds=bounds,
        loss="huber",
        f_scale=RAMP_HUBER * sigma,
        x_scale=np.array([1.0, 1.0, 10.0, 10.0]),
    )
    s0, length, a, b = (float(v) for v in fit.x)
    s1 = s0 + length
    r = fit.fun
    held = np.abs(r) < RAMP_HUBER * sigma
    var = float(np.sum(np.minimum(r * r, (RAMP_HUBER * sigma) ** 2))) / max(int(held.sum()) - 4, 1)
    jac = jacobian(fit.x)[held]
    try:
        cov = np.linalg.inv(jac.T @ jac) * var * _correlation_factor(r[held])
        se0, se_len = math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0))
        se1 = math.sqrt(max(cov[0, 0] + cov[1, 1] + 2.0 * cov[0, 1], 0.0))
    except np.linalg.LinAlgError:
        se0 = se1 = se_len = math.inf
    # and no less than the sum of squares' own spread (a kink at a lone station pins nothing)
    huber = np.minimum(1.0, RAMP_HUBER * sigma / np.maximum(np.abs(r), 1e-12))
    wide = _profile_se(s, theta, huber, s0, s1, var * _correlation_factor(r[held]))
    se0, se1, se_len = max(se0, wide[0]), max(se1, wide[1]), max(se_len, wide[2])
    # the ends within the stations' span (a ramp reaching past it: the straight's end)
    c0, c1 = min(max(s0, lo), hi), min(max(s1, lo), hi)
    return Ramp(c0, c1, _twist(s, theta, c0, c1, a, b), se0, se1, se_len)


#: the levels' stations keep this far from the ramp's ends, mm
LEVEL_MARGIN_MM = 0.6


def _twist(s: np.ndarray, theta: np.ndarray, s0: float, s1: float, a: float, b: float) -> float:
    """The twist (deg) between the levels before s0 and after s1 (mm): the medians of the
    stations (s (m,) mm, theta (m,) deg) LEVEL_MARGIN_MM and more from the ramp, each level
    the fitted profile's (a, a + b) where fewer than 3 stations are left."""
    before = theta[s < s0 - LEVEL_MARGIN_MM]
    after = theta[s > s1 + LEVEL_MARGIN_MM]
    th0 = float(np.median(before)) if len(before) >= 3 else a
    th1 = float(np.median(after)) if len(after) >= 3 else a + b
    return th1 - th0


def _profile(s: np.ndarray, s0: float, length: float, a: float, b: float) -> np.ndarray:
    """The level-ramp-level profile (m,) deg at s (m,) mm: a before s0, a + b after s0 + length
    (mm), linear between."""
    return a + b * np.clip((s - s0) / length, 0.0, 1.0)


def _grid_fit(s: np.ndarray, theta: np.ndarray) -> tuple[float, float, float, float, float]:
    """The least-squares profile (s0 mm, length mm, a deg, b deg: :func:`_profile`) over the
    breakpoint pairs of a RAMP_GRID_MM grid across s (m,) mm, theta (m,) deg, and its sum of
    squares (deg^2)."""
    grid = np.arange(float(s[0]), float(s[-1]) + 0.5 * RAMP_GRID_MM, RAMP_GRID_MM)
    i, j = np.triu_indices(len(grid), k=1)
    s0, length = grid[i], grid[j] - grid[i]
    sse, a, b = _pair_sse(s, theta, np.ones(len(s)), s0, length)
    k = int(np.argmin(sse))
    return float(s0[k]), float(length[k]), float(a[k]), float(b[k]), float(sse[k])


def _pair_sse(
    s: np.ndarray, theta: np.ndarray, w: np.ndarray, s0: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each of k breakpoint pairs (s0 (k,) mm, length (k,) mm) the weighted least-squares
    levels a, b (k,) deg of :func:`_profile` through the stations (s (m,) mm, theta (m,) deg,
    weights w (m,)) and their weighted sum of squares (k,) deg^2 (inf where a and b are not
    determined)."""
    f = np.clip((s[None, :] - s0[:, None]) / length[:, None], 0.0, 1.0)  # (k, m)
    wf = f * w
    n, sum_f, sum_ff = float(w.sum()), wf.sum(axis=1), np.einsum("ij,ij->i", wf, f)
    sum_t, sum_ft, sum_tt = float(w @ theta), wf @ theta, float(w @ (theta * theta))
    det = n * sum_ff - sum_f**2
    ok = det > 1e-9 * n * n
    b = np.where(ok, n * sum_ft - sum_f * sum_t, 0.0) / np.where(ok, det, 1.0)
    a = (sum_t - b * sum_f) / n
    return np.where(ok, sum_tt - a * sum_t - b * sum_ft, np.inf), a, b


#: the profile's reach and step around the fitted ends, mm (see _profile_se)
PROFILE_MM, PROFILE_STEP_MM = 3.0, 0.1


def _profile_se(
    s: np.ndarray, theta: np.ndarray, w: np.ndarray, s0: float, s1: float, var: float
) -> tuple[float, float, float]:
    """The half widths (mm) of the ranges of s0, s1 and the length s1 - s0 over which the
    weighted sum of squares (stations s (m,) mm, theta (m,) deg, weights w (m,)), the other
    end free, rises by less than var (deg^2: one standard error), on a PROFILE_STEP_MM grid
    PROFILE_MM around the fitted ends: where the ramp is seen over a few stations only, its
    sum of squares is flat along a kink the Jacobian does not see (a 5.00 x 2.00 torsion seen
    over its last millimetre, its start pinned to 0.11 mm by the Jacobian, read 0.94 mm off)."""
    d = np.arange(-PROFILE_MM, PROFILE_MM + 0.5 * PROFILE_STEP_MM, PROFILE_STEP_MM)
    a0, a1 = np.meshgrid(s0 + d, s1 + d, indexing="ij")
    length = a1 - a0
    keep = length >= RAMP_MIN_MM
    sse, _, _ = _pair_sse(s, theta, w, a0[keep], length[keep])
    rise = np.full(a0.shape, np.inf)
    rise[keep] = sse - np.min(sse)
    near = rise < var

    def half_width(values: np.ndarray) -> float:
        v = values[near]
        return 0.5 * float(v.max() - v.min()) if len(v) else 0.0

    return half_width(a0), half_width(a1), half_width(length)


def _correlation_factor(r: np.ndarray) -> float:
    """How much more a mean of the residuals r (k,) varies than if they were independent: (1 +
    rho) / (1 - rho) for their lag-one correlation rho (at least 1)."""
    if len(r) < 4:
        return 1.0
    d = r - r.mean()
    rho = float(d[1:] @ d[:-1]) / max(float(d @ d), 1e-12)
    rho = min(max(rho, 0.0), 0.9)
    return (1.0 + rho) / (1.0 - rho)

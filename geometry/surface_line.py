"""A straight's direction off its seen flat faces: every surface point, not one center per station.

A straight of rectangular wire is a prism: its flat faces are planes that share its axis
direction. Tilting the axis by (alpha, beta) rad toward the section's width and height axes
tilts a side face's offset u (along a_w) by alpha per mm along the straight and a top or bottom
face's v (along a_h) by beta; the joint fit takes each face's offset free, and its slope across
the face (the section's small roll) and the steps where a registration seam passes it from one
view to another, as :mod:`geometry.seams` does for the station centers, so that only the shared
tilt ties the faces together. The ends of a straight next to a bend (where the keystone blends
back, BLEND_MM) and the faces' rounded edges are left out.

:func:`face_tilt` gives the tilt and its variance per axis; :func:`surface_direction` the
straight's direction, per axis the inverse-variance mean of the station line's reading and the
faces', its standard error the same weights' mean of the two (both are made of the same surface
points: on the 3-D part's straights their errors correlate by 0.7, and both carry the seams
neither finds and the views' small turns). Clouds only (:func:`geometry.features.elements`): a
cloud's faces pin a 20 mm straight better than its station line (median se per axis 0.0013
against 0.0023 deg), a mesh's flat faces have few vertices (60 per mm on the 5.00 x 2.00 wire's
wide face), no more than its stations see. Independent scan generators, realistic profile, 30
seeds (`benchmarks/geometry_sweep.py --seeds 30`, with and without --cloud): with the faces the
3-D part's clouds read their angles 0.0032 deg rms (station lines: 0.0046), meshes 0.0081
(0.0082) and their worst no better (0.0339, 0.0337), their lengths a little worse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from geometry.centerline import WireCenterline
from geometry.seams import MAX_STEPS, MIN_SIDE_MM, MIN_STEP_MM, STEP_GAIN

#: left out next to a bend's tangent-side end of the line: the keystone's blend into the
#: straight (about a millimetre past the line's own margin), mm
BLEND_MM = 1.0
#: a face's candidate points lie within FACE_TOL_MM of the section's half size, its points
#: within FACE_BAND_MM of the candidates' median (a stripped leg end's faces sit the coating's
#: 0.1 mm inside), mm
FACE_TOL_MM = 0.15
FACE_BAND_MM = 0.05
#: and this far inside the edges' fillets (their start off the face), mm
EDGE_CLEAR_MM = 0.25
#: the most a straight's stations' width axes may turn about it for its faces to be fitted, deg
#: (one-sided stations wobble by up to 3 deg; a torsion inside turns them by tens of degrees)
MAX_ROLL_DEG = 10.0
#: the fewest points a face takes part with, and its shortest run along the straight, mm
MIN_FACE_POINTS = 200
MIN_FACE_MM = 4.0
#: robust rounds: points beyond CLIP_SIGMA robust sigmas of their face are dropped
ROUNDS = 3
CLIP_SIGMA = 3.5
#: the fall of a face's sum of squares, in noise variances, that a seam's step must bring
FACE_STEP_GAIN = STEP_GAIN
#: the slices along a straight whose residuals the slope's variance takes as one, mm
CLUSTER_MM = 2.0
#: step candidates along a face every STEP_GRID_MM
STEP_GRID_MM = 0.25


def _across(direction: np.ndarray, a_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The section's width axis a_w (3,) made a unit normal to the unit direction (3,), and its
    height axis a_h = direction x a_w."""
    a_w = a_w - (a_w @ direction) * direction
    a_w /= np.linalg.norm(a_w)
    return a_w, np.cross(direction, a_w)


@dataclass(frozen=True)
class FaceTilt:
    """The tilt of a straight's axis off its faces: tilt (2,) rad toward (a_w, a_h), var (2,)
    rad^2 its variances (inf: no face on that axis), faces (2,) int the faces used per axis."""

    tilt: np.ndarray
    var: np.ndarray
    faces: np.ndarray


def face_tilt(
    points_mm: np.ndarray,
    center: np.ndarray,
    direction: np.ndarray,
    a_w: np.ndarray,
    half_mm: tuple[float, float],
    edge_mm: float,
    s_range_mm: tuple[float, float],
) -> FaceTilt:
    """The tilt of a straight's axis from its line (center (3,) mm, unit direction (3,)) off
    its flat faces: points_mm (n, 3) the scan's surface points (any; those of the straight's
    flat faces are taken), a_w (3,) its section's width axis (made normal to direction),
    half_mm (half width, half height) of the section as scanned, edge_mm its edge radius,
    s_range_mm (lo, hi) along the line (from center) the faces are taken on."""
    a_w, a_h = _across(direction, a_w)
    rel = points_mm - center
    s = rel @ direction
    lo, hi = s_range_mm
    keep = np.flatnonzero((s >= lo) & (s <= hi))
    keep = keep[np.argsort(s[keep])]  # in order along the line: each face's points too
    rel, s = rel[keep], s[keep]
    uv = np.stack([rel @ a_w, rel @ a_h], 1)
    tilt, var, faces = np.zeros(2), np.full(2, np.inf), np.zeros(2, int)
    for axis in (0, 1):
        other = 1 - axis
        flat = np.abs(uv[:, other]) <= half_mm[other] - edge_mm - EDGE_CLEAR_MM
        groups = []
        for sign in (-1.0, 1.0):
            on = flat & (np.abs(uv[:, axis] - sign * half_mm[axis]) <= FACE_TOL_MM)
            idx = np.flatnonzero(on)
            if len(idx) == 0:
                continue
            idx = idx[np.abs(uv[idx, axis] - np.median(uv[idx, axis])) <= FACE_BAND_MM]
            if len(idx) >= MIN_FACE_POINTS and np.ptp(s[idx]) >= MIN_FACE_MM:
                groups.append(idx)
        if groups:
            fit = _shared_slope(s, uv[:, axis], uv[:, other], groups)
            if fit is not None:
                tilt[axis], var[axis] = fit
                faces[axis] = len(groups)
    return FaceTilt(tilt, var, faces)


def _shared_slope(
    s: np.ndarray, q: np.ndarray, t: np.ndarray, groups: list[np.ndarray]
) -> tuple[float, float] | None:
    """The slope (rad) shared by faces q = c_k + g_k t + slope s (+ steps), each face's points
    groups[k] (indices into s (n,) mm along, q (n,) mm its offset, t (n,) mm across it), with
    its variance (rad^2); None when too few points stay."""
    keep = list(groups)
    steps: list[list[float]] = [[] for _ in groups]
    for _ in range(ROUNDS - 1):
        fit = _joint(s, q, t, keep, steps)
        if fit is None:
            return None
        coef, res, owner = fit[:3]
        # per face: its outliers dropped, its steps searched on its residuals
        sigma = _robust_sigma(res)
        keep = [g[np.abs(res[owner == k]) <= CLIP_SIGMA * sigma] for k, g in enumerate(keep)]
        steps = [_face_steps(s[g], q[g] - coef[0] * s[g], t[g], sigma) for g in keep]
    fit = _joint(s, q, t, keep, steps)
    if fit is None:
        return None
    coef, res, _, x, dof = fit
    return float(coef[0]), _slope_variance(x, res, dof, s[np.concatenate(keep)])


def _joint(
    s: np.ndarray,
    q: np.ndarray,
    t: np.ndarray,
    groups: list[np.ndarray],
    steps: list[list[float]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int] | None:
    """The joint fit of :func:`_shared_slope` on the faces' points groups with their steps ->
    (coefficients (p,), residuals (m,), each row's face (m,), regressors (m, p), degrees of
    freedom); None with fewer than 10 rows per parameter. The regressors: the shared s, per
    face its offset, its slope across and its steps' indicators."""
    idx = np.concatenate(groups)
    owner = np.concatenate([np.full(len(g), k) for k, g in enumerate(groups)])
    s_mean = float(np.mean(s[idx]))
    cols = [s[idx] - s_mean]
    for k, g in enumerate(groups):
        mine = (owner == k).astype(float)
        cols.append(mine)
        cols.append(mine * (t[idx] - float(np.mean(t[g]))))
        cols.extend(mine * (s[idx] > place) for place in steps[k])
    x, y = np.column_stack(cols), q[idx]
    dof = len(y) - x.shape[1]
    if dof < 10 * x.shape[1]:
        return None
    # normal equations: a few columns, offsets and s centred (a cloud's face: 10^4 to 10^5 rows)
    coef = np.linalg.solve(x.T @ x, x.T @ y)
    return coef, y - x @ coef, owner, x, dof


def _robust_sigma(res: np.ndarray) -> float:
    """The residuals' (m,) robust standard deviation, mm (at least 1e-6)."""
    return max(1.4826 * float(np.median(np.abs(res - np.median(res)))), 1e-6)


def _slope_variance(x: np.ndarray, res: np.ndarray, dof: int, s: np.ndarray) -> float:
    """The shared slope's (column 0 of x (m, p)) variance, rad^2, from the residuals res (m,)
    as they lie along the straight (s (m,) mm): the larger of the independent points' and the
    slices' (CLUSTER_MM along s: a seam's ramp, a blend, a mesh's rows make neighbouring
    residuals share their sign, which a variance of independent points does not see)."""
    unit = np.zeros(x.shape[1])
    unit[0] = 1.0
    slope_w = x @ np.linalg.solve(x.T @ x, unit)  # (m,): the slope's weights on the targets
    plain = float(slope_w @ slope_w) * float(res @ res) / max(dof, 1)
    block = np.floor((s - s.min()) / CLUSTER_MM).astype(int)
    sums = np.bincount(block, weights=slope_w * res)
    g = len(sums)
    if g < 3:
        return plain
    return max(plain, float(sums @ sums) * g / (g - 1))


def _face_steps(s: np.ndarray, q: np.ndarray, t: np.ndarray, sigma: float) -> list[float]:
    """Where along a face (its points s (m,) mm along, in order, q (m,) its offset less the shared
    slope's, t (m,) across) a seam steps it: up to MAX_STEPS places (mm), each kept where it
    lowers the sum of squares by FACE_STEP_GAIN noise variances (sigma mm) and is MIN_STEP_MM
    or more, MIN_SIDE_MM or more from the face's ends; candidates every STEP_GRID_MM. A
    candidate's indicator (1 past it) is scored by its suffix sums over the points in order
    along s (no (candidates, m) matrix: a cloud's face has tens of thousands of points)."""
    if len(s) < MIN_FACE_POINTS:
        return []
    grid = np.arange(s[0] + MIN_SIDE_MM, s[-1] - MIN_SIDE_MM, STEP_GRID_MM)
    if len(grid) == 0:
        return []
    first = np.searchsorted(s, grid, side="right")  # each candidate's first point past it
    basis = np.column_stack([np.ones(len(s)), t - t.mean()])
    places: list[float] = []
    for _ in range(MAX_STEPS):
        qb, _ = np.linalg.qr(basis)
        r = q - qb @ (qb.T @ q)
        # suffix sums at the candidates: of the residuals, of the basis, of the count
        past_r = _past(r, first)
        past_q = _past(qb, first)  # (k, p)
        norm2 = np.maximum((len(s) - first) - np.sum(past_q * past_q, 1), 1e-12)
        gain = past_r * past_r / norm2 / (sigma * sigma)
        k = int(np.argmax(gain))
        if gain[k] < FACE_STEP_GAIN or abs(past_r[k]) / norm2[k] < MIN_STEP_MM:
            break
        places.append(float(grid[k]))
        basis = np.column_stack([basis, np.arange(len(s)) >= first[k]])
        grid, first = np.delete(grid, k), np.delete(first, k)
    return places


def _past(values: np.ndarray, first: np.ndarray) -> np.ndarray:
    """The sums of values (m,) or (m, p) over rows first[k].. to the end, (k,) or (k, p);
    first (k,) int in 1..m."""
    before = np.cumsum(values, axis=0)[first - 1]
    return np.sum(values, axis=0) - before


def tilted(direction: np.ndarray, a_w: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """The unit direction (3,) tilted from direction (3,) by tilt (2,) rad toward (a_w, a_h)
    (a_w (3,) made normal to direction, a_h = direction x a_w)."""
    a_w, a_h = _across(direction, a_w)
    d = direction + tilt[0] * a_w + tilt[1] * a_h
    return d / np.linalg.norm(d)


def surface_direction(
    direction: np.ndarray, cov: np.ndarray, a_w: np.ndarray, faces: FaceTilt
) -> tuple[np.ndarray, np.ndarray]:
    """A straight's direction (3,) unit and its covariance (3, 3) rad^2 from its station line's
    (direction, cov) and its faces' tilt off that line: per axis across it (a_w, a_h) the
    inverse-variance mean of the two readings; its standard error the same weights' mean of
    theirs (the same surface points make both readings: their errors are taken as fully
    correlated, which no more than the better one's is honest about)."""
    a_w, a_h = _across(direction, a_w)
    axes = np.stack([a_w, a_h])  # (2, 3)
    c2 = axes @ cov @ axes.T
    line_var = np.diag(c2).copy()
    seen = np.isfinite(faces.var) & np.isfinite(line_var)
    if not seen.any():
        return direction, cov
    face_var = np.where(seen, faces.var, 1.0)
    w_face = np.where(seen, line_var / (line_var + face_var), 0.0)
    d = tilted(direction, a_w, w_face * faces.tilt)
    sd = (1.0 - w_face) * np.sqrt(line_var) + w_face * np.sqrt(face_var)
    corr = c2[0, 1] / math.sqrt(max(float(line_var[0] * line_var[1]), 1e-300))
    c2 = np.array([[sd[0] ** 2, corr * sd[0] * sd[1]], [corr * sd[0] * sd[1], sd[1] ** 2]])
    return d, axes.T @ c2 @ axes


class Fitted(Protocol):
    """A straight's station line (as :class:`geometry.features.Line`): center (3,) mm, unit
    direction (3,), direction_cov (3, 3) rad^2, the stations i0..i1 it was fitted on."""

    center: np.ndarray
    direction: np.ndarray
    direction_cov: np.ndarray
    i0: int
    i1: int


def face_line(
    cl: WireCenterline, line: Fitted, points_mm: np.ndarray, at_bend: tuple[bool, bool]
) -> tuple[np.ndarray, np.ndarray]:
    """A straight's direction (3,) unit and its covariance (3, 3) rad^2 from its station line
    (line, on cl's measured stations i0..i1) and its flat faces among the scan's points_mm
    (n, 3) mm (:func:`surface_direction`); at_bend: whether the line starts and ends next to a
    bend (BLEND_MM of its faces left out there). The line's own where it is too short."""
    c, d = line.center, line.direction
    sel = np.arange(line.i0, line.i1 + 1)
    sel = sel[cl.valid[sel]]
    if len(sel) < 2:
        return d, line.direction_cov
    along = (cl.points_mm[sel] - c) @ d
    lo = float(along.min()) + (BLEND_MM if at_bend[0] else 0.0)
    hi = float(along.max()) - (BLEND_MM if at_bend[1] else 0.0)
    if hi - lo < MIN_FACE_MM:
        return d, line.direction_cov
    share = _box(points_mm, c + lo * d, c + hi * d, math.hypot(cl.width_mm, cl.height_mm))
    # the stations' width axes, one sign; a straight with a torsion in it has no fixed faces
    a_w = cl.a_w[sel]
    axis = np.mean(a_w * np.sign(a_w @ a_w[0])[:, None], axis=0)
    axis /= np.linalg.norm(axis)
    if np.min(np.abs(a_w @ axis)) < math.cos(math.radians(MAX_ROLL_DEG)):
        return d, line.direction_cov
    half = (0.5 * cl.width_mm, 0.5 * cl.height_mm)
    faces = face_tilt(share, c, d, axis, half, cl.edge_radius_mm, (lo, hi))
    return surface_direction(d, line.direction_cov, axis, faces)


def _box(points: np.ndarray, p0: np.ndarray, p1: np.ndarray, reach_mm: float) -> np.ndarray:
    """The points (n, 3) mm (float32 or float64) in the axis-aligned box of the segment p0..p1
    (3,) mm grown by reach_mm, as float64 (k, 3): a straight's share of a scan at full density
    without a float64 copy of the whole, one coordinate at a time (the box's narrowest first)."""
    lo = np.minimum(p0, p1) - reach_mm
    hi = np.maximum(p0, p1) + reach_mm
    sub = np.asarray(points)
    for k in np.argsort(hi - lo):
        col = sub[:, k]
        sub = sub[np.flatnonzero((col >= lo[k]) & (col <= hi[k]))]
    return np.asarray(sub, float)

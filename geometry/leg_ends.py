"""The legs' ends (paper 4.3.1, step 9): where a leg's surface samples stop along its tangent,
poor cuts near an end, and the ends rebuilt from the legs' tangent lines.

An end face is cut obliquely by the last sections, and a scan may show only part of it, so the
centers of the last END_TRIM_MM are replaced by the leg's line, fitted clear of the end.
Points are (m, 3) float, mm.
"""

from __future__ import annotations

import math

import numpy as np

from geometry import rows
from geometry.curve import arc_length
from geometry.elements import fit_line_robust
from geometry.section import rr_distance

END_TRIM_MM = 2.0
END_FIT_MM = 6.0
END_DEV_MM = 0.015
#: a leg's line near its end is fitted this far from it, mm (a stripped end is shorter)
LEG_FIT_MM = 25.0
#: cuts on the line over this length end the poor cuts at a leg's end, mm
GOOD_RUN_MM = 1.0
#: lateral cells in which the farthest sample is taken, mm (see _cells_top)
CELL_MM = 0.4
#: the finished centerline's end is as far as this share of the lateral cells reach (see
#: _cells_top)
CELLS_SHARE = 0.2
#: an end face is a sheet of samples this thick, mm
SHEET_MM = 0.06
#: ... looked for this far below the finished centerline's end when none is at it, mm (four
#: spikes on an end face put that end 0.26 mm beyond it)
FACE_SEARCH_MM = 0.6
#: ... and taken if fewer than this share of the lateral cells reach 0.1 mm past it (the four
#: spikes' 23 %; a sheet 0.3 to 0.5 mm inside an unseen end face, the walls' 70 to 90 %: taken,
#: it read legs 0.19 to 0.30 mm short)
SPIKE_CELLS_SHARE = 0.4


def end_position(
    points: np.ndarray,
    anchor: np.ndarray,
    d: np.ndarray,
    reach_mm: float,
    aw: np.ndarray | None = None,
    ideal: tuple[float, float, float] | None = None,
    cells_reach: bool = False,
) -> float | None:
    """How far beyond anchor (3,) along d (3,) (unit, outward) the wire's surface samples go, mm;
    None when fewer than 20 samples are near.

    Without the section, samples within reach_mm of the line count. With it (aw (3,) width axis,
    ideal (hw, hh, r) mm) only samples on or inside the wire's contour count, so a fragment
    beside the end cannot lengthen the leg. cells_reach: the end as far as CELLS_SHARE of the lateral
    cells reach, not their median (:func:`_cells_top`), and, with no end face there, the densest
    sheet up to FACE_SEARCH_MM below it, if dense enough for one (:func:`_end_face`) and fewer
    than SPIKE_CELLS_SHARE of the cells reach past it.
    """
    rel = points - anchor
    proj = rel @ d
    near = (proj > -3.0) & (proj < 15.0)
    rel, proj = rows.select(rel, near), proj[near]
    lat = rel - proj[:, None] * d
    if aw is None:  # any lateral axes
        aw = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    aw = aw - np.dot(aw, d) * d
    aw /= np.linalg.norm(aw)
    uv = np.stack([lat @ aw, lat @ np.cross(d, aw)], 1)
    if ideal is not None:
        keep = rr_distance(uv, *ideal)[0] < 0.08
    else:
        keep = np.linalg.norm(lat, axis=1) < reach_mm
    pr, uv = proj[keep], uv[keep]
    if len(pr) < 20:
        return None
    tops = _cell_tops(uv, pr)
    top = min(_dense_top(np.sort(pr)), _cells_top(tops, CELLS_SHARE if cells_reach else 0.5))
    # an end face (even a partial one) is a dense sheet of samples at the end: its mean is
    # unbiased, while the top quantile of noisy samples sits ~3 sigma beyond the end
    face = _end_face(pr, top)
    if face is None and cells_reach:
        # spikes on the end face spread over enough cells put the top on a flank, above it;
        # a sheet below is the end face only if few cells (the spikes') reach past it
        band = _densest_band_top(np.sort(pr), top)
        if np.mean(tops > band + 0.1) < SPIKE_CELLS_SHARE:
            face = _end_face(pr, band, bounded=True)
    return top if face is None else face


def _end_face(pr: np.ndarray, top: float, bounded: bool = False) -> float | None:
    """The mean position (mm) of the end face whose sheet of projections pr (k,) mm lies in
    SHEET_MM below top: a sheet denser than the wire's sides 0.2..0.5 mm below it; None if
    there is none (or it is two layers, e.g. an end face and a spike's base). bounded: the
    sheet holds nothing above top (a band below the end: the wire's sides beyond it are no
    sheet, and counted in they made one of any band of a sparse end, reading a cloud's leg
    0.37 mm short)."""
    sheet = pr[(pr > top - SHEET_MM) & (pr <= top)] if bounded else pr[pr > top - SHEET_MM]
    side = pr[(pr > top - 0.5) & (pr <= top - 0.2)]
    if len(sheet) > 3.0 * (len(side) * SHEET_MM / 0.3) + 20:
        core = sheet[np.abs(sheet - np.median(sheet)) < 0.04]
        if len(core):
            return float(np.mean(core))
    return None


def _densest_band_top(pr: np.ndarray, top: float) -> float:
    """The upper edge (mm) of the SHEET_MM band with the most of the sorted projections pr (k,)
    mm, among those in FACE_SEARCH_MM below top (on a 0.01 mm grid)."""
    upper = np.arange(top - FACE_SEARCH_MM, top + 1e-9, 0.01)
    count = np.searchsorted(pr, upper, "right") - np.searchsorted(pr, upper - SHEET_MM, "right")
    return float(upper[int(np.argmax(count))])


def _cells_top(top: np.ndarray, share: float) -> float:
    """The end as the section's lateral cells show it (top (c,) mm: the farthest projection in
    each, :func:`_cell_tops`): as far as share of them reach (0.5: their median). A
    spike on an end face throws its faces' samples a millimetre beyond the end, many of them,
    but over a few cells; and a leg seen from above has cells that end early, where a hole, the
    end face cut away or a face no view sees leaves them (their median read 3-D parts' legs up
    to 2.0 mm short: the end 1.9 mm inside the wire's)."""
    if share == 0.5:
        return float(np.median(top))
    return float(np.sort(top)[-max(int(round(share * len(top))), 1)])


def _cell_tops(uv: np.ndarray, pr: np.ndarray, cell_mm: float = CELL_MM) -> np.ndarray:
    """The farthest projection (mm) in each lateral cell (cell_mm square) of the samples at uv
    (k, 2) mm with projections pr (k,) mm: (c,) for the c cells that hold samples."""
    key = np.floor(uv / cell_mm).astype(np.int64)
    key -= key.min(axis=0)
    # one integer a cell (the same cells as the pairs'; the median takes no order of them)
    _, cell = np.unique(key[:, 0] * (int(key[:, 1].max()) + 1) + key[:, 1], return_inverse=True)
    top = np.full(int(cell.max()) + 1, -np.inf)
    np.maximum.at(top, cell.ravel(), pr)
    return top


def _dense_top(pr: np.ndarray, band_mm: float = 0.1, count: int = 10) -> float:
    """The farthest position (mm) of the sorted projections pr (k,) that has count samples
    within band_mm below it: a spike's or a fragment's few samples beyond the end do not count
    (and the 0.998 quantile is the most it can be)."""
    below = np.arange(len(pr)) - np.searchsorted(pr, pr - band_mm) + 1
    dense = np.flatnonzero(below >= min(count, len(pr)))
    top = float(pr[dense[-1]]) if len(dense) else float(pr[-1])
    return min(top, float(np.quantile(pr, 0.998)))


def leg_end(seq: np.ndarray, points: np.ndarray, reach_mm: float) -> np.ndarray:
    """End point (3,) mm beyond the last of the ordered centers seq (m, 3), along the tangent
    line of the last END_FIT_MM, where the surface samples points (n, 3) within reach_mm stop."""
    arcv = arc_length(seq)
    tail = seq[arcv >= arcv[-1] - END_FIT_MM]
    c0, d = fit_line_robust(tail)
    anchor = c0 + np.dot(tail[-1] - c0, d) * d
    ext = end_position(points, anchor, d, reach_mm)
    return anchor + max(ext or 0.0, 0.0) * d


def trim_leg_end(seq: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """Poor cuts at a leg's end: seq (m, 3) ordered toward the end.

    The leg's line is fitted robustly 2..LEG_FIT_MM from the end (clear of the end face; a run
    of cuts off the axis, such as a stripped end seen from one side, is left out of it); the
    trailing cuts off that line by more than END_DEV_MM, up to the last run of GOOD_RUN_MM on
    it, are dropped (the end is rebuilt along the line).
    Returns (number of points kept, line center (3,), unit direction (3,) toward the end).
    """
    arcv = arc_length(seq)
    ae = arcv[-1] - arcv
    zone = (ae >= 2.0) & (ae <= LEG_FIT_MM)
    if zone.sum() < 6:
        zone = ae <= END_FIT_MM
    far = zone & (ae >= 0.5 * LEG_FIT_MM)  # the robust fit starts from the part clear of the end
    c0, d = fit_line_robust(seq[zone], start=seq[far] if far.sum() >= 6 else None)
    rel = seq - c0
    dev = np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)
    good = dev <= END_DEV_MM
    step = float(np.median(np.diff(arcv))) if len(arcv) > 1 else 1.0
    run = max(int(round(GOOD_RUN_MM / max(step, 1e-6))), 1)
    # the last index that ends a run of `run` good cuts; everything after it goes
    streak = np.convolve(good.astype(int), np.ones(run, int), mode="full")[: len(good)]
    ends_run = np.flatnonzero(streak >= min(run, len(good)))
    keep = int(ends_run[-1]) + 1 if len(ends_run) else len(seq)
    return max(keep, int(np.sum(ae >= LEG_FIT_MM)), 2), c0, d


def _leg_line(centers: np.ndarray, side: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The leg at the start (side 0) or end (side 1) of the ordered centers (m, 3) mm: how many
    centers stay from the other end (:func:`trim_leg_end`), the last one kept projected onto the
    leg's line (3,) mm, and the line's unit direction toward that end (3,)."""
    seq = centers if side == 1 else centers[::-1]
    n_keep, c0, d = trim_leg_end(seq)
    return n_keep, c0 + np.dot(seq[n_keep - 1] - c0, d) * d, d


def trimmed_ends(
    centers: np.ndarray,
    a_w: np.ndarray,
    points: np.ndarray,
    ideal: tuple[float, float, float],
    final: bool = False,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Both ends of the ordered section centers (m, 3) mm with width axes a_w (m, 3): the poor
    cuts at each end dropped (:func:`trim_leg_end`), each end where the surface samples points
    (n, 3) on the ideal section (hw, hh, r) mm stop along the leg's line. final: the finished
    centerline's ends (as far as CELLS_SHARE of the lateral cells reach); a pass's course keeps
    its cells' median, since the cuts of every later pass hang on its ends (a bend's widths
    moved by up to 0.04 mm with the ends moved by 0.05 mm).

    Returns (the centers kept (k, 3), (start point (3,), end point (3,)) mm).
    """
    reach = math.hypot(ideal[0], ideal[1]) + 0.3
    ends, kept = [], []
    for side in (0, 1):
        n_keep, anchor, d = _leg_line(centers, side)
        kept.append(n_keep)
        aw = a_w[-1] if side == 1 else a_w[0]
        ext = end_position(points, anchor, d, reach, aw, ideal, cells_reach=final)
        ends.append(anchor + max(ext or 0.0, 0.0) * d)
    return centers[len(centers) - kept[0] : kept[1]], (ends[0], ends[1])


def rebuild_ends(
    meas: np.ndarray, ends: tuple[np.ndarray, np.ndarray], spacing_mm: float
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Measured centers (m, 3) mm + leg ends extrapolated along the end tangents to the end
    points (2 x (3,)), about spacing_mm apart.

    Returns (points (k, 3), measured (k,) bool, lo, hi): meas[lo:hi] are the centers kept.
    """
    parts, keep = [], []
    for side in (0, 1):
        n_keep, last, d = _leg_line(meas, side)
        keep.append(n_keep)
        gap = float(np.dot(ends[side] - last, d))
        n = max(int(math.ceil(gap / spacing_mm)), 1) if gap > 1e-6 else 0
        parts.append(last + (np.arange(1, n + 1) / max(n, 1) * gap)[:, None] * d)
    lo, hi = len(meas) - keep[0], keep[1]
    meas = meas[lo:hi]
    lead = parts[0][::-1]
    pts = np.concatenate([lead, meas, parts[1]])
    measured = np.r_[
        np.zeros(len(lead), bool), np.ones(len(meas), bool), np.zeros(len(parts[1]), bool)
    ]
    return pts, measured, lo, hi


def arc_of(samples: np.ndarray, p: np.ndarray) -> float:
    """Arc length (mm) along the sample polyline (m, 3) of the sample nearest to p (3,)."""
    i = int(np.argmin(np.linalg.norm(samples - p, axis=1)))
    return float(np.sum(np.linalg.norm(np.diff(samples[: i + 1], axis=0), axis=1)))

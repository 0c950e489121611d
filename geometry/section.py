"""The wire's cross-section: rounded-rectangle distance, per-section pose fit, ideal section.

Sections are batches: 2-D points ``uv`` (m, 2) in mm in each section's plane, with ``sec`` (m,)
int the section each point belongs to, ``n_sec`` sections. A section's pose is its center
(n_sec, 2) mm and the angle theta (n_sec,) rad of its width axis in the (u, v) basis. The ideal
section is half width ``hw``, half height ``hh`` and edge radius ``r`` (mm), width >= height.

The pose fit is a robust (Tukey) Gauss-Newton on the signed distance of the points to the
rounded rectangle, all sections at once; it is unbiased by holes, because a missing part of the
contour only removes residuals, it does not move a centroid.
"""

from __future__ import annotations

import numpy as np

from geometry import rows
from geometry.halves import Half, in_halves


def _rr_parts(a: np.ndarray, hw: float, hh: float, r: float):
    """Pieces of the rounded-rectangle distance for |q| = a (m, 2) mm: offsets dx, dy from the
    corner circles' centres, corner mask, corner distance dn (1 off the corners), x-side mask and
    the signed distance sd (m,)."""
    dx = a[:, 0] - (hw - r)
    dy = a[:, 1] - (hh - r)
    corner = (dx > 0) & (dy > 0)
    dn = np.sqrt(np.where(corner, dx * dx + dy * dy, 1.0))
    xside = ~corner & (dx >= dy)
    sd = np.where(corner, dn, np.maximum(dx, dy)) - r
    return dx, dy, corner, dn, xside, sd


def rr_distance(q: np.ndarray, hw: float, hh: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (outside > 0) of points q (m, 2) in the rectangle's frame, mm.

    Returns (sd (m,), grad (m, 2)): grad is the unit outward normal of the nearest contour point.
    """
    s = np.where(q >= 0.0, 1.0, -1.0)
    dx, dy, corner, dn, xside, sd = _rr_parts(np.abs(q), hw, hh, r)
    gx = np.where(corner, dx / dn, xside.astype(float)) * s[:, 0]
    gy = np.where(corner, dy / dn, (~corner & ~xside).astype(float)) * s[:, 1]
    return sd, np.stack([gx, gy], axis=1)


def _frame_parts(
    uv: np.ndarray, center: np.ndarray, theta: np.ndarray, sec: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`to_section_frame` and the rotation it applied per point: (q (m, 2), cos (m,), sin (m,))."""
    cs, sn = np.cos(theta)[sec], np.sin(theta)[sec]
    d = uv - rows.take(center, sec)
    q = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1]], axis=1)
    return q, cs, sn


def to_section_frame(
    uv: np.ndarray, center: np.ndarray, theta: np.ndarray, sec: np.ndarray
) -> np.ndarray:
    """Points uv (m, 2) mm in their sections' planes -> q (m, 2) mm in each section's rectangle
    frame (origin at its center (n_sec, 2) mm, x along its width axis at theta (n_sec,) rad);
    sec (m,) int: the section of each point."""
    return _frame_parts(uv, center, theta, sec)[0]


def _sums(sec: np.ndarray, n_sec: int, w: np.ndarray, cols: list[np.ndarray]) -> list[np.ndarray]:
    return [np.bincount(sec, weights=w * c, minlength=n_sec) for c in cols]


def fit_poses(
    uv: np.ndarray,
    sec: np.ndarray,
    n_sec: int,
    hw: float,
    hh: float,
    r: float,
    center0: np.ndarray,
    theta0: np.ndarray,
    iterations: int = 7,
    clips_mm: tuple[float, ...] = (0.6, 0.3, 0.15, 0.08, 0.06, 0.06, 0.06),
    halves: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Robust pose of the rounded rectangle in every section.

    uv (m, 2) mm, sec (m,) int, center0 (n_sec, 2) mm, theta0 (n_sec,) rad.
    Returns (center (n_sec, 2) mm, theta (n_sec,) rad, rms_mm (n_sec,) of the inliers,
    inliers (n_sec,) count; sections without points keep their start and get 0 inliers).
    halves: the sections fitted as two halves on two threads (:mod:`geometry.halves`; the same
    result).
    """
    if halves:

        def half(h: Half) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            st = h.stations
            return fit_poses(uv[h.points], h.sec, h.n_sec, hw, hh, r, center0[st], theta0[st],
                             iterations, clips_mm, halves=False)  # fmt: skip

        c, th, rms, n_in = (np.concatenate(x) for x in zip(*in_halves(half, sec, n_sec)))
        return c, th, rms, n_in
    c = np.array(center0, dtype=float, copy=True)
    th = np.array(theta0, dtype=float, copy=True)
    for it in range(iterations):
        clip = clips_mm[min(it, len(clips_mm) - 1)]
        q, cs, sn = _frame_parts(uv, c, th, sec)
        res, g = rr_distance(q, hw, hh, r)
        z = res / clip
        w = np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 2, 0.0)
        # d res / d (cu, cv, theta): -R g and g x q (see module doc)
        j0 = -(cs * g[:, 0] - sn * g[:, 1])
        j1 = -(sn * g[:, 0] + cs * g[:, 1])
        j2 = g[:, 0] * q[:, 1] - g[:, 1] * q[:, 0]
        a00, a01, a02, a11, a12, a22, b0, b1, b2 = _sums(
            sec,
            n_sec,
            w,
            [j0 * j0, j0 * j1, j0 * j2, j1 * j1, j1 * j2, j2 * j2, j0 * res, j1 * res, j2 * res],
        )
        A = np.stack(
            [
                np.stack([a00, a01, a02], -1),
                np.stack([a01, a11, a12], -1),
                np.stack([a02, a12, a22], -1),
            ],
            axis=1,
        )
        A += 1e-9 * np.eye(3)[None]
        b = np.stack([b0, b1, b2], axis=1)
        step = -np.linalg.solve(A, b[..., None])[..., 0]
        # a section with too few inliers is left where it is
        ok = np.bincount(sec, weights=(w > 0).astype(float), minlength=n_sec) >= 6
        step[~ok] = 0.0
        step[:, :2] = np.clip(step[:, :2], -0.5, 0.5)
        step[:, 2] = np.clip(step[:, 2], -0.3, 0.3)
        c += step[:, :2]
        th += step[:, 2]
    res, _ = rr_distance(to_section_frame(uv, c, th, sec), hw, hh, r)
    inl = np.abs(res) < clips_mm[-1]
    n_in = np.bincount(sec, weights=inl.astype(float), minlength=n_sec)
    ss = np.bincount(sec, weights=np.where(inl, res * res, 0.0), minlength=n_sec)
    rms = np.sqrt(ss / np.maximum(n_in, 1.0))
    return c, th, rms, n_in.astype(int)


def fit_poses_from_boxes(
    uv: np.ndarray,
    sec: np.ndarray,
    n_sec: int,
    section: tuple[float, float, float],
    center0: np.ndarray,
    theta0: np.ndarray,
    extent: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose fit from several starts per section; per section the start with the lowest
    truncated quadratic cost wins. Starts: theta0 and theta0 + 90 deg (a near-square section's
    principal axes may slip), each at the box center center0 and, where the box (extent
    (n_sec, 2) mm, (longer, shorter) side) is smaller than the section, at the box center moved
    by half the shortfall either way along either box side: a box of a section seen from one
    side misses the part it did not see, and its center lies toward the part it saw.

    section: (hw, hh, r) mm; center0 (n_sec, 2) mm, theta0 (n_sec,) rad as for :func:`fit_poses`.
    Returns (center (n_sec, 2) mm, theta (n_sec,) rad).
    """
    hw, hh = section[0], section[1]
    ext = np.zeros((n_sec, 2)) if extent is None else extent
    axis_a = np.stack([np.cos(theta0), np.sin(theta0)], 1)
    axis_b = np.stack([-np.sin(theta0), np.cos(theta0)], 1)
    cand_sec, cand_c, cand_t = [], [], []
    for turn in (0.0, 0.5 * np.pi):
        size = (2 * hw, 2 * hh) if turn == 0.0 else (2 * hh, 2 * hw)
        short = 0.5 * np.maximum(np.array(size)[None] - ext, 0.0)  # (n_sec, 2) along box sides
        for da, db in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
            ids = np.arange(n_sec)
            if da or db:  # a shifted start only where the box falls short that way
                if extent is None:
                    continue
                ids = ids[short[:, 0 if da else 1] > 0.1]
            shift = da * short[ids, :1] * axis_a[ids] + db * short[ids, 1:] * axis_b[ids]
            cand_sec.append(ids)
            cand_c.append(center0[ids] + shift)
            cand_t.append(theta0[ids] + turn)
    csec = np.concatenate(cand_sec)
    # every candidate gets its section's points (sec is sorted: one run per section)
    counts = np.bincount(sec, minlength=n_sec)
    first = np.r_[0, np.cumsum(counts)[:-1]]
    rep = counts[csec]
    idx = np.repeat(first[csec] - np.r_[0, np.cumsum(rep)[:-1]], rep) + np.arange(int(rep.sum()))
    k_sec = np.repeat(np.arange(len(csec)), rep)
    cf, tf, rms, nin = fit_poses(
        uv[idx],
        k_sec,
        len(csec),
        *section,
        np.concatenate(cand_c),
        np.concatenate(cand_t),
        iterations=4,
        clips_mm=(0.8, 0.5, 0.3, 0.3),
    )
    cost = (rms**2 * nin + 0.3**2 * (rep - nin)) / np.maximum(rep, 1.0)
    order = np.lexsort((cost, csec))  # per section, the cheapest candidate first
    take = order[np.r_[True, csec[order][1:] != csec[order][:-1]]]
    center, theta = center0.copy(), theta0.copy()
    center[csec[take]], theta[csec[take]] = cf[take], tf[take]
    return center, theta


#: boxes up to this factor over the smallest one are candidates for the box a section lies on
#: (on the coarse 5 deg grid a 5 x 2 box 2.5 deg off its axes has 12 % more area)
AREA_TIE = 1.25
#: ... and replace the smallest box only when its points lie this much closer to their sides
#: (a whole contour or an end face lies on its smallest box as well as on any other)
OFF_GAIN = 0.5


def box_poses(
    uv: np.ndarray, sec: np.ndarray, n_sec: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The bounding box of every section that its contour lies on (first guess, before the
    ideal section).

    The box angle is searched coarse (5 deg) then fine (0.5 deg). The coarse search takes the
    minimum-area box unless, among the boxes within AREA_TIE of its area, one has its points
    lying closer to its sides (mean distance to the nearest side) by OFF_GAIN; the fine search
    the box they lie closest to within AREA_TIE. A whole rounded rectangle's minimum-area box
    is aligned with its axes, but a section seen from one side (one flat and one flank, an L)
    has a minimum-area box along its hypotenuse as well (the same area for a right triangle):
    on that box's sides lie three points, on the aligned box's all. A cut through an end face
    or a coating's step lies on no box better than on its smallest and keeps it.
    Returns (center (n_sec, 2) mm, theta (n_sec,) rad of the longer box side, extent
    (n_sec, 2) mm (longer, shorter), count (n_sec,) int).
    """
    cnt = np.bincount(sec, minlength=n_sec)
    order = np.argsort(sec, kind="stable")
    u, v, ss = uv[order, 0], uv[order, 1], sec[order]
    starts = np.flatnonzero(np.r_[True, ss[1:] != ss[:-1]]) if len(ss) else np.zeros(0, int)
    ids = ss[starts]
    ss_g = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(ss)]))

    def frame(ang: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ang (k, n_groups) -> the points' coordinates a, b along the box sides, (k, m)."""
        ca, sa = np.take(np.cos(ang), ss_g, axis=1), np.take(np.sin(ang), ss_g, axis=1)
        return ca * u + sa * v, -sa * u + ca * v

    def extents(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, ...]:
        """max/min of a and b per group, each (k, n_groups)."""
        return (
            np.maximum.reduceat(a, starts, axis=1),
            np.minimum.reduceat(a, starts, axis=1),
            np.maximum.reduceat(b, starts, axis=1),
            np.minimum.reduceat(b, starts, axis=1),
        )

    best = np.zeros(len(starts))
    for step, span in ((np.radians(5.0), np.pi / 2), (np.radians(0.5), np.radians(5.0))):
        k = int(round(span / step))
        offs = (np.arange(k) - (0 if span == np.pi / 2 else k // 2)) * step
        ang = best[None, :] + offs[:, None]
        a, b = frame(ang)
        box = extents(a, b)
        area = (box[0] - box[1]) * (box[2] - box[3])
        amax, amin, bmax, bmin = (np.take(x, ss_g, axis=1) for x in box)
        off_sides = np.minimum(np.minimum(amax - a, a - amin), np.minimum(bmax - b, b - bmin))
        off = np.add.reduceat(off_sides, starts, axis=1)
        cols = np.arange(len(starts))
        smallest = np.argmin(area, axis=0)
        off[area > AREA_TIE * area[smallest, cols]] = np.inf
        lying = np.argmin(off, axis=0)
        # the smallest box unless its points lie far clearer of its sides than of another's
        gain = OFF_GAIN if span == np.pi / 2 else 1.0  # the fine search: within the box's axes
        pick = np.where(off[lying, cols] < gain * off[smallest, cols], lying, smallest)
        best = ang[pick, cols]
    amax, amin, bmax, bmin = (x[0] for x in extents(*frame(best[None, :])))
    ea, eb = amax - amin, bmax - bmin
    ma, mb = 0.5 * (amax + amin), 0.5 * (bmax + bmin)
    swap = eb > ea  # theta along the longer side
    th_g = np.where(swap, best + 0.5 * np.pi, best)
    c, s_ = np.cos(best), np.sin(best)
    center = np.zeros((n_sec, 2))
    theta = np.zeros(n_sec)
    extent = np.zeros((n_sec, 2))
    center[ids] = np.stack([c * ma - s_ * mb, s_ * ma + c * mb], axis=1)
    theta[ids] = th_g
    extent[ids] = np.stack([np.maximum(ea, eb), np.minimum(ea, eb)], axis=1)
    return center, theta, extent, cnt


def fit_ideal_section(
    q: np.ndarray,
    hw0: float,
    hh0: float,
    r0: float,
    clip_mm: float = 0.06,
    max_points: int = 40_000,
    iterations: int = 12,
) -> tuple[float, float, float, float]:
    """Ideal rounded rectangle for points q (m, 2) already in their sections' rectangle frames.

    Gauss-Newton on (hw, hh, r) with Tukey weights, from the start (hw0, hh0, r0) (percentiles of
    the section boxes). Returns (hw, hh, r, rms_mm).
    """
    if len(q) > max_points:
        q = q[np.linspace(0, len(q) - 1, max_points).astype(int)]
    a = np.abs(q)
    p = np.array([hw0, hh0, min(r0, 0.95 * min(hw0, hh0))], dtype=float)
    for it in range(iterations):
        dx, dy, corner, dn, xside, res = _rr_parts(a, *p)
        jhw = np.where(corner, -dx / dn, np.where(xside, -1.0, 0.0))
        jhh = np.where(corner, -dy / dn, np.where(xside, 0.0, -1.0))
        jr = np.where(corner, (dx + dy) / dn - 1.0, 0.0)
        clip = max(clip_mm, 0.5 * 0.5**it)
        z = res / clip
        w = np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 2, 0.0)
        J = np.stack([jhw, jhh, jr], axis=1)
        A = (J * w[:, None]).T @ J + 1e-9 * np.eye(3)
        step = -np.linalg.solve(A, (J * w[:, None]).T @ res)
        p = p + np.clip(step, -0.3, 0.3)
        p[2] = float(np.clip(p[2], 0.0, 0.999 * min(p[0], p[1])))
    hw, hh, r = p
    res = _rr_parts(a, hw, hh, r)[-1]
    inl = np.abs(res) < clip_mm
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("inf")
    return float(hw), float(hh), float(r), rms


def toward_unseen(
    uv: np.ndarray,
    sec: np.ndarray,
    center: np.ndarray,
    theta: np.ndarray,
    extent: np.ndarray,
    size_mm: tuple[float, float],
    min_lean_mm: float = 0.1,
) -> np.ndarray:
    """Box centers (n_sec, 2) mm moved toward what their sections did not see.

    A box (center, theta of its longer side, extent (longer, shorter) mm: :func:`box_poses`)
    of a section seen from one side is short of the section's size (size_mm: full width,
    height) along a side, and its center lies toward the part it saw; the points' centroid
    (uv (m, 2) mm of sections sec (m,)) leans the same way. So along each box side that falls
    short, the center moves by half the shortfall away from the centroid, where the centroid
    leans by min_lean_mm or more (a contour seen whole or in scattered holes leans by less).
    """
    n_sec = len(center)
    cnt = np.maximum(np.bincount(sec, minlength=n_sec), 1)
    mean = np.stack([np.bincount(sec, weights=uv[:, k], minlength=n_sec) / cnt for k in (0, 1)], 1)
    axes = np.stack([np.cos(theta), np.sin(theta)], 1), np.stack([-np.sin(theta), np.cos(theta)], 1)
    out = center.copy()
    for k, axis in enumerate(axes):
        lean = np.sum((mean - center) * axis, axis=1)
        short = np.maximum(size_mm[k] - extent[:, k], 0.0)
        move = np.where(np.abs(lean) >= min_lean_mm, -np.sign(lean) * 0.5 * short, 0.0)
        out += move[:, None] * axis
    return out

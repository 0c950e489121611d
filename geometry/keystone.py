"""The wire's section as it is: a keystone at every station, fitted with the nominal as a prior.

A bent rectangular wire keeps no rectangle: in a bend the side across the bending plane widens
toward the die and narrows away from it (a keystone), the sides thin or thicken, a stripped leg
end has lost its coating, and a scanner sees only part of the contour. So every station (a cut
of :mod:`geometry.cuts`) gets its own shape:

    half width ``hw`` (at y = 0), half height ``hh`` (at x = 0), tapers ``tx`` and ``ty``:
    the flanks are the lines |x| = hw - ty y, the flats |y| = hh - tx x, all four edges rounded
    with the part's one edge radius ``r``

in the station's frame q = (x along its width axis a_w, y along a_h), mm, origin at its center.
The center is the mid-width, mid-height point of the section as bent: this is the centerline.
A station's shape is the array (n_sec, 4) float ``(hw, hh, tx, ty)`` (mm, mm, 1, 1).

:func:`fit_keystones` is a robust (Tukey) Gauss-Newton on the signed distance of the points to
their station's keystone (:mod:`geometry.contour`), for pose (center (2) mm, angle theta rad)
and shape at once, all stations in one batch, with a weak Gaussian prior on the shape around a
reference (the straights' section, or the nominal wire): a side seen by hundreds of points
outweighs the prior by far, a side never seen is set by it. The prior's two half sizes share a
common offset (a stripped or thicker coating moves all four sides), so a station that sees its
height but one flank only still places its mid-width right. :func:`coverage` says how much of
each contour was seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from geometry import rows
from geometry.contour import Distance, keystone_distance
from geometry.halves import Half, in_halves

#: the prior, as standard deviations (mm for the sizes, 1 for the tapers): a common offset of
#: both half sizes, each half size alone, each taper; NOISE_MM scales it against the data
PRIOR_OFFSET_MM = 0.1
PRIOR_SIZE_MM = 0.02
PRIOR_TAPER_STRAIGHT = 0.005
NOISE_MM = 0.01
#: the points on a face must spread this far along it (variance, mm^2) to give its own tilt
FACE_SPREAD_MM2 = 0.02


@dataclass
class Keystones:
    """Poses and shapes of n_sec stations: center (n, 2) mm, theta (n,) rad, shape (n, 4)
    (hw, hh, tx, ty), rms (n,) mm of the inliers, inliers (n,) int."""

    center: np.ndarray
    theta: np.ndarray
    shape: np.ndarray
    rms: np.ndarray
    inliers: np.ndarray


def frame_points(
    uv: np.ndarray, center: np.ndarray, theta: np.ndarray, sec: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points uv (m, 2) mm in their sections' planes -> (q (m, 2) mm in the stations' frames,
    cos (m,), sin (m,) of their theta)."""
    cs, sn = np.take(np.cos(theta), sec), np.take(np.sin(theta), sec)
    d = uv - rows.take(center, sec)
    q = np.empty_like(d)
    q[:, 0], q[:, 1] = cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1]
    return q, cs, sn


def prior_precision(taper_sd: np.ndarray) -> np.ndarray:
    """(n_sec, 4, 4) precision of the shape prior on (hw, hh, tx, ty), in units of NOISE_MM^-2
    per point (so it adds to the data's normal equations as a fraction of one point); taper_sd
    (n_sec, 2): the standard deviations of (tx, ty)."""
    cov = np.zeros((len(taper_sd), 4, 4))
    cov[:, :2, :2] = PRIOR_OFFSET_MM**2
    cov[:, 0, 0] += PRIOR_SIZE_MM**2
    cov[:, 1, 1] += PRIOR_SIZE_MM**2
    cov[:, 2, 2], cov[:, 3, 3] = taper_sd[:, 0] ** 2, taper_sd[:, 1] ** 2
    return NOISE_MM**2 * np.linalg.inv(cov)


def taper_sd(
    curvature: np.ndarray,
    a_w: np.ndarray,
    a_h: np.ndarray,
    half_sizes: tuple[float, float],
    spacing_mm: float,
    reach_mm: float = 2.0,
) -> np.ndarray:
    """The prior's standard deviations (n, 2) of the tapers (tx, ty) of n consecutive stations
    spacing_mm apart with curvature vectors (n, 3) 1/mm and axes a_w, a_h (n, 3): a wire keeps
    its section in a straight (PRIOR_TAPER_STRAIGHT), while a bend may taper the side across
    its plane by up to twice its half size times the curvature (a keystone of nu = 2), as far as
    reach_mm beyond where the (smoothed, so underestimated) curvature says it is."""
    hw, hh = half_sizes
    k = np.stack(
        [np.abs(np.sum(curvature * a_w, axis=1)), np.abs(np.sum(curvature * a_h, axis=1))], 1
    )  # a w bend tapers the flats (tx), an h bend the flanks (ty)
    half = max(int(round(reach_mm / spacing_mm)), 1)
    if len(k) > 2 * half:
        pad = np.pad(k, ((half, half), (0, 0)), mode="edge")
        k = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1, axis=0).max(axis=-1)
    return PRIOR_TAPER_STRAIGHT + 2.0 * k * np.array([hh, hw])


def _normal_equations(
    jac: np.ndarray, res: np.ndarray, w: np.ndarray, sec: np.ndarray, n_sec: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per station sum(w J^T J) (n_sec, p, p) and sum(w J res) (n_sec, p) of jac (p, m) (one
    row per parameter); sec (m,) sorted (the cuts' order), so each station's rows are one run."""
    p = jac.shape[0]
    iu, ju = np.triu_indices(p)
    jw = jac * w
    prod = np.empty((len(iu) + p, len(res)))
    for k, (i, j) in enumerate(zip(iu, ju)):
        np.multiply(jw[i], jac[j], out=prod[k])
    np.multiply(jw, res, out=prod[len(iu) :])
    starts = np.flatnonzero(np.r_[True, sec[1:] != sec[:-1]]) if len(sec) else np.zeros(0, int)
    sums = np.zeros((prod.shape[0], n_sec))
    if len(starts):
        sums[:, sec[starts]] = np.add.reduceat(prod, starts, axis=1)
    a = np.empty((n_sec, p, p))
    a[:, iu, ju] = sums[: len(iu)].T
    a[:, ju, iu] = sums[: len(iu)].T
    return a, sums[len(iu) :].T


@dataclass
class Fit:
    """A fit's result: the stations (:class:`Keystones`), the points q (m, 2) mm in their frames
    and their :class:`Distance` (no Jacobian) to the fitted keystones."""

    stations: Keystones
    q: np.ndarray
    dist: Distance


def fit_keystones(
    uv: np.ndarray,
    sec: np.ndarray,
    n_sec: int,
    r: float,
    start: Keystones,
    reference: np.ndarray,
    tapers_sd: np.ndarray,
    clips_mm: tuple[float, ...] = (0.3, 0.15, 0.08, 0.06),
    halves: bool = True,
) -> Fit:
    """Robust pose and shape of every station's keystone.

    uv (m, 2) mm, sec (m,) int sorted: the cut points (:class:`geometry.cuts.Cuts`); r: edge
    radius mm; start: poses and shapes to start from (n_sec rows); reference (n_sec, 4) or
    (4,): the prior's mean shape. One Gauss-Newton step per clip (mm) of the Tukey weights; the
    rms and inliers are scored with the last clip. A station with fewer than 6 inliers keeps its
    start. Returns :class:`Fit`. halves: the stations fitted as two halves on two threads
    (:mod:`geometry.halves`; the same result).
    """
    if halves:
        ref = np.broadcast_to(np.asarray(reference, dtype=float), (n_sec, 4))

        def half(h: Half) -> Fit:
            st = h.stations
            part = Keystones(
                start.center[st], start.theta[st], start.shape[st], np.zeros(0), np.zeros(0)
            )
            return fit_keystones(uv[h.points], h.sec, h.n_sec, r, part, ref[st], tapers_sd[st],
                                 clips_mm, halves=False)  # fmt: skip

        return _joined(in_halves(half, sec, n_sec))
    c = np.array(start.center, dtype=float, copy=True)
    th = np.array(start.theta, dtype=float, copy=True)
    s = np.array(start.shape, dtype=float, copy=True)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), (n_sec, 4))
    prior = prior_precision(tapers_sd)
    for clip in clips_mm:
        q, cs, sn = frame_points(uv, c, th, sec)
        dist = keystone_distance(q, s, sec, r, positions=False)
        assert dist.jac is not None
        g = dist.grad
        z = dist.sd / clip
        w = np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 2, 0.0)
        jac = np.empty((7, len(q)))
        jac[0] = -(cs * g[:, 0] - sn * g[:, 1])
        jac[1] = -(sn * g[:, 0] + cs * g[:, 1])
        jac[2] = g[:, 0] * q[:, 1] - g[:, 1] * q[:, 0]
        jac[3:] = dist.jac[:, :4].T
        a, b = _normal_equations(jac, dist.sd, w, sec, n_sec)
        a[:, 3:, 3:] += prior
        b[:, 3:] += np.einsum("ni,nij->nj", s - ref, prior)
        a += 1e-9 * np.eye(7)
        step = -np.linalg.solve(a, b[..., None])[..., 0]
        ok = np.bincount(sec, weights=(w > 0).astype(float), minlength=n_sec) >= 6
        step[~ok] = 0.0
        step[:, :2] = np.clip(step[:, :2], -0.5, 0.5)
        step[:, 2] = np.clip(step[:, 2], -0.3, 0.3)
        step[:, 3:5] = np.clip(step[:, 3:5], -0.3, 0.3)
        step[:, 5:] = np.clip(step[:, 5:], -0.1, 0.1)
        c += step[:, :2]
        th += step[:, 2]
        s += step[:, 3:]
    q = frame_points(uv, c, th, sec)[0]
    dist = keystone_distance(q, s, sec, r, jacobian=False)
    inl = np.abs(dist.sd) < clips_mm[-1]
    n_in = np.bincount(sec, weights=inl.astype(float), minlength=n_sec)
    ss = np.bincount(sec, weights=np.where(inl, dist.sd**2, 0.0), minlength=n_sec)
    rms = np.sqrt(ss / np.maximum(n_in, 1.0))
    return Fit(Keystones(c, th, s, rms, n_in.astype(int)), q, dist)


def _joined(fits: list[Fit]) -> Fit:
    """The fits of consecutive batches of stations (no Jacobians) as one."""
    if len(fits) == 1:
        return fits[0]

    def cat(parts: list[Any], names: tuple[str, ...]) -> list[np.ndarray]:
        return [np.concatenate([getattr(p, n) for p in parts]) for n in names]

    fields = ("center", "theta", "shape", "rms", "inliers")
    stations = Keystones(*cat([f.stations for f in fits], fields))
    sd, grad, feature, along = cat([f.dist for f in fits], ("sd", "grad", "feature", "along"))
    q = np.concatenate([f.q for f in fits])
    return Fit(stations, q, Distance(sd, grad, None, feature, along))


def fit_edge_radius(
    q: np.ndarray,
    feature: np.ndarray,
    sec: np.ndarray,
    k: Keystones,
    sides: np.ndarray,
    r0: float,
    clip_mm: float = 0.15,
    max_points: int = 20_000,
) -> float:
    """The part's one edge radius (mm) for the stations' poses and shapes k fixed: a robust
    Gauss-Newton, from r0, on the points of the corner arcs whose two sides the station saw
    (sides (n_sec, 4) bool, :class:`geometry.contour_coverage.Coverage`; an arc alone trades
    its radius against the unseen side's position), at most max_points of the points q (m, 2)
    mm in the frames of their stations sec (feature (m,): their places on the keystones with
    r0, :class:`Distance`)."""
    if len(q) > max_points:
        pick = np.linspace(0, len(q) - 1, max_points).astype(int)
        q, feature, sec = q[pick], feature[pick], sec[pick]
    r = float(r0)
    corner = np.clip(feature - 4, 0, 3)
    both = sides[sec, corner] & sides[sec, (corner + 1) % 4]
    arc = (feature >= 4) & both
    q, sec = q[arc], sec[arc]
    if len(q) < 50:
        return r
    for _ in range(3):
        dist = keystone_distance(q, k.shape, sec, r, positions=False)
        assert dist.jac is not None
        z = dist.sd / clip_mm
        w = np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 2, 0.0)
        jr = dist.jac[:, 4]
        step = -float(np.sum(w * jr * dist.sd) / max(float(np.sum(w * jr * jr)), 1e-12))
        r = float(np.clip(r + np.clip(step, -0.2, 0.2), 0.0, 0.95 * float(k.shape[:, 1].min())))
    return r


def face_positions(
    dist: Distance,
    sec: np.ndarray,
    shape: np.ndarray,
    inlier: np.ndarray,
    q: np.ndarray,
    leaning: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each station's four faces lie at its mid lines and how they lie against their model
    lines: (at (n_sec, 4) mm: x of the right and left flank at y = 0, y of the top and bottom
    flat at x = 0, in face order 0 right, 1 top, 2 left, 3 bottom; seen (n_sec, 4) bool; tilt
    (n_sec, 4): the slope of the face's points against its model line, rad).

    A face lies where its model line (shape (n_sec, 4)) lies plus the mean residual of the
    inlier points q (m, 2) mm on the middle of that face's flat (clear of the edges' arcs, whose
    shape a bent wire does not keep), taken at the mid line along the regression of the
    residuals over the face where they spread over FACE_SPREAD_MM2 (variance) of it and the
    face may lean (leaning (n_sec, 2) bool per pair, flanks and flats: a bend's taper; None:
    all), else at their mean (a face seen in part places it too). Its tilt is that
    regression's slope.
    """
    n_sec = len(shape)
    mid = np.flatnonzero(inlier & (dist.feature < 4) & (dist.along > 0.1) & (dist.along < 0.9))
    feature = np.take(dist.feature, mid)
    key = np.take(sec, mid) * 4 + feature
    u = np.where(feature % 2 == 0, np.take(q[:, 1], mid), np.take(q[:, 0], mid))  # along the face
    res = np.take(dist.sd, mid)
    n, su, suu, sr, sur = (
        np.bincount(key, weights=w, minlength=4 * n_sec).reshape(n_sec, 4)
        for w in (np.ones_like(u), u, u * u, res, u * res)
    )
    seen = n >= 3
    det = n * suu - su * su
    # a face seen over enough of its length gives its own tilt; a short stretch, the model's
    spread = seen & (det > FACE_SPREAD_MM2 * np.maximum(n, 1) ** 2)
    if leaning is not None:
        spread &= leaning[:, [0, 1, 0, 1]]
    safe = np.where(spread, det, 1.0)
    tilt = np.where(spread, (n * sur - su * sr) / safe, 0.0)
    level = np.where(spread, (sr * suu - su * sur) / safe, sr / np.maximum(n, 1))
    half = shape[:, [0, 1, 0, 1]]
    at = (half + np.where(seen, level, 0.0)) * np.array([1.0, 1.0, -1.0, -1.0])
    return at, seen, tilt

"""Curve math along a sampled centerline: uniform resampling, smoothed derivatives, and the
rotation-minimizing frame.

Points are (m, 3) float, mm, ordered along the curve; tangents are unit (m, 3); curvature
vectors are (m, 3), 1/mm.
"""

from __future__ import annotations

import math

import numpy as np

from geometry.smoothing import savgol

#: smoothing length of the derivatives, mm
SMOOTH_MM = 1.2


def arc_length(poly: np.ndarray) -> np.ndarray:
    """Cumulative arc length (k,) mm along a polyline (k, 3) mm, from 0."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]


def resample(poly: np.ndarray, spacing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Polyline (k, 3) -> points at uniform arc-length spacing (m, 3) and their arc (m,) mm."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-9]
    poly = poly[keep]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    n = max(int(round(s[-1] / spacing_mm)), 3)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, poly[:, j]) for j in range(3)], 1), t


def derivatives(
    points: np.ndarray, spacing_mm: float, smooth_mm: float = SMOOTH_MM
) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (m, 3) and curvature vectors (m, 3) 1/mm of uniformly spaced points."""
    win = max(int(round(smooth_mm / spacing_mm)) * 2 + 1, 5)
    win = min(win, (len(points) // 2) * 2 - 1)
    order = 3 if win > 5 else 2
    d1 = savgol(points, win, order, deriv=1, delta=spacing_mm)
    d2 = savgol(points, win, order, deriv=2, delta=spacing_mm)
    sp = np.linalg.norm(d1, axis=1, keepdims=True)
    t = d1 / sp
    k = (d2 - np.sum(d2 * t, axis=1, keepdims=True) * t) / sp**2
    return t, k


def transport_frame(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-minimizing frame (double reflection) along unit tangents (m, 3) -> e1, e2 = t x e1."""
    t0 = t[0]
    seed = np.eye(3)[int(np.argmin(np.abs(t0)))]
    r = seed - np.dot(seed, t0) * t0
    rx, ry, rz = (r / np.linalg.norm(r)).tolist()
    # what a step does to the tangents does not depend on the frame: for all steps at once
    # (elementwise, the same floats as a step at a time), the frame's own loop does the rest
    t_i, t_next = t[:-1], t[1:]
    # the points' step direction is approximated by the tangents' mean (uniform spacing)
    v = t_next + t_i
    c1 = _dots(v, v)
    with np.errstate(divide="ignore", invalid="ignore"):  # (c1 ~ 0: a step the loop skips)
        f_t = 2.0 * _dots(v, t_i) / c1
    # the plane of the second reflection: normal to t_{i+1} - (t_i reflected in v's plane)
    w = t_next - (t_i - f_t[:, None] * v)
    c2 = _dots(w, w)
    out = [(rx, ry, rz)]
    # a loop over centerline samples (not vertices): ~1000 steps of float arithmetic
    steps = zip(v.tolist(), c1.tolist(), w.tolist(), c2.tolist(), t_next.tolist())
    for (vx, vy, vz), c1_i, (wx, wy, wz), c2_i, (ux, uy, uz) in steps:
        if c1_i < 1e-12:
            out.append((rx, ry, rz))
            continue
        # reflect in the plane normal to v, then in the plane normal to w
        f = 2.0 * (vx * rx + vy * ry + vz * rz) / c1_i
        rlx, rly, rlz = rx - f * vx, ry - f * vy, rz - f * vz
        if c2_i > 1e-24:
            f = 2.0 * (wx * rlx + wy * rly + wz * rlz) / c2_i
            rx, ry, rz = rlx - f * wx, rly - f * wy, rlz - f * wz
        else:
            rx, ry, rz = rlx, rly, rlz
        # keep it exactly normal to the new tangent and of unit length
        f = rx * ux + ry * uy + rz * uz
        rx, ry, rz = rx - f * ux, ry - f * uy, rz - f * uz
        nn = math.sqrt(rx * rx + ry * ry + rz * rz)
        rx, ry, rz = rx / nn, ry / nn, rz / nn
        out.append((rx, ry, rz))
    e1 = np.asarray(out)
    return e1, np.cross(t, e1)


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products (m,) of a, b (m, 3), summed left to right as Python sums
    ``ax * bx + ay * by + az * bz``."""
    return (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]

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
    m = len(t)
    e1 = np.empty_like(t)
    t0 = t[0]
    seed = np.eye(3)[int(np.argmin(np.abs(t0)))]
    r = seed - np.dot(seed, t0) * t0
    e1[0] = r / np.linalg.norm(r)
    tl = t.tolist()
    rx, ry, rz = e1[0]
    out = [(rx, ry, rz)]
    # a loop over centerline samples (not vertices): ~1000 steps of float arithmetic
    for i in range(m - 1):
        tx, ty, tz = tl[i]
        ux, uy, uz = tl[i + 1]
        # the points' step direction is approximated by the tangents' mean (uniform spacing)
        vx, vy, vz = ux + tx, uy + ty, uz + tz
        c1 = vx * vx + vy * vy + vz * vz
        if c1 < 1e-12:
            out.append((rx, ry, rz))
            continue
        # reflect in the plane normal to v, then in the plane normal to (t_{i+1} - t_i reflected)
        f = 2.0 * (vx * rx + vy * ry + vz * rz) / c1
        rlx, rly, rlz = rx - f * vx, ry - f * vy, rz - f * vz
        f = 2.0 * (vx * tx + vy * ty + vz * tz) / c1
        tlx, tly, tlz = tx - f * vx, ty - f * vy, tz - f * vz
        wx, wy, wz = ux - tlx, uy - tly, uz - tlz
        c2 = wx * wx + wy * wy + wz * wz
        if c2 > 1e-24:
            f = 2.0 * (wx * rlx + wy * rly + wz * rlz) / c2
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

"""A bend's half width across its bending plane, measured from the plane of its legs.

Both straights beside a bend lie in its bending plane, and their sections are the wire's (no
bend narrows them): where a part on a table shows one of the two faces across that plane (the
other lies on the table), the legs' centers, placed with the nominal's size, still lie on the
plane, while the bend's own stations, placed the same way, are off it by half the bend's
narrowing. So the seen face's distance from the legs' plane, as a line over the coordinate
toward the curvature center, is the bend's half width across its plane (the section is
symmetric about that plane): no station frame's tilt enters it, nor the nominal's size in
the bend. Used by :mod:`geometry.bent_section` for a bend seen from one side across its plane.

Coordinates: a station's profile points (x, y) mm about its center (``Stations.profile``),
turned toward the curvature center, their directions ``Stations.profile_axes``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.centerline import Stations

#: the legs' stations taken on each side: from this far beyond the bend's tangent points (mm;
#: where its section has faded into the wire's) ...
LEG_FROM_MM = 1.5
#: ... to this far (mm)
LEG_TO_MM = 8.0
#: each leg needs this many stations, and their curvature below this (1/mm: a radius of 50 mm)
MIN_LEG_STATIONS = 6
MAX_LEG_CURVATURE = 0.02
#: the legs' centers must leave their common line by this much (rms, mm) to lay a plane (a
#: shallow bend's legs are one line, any plane through it fits)
MIN_SPREAD_MM = 0.2
#: the legs' centers' rms off their plane (mm) above which they are no plane (a torsion, a
#: bend beside)
MAX_LEG_RMS_MM = 0.03


@dataclass(frozen=True)
class SeenFace:
    """The seen face across the bending plane as a line of the half width over the coordinate
    toward the curvature center: half_mm at the mid line, slope per mm, the points and stations
    that place it, and how far toward each side its points reach (reach_in_mm toward the
    center, reach_out_mm away from it, both positive)."""

    half_mm: float
    slope: float
    n_points: int
    n_stations: int
    reach_in_mm: float
    reach_out_mm: float


def leg_plane(
    st: Stations, curvature: np.ndarray, arc_in_mm: float, arc_out_mm: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The plane (a point (3,) mm, its unit normal (3,)) through the centers of the valid
    stations of the legs beside the bend between arc_in_mm and arc_out_mm (curvature (k,) 1/mm
    at those stations); None where a leg is too short, the legs are one line or no plane."""
    beyond = np.maximum(arc_in_mm - st.arc_mm, st.arc_mm - arc_out_mm)
    leg = st.valid & (beyond >= LEG_FROM_MM) & (beyond <= LEG_TO_MM)
    leg &= curvature < MAX_LEG_CURVATURE
    before, after = leg & (st.arc_mm < arc_in_mm), leg & (st.arc_mm > arc_out_mm)
    if before.sum() < MIN_LEG_STATIONS or after.sum() < MIN_LEG_STATIONS:
        return None
    pts = st.centers_mm[leg]
    p0 = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - p0, full_matrices=False)
    spread, rms = sv[1:] / np.sqrt(len(pts))
    if spread < MIN_SPREAD_MM or rms > MAX_LEG_RMS_MM:
        return None
    return p0, vt[2]


def seen_face(
    st: Stations,
    core: np.ndarray,
    row: int,
    plane: tuple[np.ndarray, np.ndarray],
    half_across_mm: float,
    flat_end_mm: float,
) -> SeenFace | None:
    """The seen face across the bending plane of the core stations (row 0: the flanks are
    that face's pair, 1 the flats) from their profile points, measured from the plane (see
    :func:`leg_plane`): the points on its flat (within flat_end_mm of the mid line toward the
    center, beyond half of half_across_mm from the plane) on the side with more of them, a
    robust line; None where fewer than 20 points on 3 stations place it."""
    rows = st.profile[np.isin(st.profile[:, 0], core)]
    station = rows[:, 0].astype(int)
    axes = st.profile_axes[station]
    pts = st.centers_mm[station] + rows[:, 1:2] * axes[:, 0] + rows[:, 2:3] * axes[:, 1]
    across = (pts - plane[0]) @ plane[1]
    toward = rows[:, 2] if row == 0 else rows[:, 1]
    on_flat = (np.abs(toward) < flat_end_mm) & (np.abs(across) > 0.5 * half_across_mm)
    side = 1.0 if np.sum(on_flat & (across > 0)) >= np.sum(on_flat & (across < 0)) else -1.0
    keep = on_flat & (side * across > 0)
    u, v, s = toward[keep], side * across[keep], station[keep]
    fit = _robust_line(u, v)
    if fit is None or len(np.unique(s)) < 3:
        return None
    (c0, c1), inlier = fit
    return SeenFace(
        float(c0),
        float(c1),
        int(inlier.sum()),
        len(np.unique(s[inlier])),
        float(max(u[inlier].max(), 0.0)),
        float(max(-u[inlier].min(), 0.0)),
    )


def _robust_line(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """v = c0 + c1 u fitted to (m,) mm, points beyond 3 robust sigmas (0.01 mm at least)
    dropped over three rounds: ((c0, c1), inlier (m,) bool), or None with fewer than 20."""
    inlier = np.ones(len(u), bool)
    coef = np.zeros(2)
    for _ in range(3):
        if inlier.sum() < 20 or np.ptp(u[inlier]) < 0.5:
            return None
        coef = np.polynomial.polynomial.polyfit(u[inlier], v[inlier], 1)
        res = v - (coef[0] + coef[1] * u)
        sigma = max(1.4826 * float(np.median(np.abs(res[inlier]))), 0.01)
        inlier = np.abs(res) < 3.0 * sigma
    return coef, inlier

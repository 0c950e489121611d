"""Scalar features of the design elements (paper 4.3.3).

- Straights: regression lines (centroid, direction) through the interior of each straight, away
  from the bend transitions (FIT_MARGIN_MM) and from the rebuilt leg ends.
- Bend angle: the spatial angle between the regression lines of its two bounding straights; the
  curvature integral (signed, in the bend plane) is kept as a consistency check.
- Bend radius: the bend's samples projected to the regression plane of the two lines; a fillet
  (line - circular arc - line, tangent to both lines) is fitted for its one free parameter, the
  centerline radius. Using the transitions too makes short arcs as well determined as long ones.
  radius_mm (inner, as scanned) = centerline radius - extent / 2.
- Straight lengths: between the tangent points of the fillets (and the leg ends).
- Axis: where the curvature direction lies in the section frame (h: along a_h, w: along a_w).
- rotation_deg: signed angle about the straight between two bends, from the previous bend's
  curvature direction at its exit to this bend's at its entry (0 for the first bend).
- Torsions: a ramp of the section angle inside a straight (:func:`geometry.segment.torsion_ramp`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from geometry.centerline import WireCenterline
from geometry.errors import ScanError
from geometry.segment import Region, torsion_ramp

FIT_MARGIN_MM = 0.6        # beyond the curvature-threshold edge of a bend
MIN_LINE_MM = 1.5
TANGENT_MARGIN_MM = 0.5    # second-round lines: from the fillets' tangent points
FILLET_SIDE_MM = 1.5       # straight taken into a fillet fit on each side


@dataclass
class Line:
    center: np.ndarray     # (3,) mm
    direction: np.ndarray  # (3,) unit, along the traversal
    i0: int                # fitted sample range (inclusive)
    i1: int


def fit_line(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares line through (m, 3): centroid and unit direction (oriented first -> last)."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    d = vt[0]
    return c, (d if np.dot(p[-1] - p[0], d) >= 0 else -d)


def straight_lines(cl: WireCenterline, regs: list[Region]) -> list[Line]:
    """Regression line of every straight region (interior, measured sections only)."""
    s = cl.arc_mm
    lines = []
    for r in regs:
        if r.kind != "S":
            continue
        # leg ends: skip the last measured millimetre too (end-face cuts)
        iv = np.flatnonzero(cl.valid)
        lo = s[r.i0] + FIT_MARGIN_MM if r.i0 > 0 else s[iv[0]] + 1.0
        hi = s[r.i1] - FIT_MARGIN_MM if r.i1 < len(s) - 1 else s[iv[-1]] - 1.0
        sel = np.flatnonzero((s >= lo) & (s <= hi) & cl.valid)
        if len(sel) < 5 or s[sel[-1]] - s[sel[0]] < MIN_LINE_MM:
            # a very short straight: take what there is between the bends
            sel = np.arange(r.i0, r.i1 + 1)
            sel = sel[cl.valid[sel]] if cl.valid[sel].sum() >= 3 else sel
            if len(sel) < 2:
                raise ScanError("a straight between two bends is too short to measure")
        c, d = fit_line(cl.points_mm[sel])
        lines.append(Line(c, d, int(sel[0]), int(sel[-1])))
    return lines


def _closest_points(l1: Line, l2: Line) -> tuple[np.ndarray, np.ndarray]:
    d1, d2 = l1.direction, l2.direction
    w0 = l1.center - l2.center
    a, b, c = 1.0, float(d1 @ d2), 1.0
    d, e = float(d1 @ w0), float(d2 @ w0)
    den = a * c - b * b
    if den < 1e-12:
        return l1.center, l2.center
    t1 = (b * e - c * d) / den
    t2 = (a * e - b * d) / den
    return l1.center + t1 * d1, l2.center + t2 * d2


def fillet_radius(pts2: np.ndarray, theta: float) -> tuple[float, float]:
    """Centerline radius of a fillet between the x axis (in) and the line through 0 at angle theta.

    pts2: (m, 2) mm, the bend's points in the plane with the lines' intersection at the origin,
    the incoming line along -x -> 0, the outgoing along (cos theta, sin theta), theta in (0, pi).
    Returns (rho_mm, standard error mm). A shallow bend's radius is ill-determined: the arc's
    offset from the lines' corner is rho (1 / cos(theta / 2) - 1), 0.4 % of rho at 10 deg.
    """
    u1 = np.array([1.0, 0.0])
    u2 = np.array([math.cos(theta), math.sin(theta)])
    m = (u2 - u1) / np.linalg.norm(u2 - u1)
    half = 0.5 * theta
    n2 = np.array([-u2[1], u2[0]])

    def cost(rho: float) -> float:
        tl = rho * math.tan(half)
        c = m * rho / math.cos(half)
        p = pts2
        before = p[:, 0] <= -tl
        after = (p @ u2) >= tl
        d_arc = np.abs(np.linalg.norm(p - c, axis=1) - rho)
        d1 = np.abs(p[:, 1])
        d2 = np.abs(p @ n2)
        d = np.where(before, d1, np.where(after, d2, d_arc))
        return float(np.sum(np.minimum(d, 0.2) ** 2))

    # coarse grid then a bounded refinement (the cost is smooth near its minimum)
    grid = np.geomspace(0.3, 200.0, 36)
    vals = [cost(g) for g in grid]
    k = int(np.argmin(vals))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-5})
    rho = float(res.x)
    # standard error from the cost's curvature at the minimum (residual variance per point)
    h = max(1e-3 * rho, 1e-3)
    c0, cp, cm = cost(rho), cost(rho + h), cost(max(rho - h, 1e-3))
    curv = (cp - 2.0 * c0 + cm) / (h * h)
    var = c0 / max(len(pts2) - 1, 1)
    se = math.sqrt(2.0 * var / curv) if curv > 0 else float("inf")
    return rho, se


def _nearest_arc(cl: WireCenterline, p: np.ndarray) -> float:
    """Arc position (mm) of p (3,) projected on the centerline (nearest sample + along t)."""
    i = int(np.argmin(np.linalg.norm(cl.points_mm - p, axis=1)))
    return float(cl.arc_mm[i] + np.dot(p - cl.points_mm[i], cl.tangents[i]))


def _bend(cl: WireCenterline, r: Region, l1: Line, l2: Line, sel: np.ndarray) -> dict[str, Any]:
    """Angle, fillet, axis and curvature integral of one bend between lines l1 and l2.

    sel: sample indices of the bend's points for the fillet fit (with some straight each side).
    """
    pts = cl.points_mm
    d1, d2 = l1.direction, l2.direction
    theta = math.acos(float(np.clip(d1 @ d2, -1.0, 1.0)))
    p1, p2 = _closest_points(l1, l2)
    v = 0.5 * (p1 + p2)
    b = np.cross(d1, d2)
    b /= np.linalg.norm(b)
    ey = np.cross(b, d1)
    sel = sel[cl.valid[sel]]
    rel = pts[sel] - v
    rho, rho_se = fillet_radius(np.stack([rel @ d1, rel @ ey], axis=1), theta)
    tl = rho * math.tan(0.5 * theta)
    n_in = ey                                  # curvature direction at the entry
    center = v - tl * d1 + rho * n_in
    n_out = np.cross(b, d2)                    # ... and at the exit
    # axis from the section orientation in the bend (samples on the fitted arc)
    ib = np.arange(r.i0, r.i1 + 1)
    on_arc = np.abs(np.linalg.norm(pts[ib] - center, axis=1) - rho) < 0.2
    ib = ib[on_arc] if on_arc.any() else ib
    nrm = center - pts[ib]
    nrm -= np.sum(nrm * cl.tangents[ib], 1, keepdims=True) * cl.tangents[ib]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    along_w = float(np.mean(np.abs(np.sum(nrm * cl.a_w[ib], 1))))
    along_h = float(np.mean(np.abs(np.sum(nrm * cl.a_h[ib], 1))))
    axis = "w" if along_w > along_h else "h"
    # curvature integral, signed in the bend plane: the turning of the smoothed tangent across
    # the bend, 3 mm past each end of the arc (the smoothing spreads the curvature ~1.5 mm)
    step = max(float(np.median(np.diff(cl.arc_mm))), 1e-3)
    seg = np.arange(max(ib[0] - int(3.0 / step), 0), min(ib[-1] + int(3.0 / step) + 1, len(pts)))
    tt = cl.tangents[seg]
    phi = np.unwrap(np.arctan2(tt @ ey, tt @ d1))
    integral = float(np.degrees(phi[-1] - phi[0]))
    return dict(theta=theta, rho=rho, tl=tl, v=v, d1=d1, d2=d2, n_in=n_in, n_out=n_out,
                axis=axis, extent=cl.width_mm if axis == "w" else cl.height_mm,
                integral=integral, axis_alignment=max(along_w, along_h), rho_se=rho_se,
                t_in=v - tl * d1, t_out=v + tl * d2)


def _refit_lines(cl: WireCenterline, lines: list[Line], bend_info: list[dict[str, Any]]
                 ) -> list[Line]:
    """Regression lines again, between the fillets' tangent points (minus TANGENT_MARGIN_MM)."""
    s = cl.arc_mm
    iv = np.flatnonzero(cl.valid)
    out = []
    for j, line in enumerate(lines):
        lo = (_nearest_arc(cl, bend_info[j - 1]["t_out"]) + TANGENT_MARGIN_MM if j > 0
              else s[iv[0]] + 1.0)
        hi = (_nearest_arc(cl, bend_info[j]["t_in"]) - TANGENT_MARGIN_MM if j < len(bend_info)
              else s[iv[-1]] - 1.0)
        sel = np.flatnonzero((s >= lo) & (s <= hi) & cl.valid)
        if len(sel) < 5 or s[sel[-1]] - s[sel[0]] < MIN_LINE_MM:
            out.append(line)
            continue
        c, d = fit_line(cl.points_mm[sel])
        out.append(Line(c, d, int(sel[0]), int(sel[-1])))
    return out


def elements(cl: WireCenterline, regs: list[Region]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Design elements (CONTRACTS.md shape) of a segmented centerline, and per-bend extras.

    Two rounds: lines from the curvature segmentation give the fillets' tangent points; the
    lines are fitted again on the whole straights between the tangent points, then the fillets.
    """
    bends = [r for r in regs if r.kind == "B"]
    s = cl.arc_mm
    pts = cl.points_mm
    lines = straight_lines(cl, regs)
    bend_info = [_bend(cl, r, lines[k], lines[k + 1], np.arange(lines[k].i1, lines[k + 1].i0 + 1))
                 for k, r in enumerate(bends)]
    lines = _refit_lines(cl, lines, bend_info)
    info2 = []
    for k, r in enumerate(bends):
        a0 = _nearest_arc(cl, bend_info[k]["t_in"]) - FILLET_SIDE_MM
        a1 = _nearest_arc(cl, bend_info[k]["t_out"]) + FILLET_SIDE_MM
        sel = np.flatnonzero((s >= a0) & (s <= a1))
        info2.append(_bend(cl, r, lines[k], lines[k + 1], sel))
    bend_info = info2
    # rotations between consecutive bend planes, about the straight between them
    for k, bi in enumerate(bend_info):
        if k == 0:
            bi["rotation"] = 0.0
            continue
        a = bend_info[k - 1]["n_out"]
        c = bi["n_in"]
        t = lines[k].direction
        rot = math.degrees(math.atan2(float(np.dot(np.cross(a, c), t)), float(np.dot(a, c))))
        bi["rotation"] = 180.0 if rot <= -179.999 else rot
    # straight lengths between tangent points (and the leg ends)
    out: list[dict[str, Any]] = []
    nS = len(lines)
    for j, line in enumerate(lines):
        d = line.direction
        if j == 0:
            start = float((pts[0] - line.center) @ d)
            arc0 = float(s[0])
        else:
            bi = bend_info[j - 1]
            start = float((bi["v"] - line.center) @ d) + bi["tl"]
            arc0 = _nearest_arc(cl, bi["t_out"])
        if j == nS - 1:
            end = float((pts[-1] - line.center) @ d)
            arc1 = float(s[-1])
        else:
            bi = bend_info[j]
            end = float((bi["v"] - line.center) @ d) - bi["tl"]
            arc1 = _nearest_arc(cl, bi["t_in"])
        # the twist search window reaches half into the neighbouring bends (their level)
        w0 = arc0 - (0.5 * bend_info[j - 1]["rho"] * bend_info[j - 1]["theta"] if j > 0 else 0.0)
        w1 = arc1 + (0.5 * bend_info[j]["rho"] * bend_info[j]["theta"] if j < nS - 1 else 0.0)
        out.extend(_straight_elements(cl, start, end, arc0, w0, w1))
        if j < len(bend_info):
            bi = bend_info[j]
            out.append({"kind": "B", "angle_deg": math.degrees(bi["theta"]),
                        "radius_mm": bi["rho"] - 0.5 * bi["extent"],
                        "centerline_radius_mm": bi["rho"], "axis": bi["axis"],
                        "rotation_deg": bi["rotation"],
                        "bend_angle_integral_deg": bi["integral"],
                        "arc_length_mm": bi["rho"] * bi["theta"],
                        "radius_se_mm": bi["rho_se"]})
    extras = {"lines": lines, "bends": bend_info}
    return out, extras


def _straight_elements(cl: WireCenterline, start: float, end: float, arc0: float,
                       w0: float, w1: float) -> list[dict[str, Any]]:
    """S (or S, T, S) elements of the straight from line coordinate start to end (mm).

    arc0: arc position of its start; [w0, w1]: arc window for the twist search. The section
    angle theta is taken relative to the rotation-minimizing frame, which does not turn about
    the tangent in straights or bends, so a torsion is a ramp between two levels.
    """
    s = cl.arc_mm
    idx = np.flatnonzero((s >= w0) & (s <= w1) & cl.valid)
    if len(idx) >= 12:
        ramp = torsion_ramp(s[idx], np.degrees(cl.theta_rad[idx]))
        if ramp is not None:
            s0, s1, twist = ramp
            # arc -> line coordinate (exact on the straight); a torsion stays inside it
            l0 = min(max(start + (s0 - arc0), start), end)
            l1 = min(max(start + (s1 - arc0), start), end)
            parts = []
            if l0 - start > 0.05:
                parts.append({"kind": "S", "length_mm": l0 - start})
            parts.append({"kind": "T", "twist_deg": twist, "length_mm": l1 - l0})
            if end - l1 > 0.05:
                parts.append({"kind": "S", "length_mm": end - l1})
            return parts
    return [{"kind": "S", "length_mm": end - start}]

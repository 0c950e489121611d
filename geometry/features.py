"""Scalar features of the design elements (paper 4.3.3).

Two rounds. First, regression lines through the interior of each straight (FIT_MARGIN_MM
beyond the curvature segmentation's bend edges, and clear of the rebuilt leg ends) give every
bend's fillet and so its tangent points; then the lines are fitted again on the whole straight
between the tangent points (less TANGENT_MARGIN_MM) and the fillets once more.

- Bend angle: the spatial angle between the lines of its two bounding straights (in the bend
  plane, so a U reads 180 deg; each line through its seams' steps, :mod:`geometry.seams`, a
  cloud's off its flat faces too, :mod:`geometry.surface_line`); the curvature integral is
  kept as a consistency check. angle_se_deg: its standard error, the two lines' direction
  errors in the bend plane (:func:`geometry.seams.direction_cov`, surface_line's).
- Bend radius: the bend's samples projected to the plane of the two lines (for parallel legs:
  the arc's regression plane); a fillet (line - circular arc - line, tangent to both lines) is
  fitted for its one free parameter, parameterized by its tangent point on the first line.
  Using the transitions too makes short arcs as well determined as long ones.
  radius_mm (inner, as scanned) = centerline radius - extent / 2; radius_se_mm its standard error.
  Given the scan's surface points, the bend's seen inner and outer faces read the radius too
  (:mod:`geometry.face_radius`, independent of where the stations' centers were placed), and
  radius_mm is the two readings' inverse-variance mean (radius_from "centerline+face"); the
  straights end at the tangent points of the fillet of that radius on their lines.
- Straight lengths: between the tangent points of the fillets (and the leg ends).
- Axis: where the curvature direction lies in the section frame (h: along a_h, w: along a_w).
- rotation_deg: signed angle about the straight between two bends, from the previous bend's
  curvature direction at its exit to this bend's at its entry (0 for the first bend).
- Torsions: a ramp of the section angle (relative to the rotation-minimizing frame) inside a
  straight (:func:`geometry.torsion_ramp.torsion_ramp`), searched half into the neighbouring bends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from geometry.bent_section import bend_stations, section_figures
from geometry.centerline import WireCenterline
from geometry.elements import Bend, Element, Straight, Torsion
from geometry.errors import ScanError
from geometry.face_radius import radius_keys, tangent_points
from geometry.seams import angle_se_rad, straight_line
from geometry.segment import Region
from geometry.surface_line import face_line
from geometry.torsion_ramp import torsion_ramp

FIT_MARGIN_MM = 0.6  # beyond the curvature-threshold edge of a bend
MIN_LINE_MM = 1.5
TANGENT_MARGIN_MM = 0.5  # second-round lines: from the fillets' tangent points
FILLET_SIDE_MM = 1.5  # straight taken into a fillet fit on each side
#: the shortest torsion inside a straight, mm: no torsion tool twists over less, while a tight
#: bend's section frames seen from one side wobble by degrees over its first millimetre
MIN_TORSION_MM = 3.0


@dataclass
class Line:
    center: np.ndarray  # (3,) mm
    direction: np.ndarray  # (3,) unit, along the traversal
    i0: int  # fitted sample range (inclusive)
    i1: int
    direction_cov: np.ndarray  # (3, 3) rad^2 (geometry.seams.direction_cov)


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
        fit = straight_line(cl.points_mm[sel])
        lines.append(Line(fit.center, fit.direction, int(sel[0]), int(sel[-1]), fit.direction_cov))
    return lines


def fillet_fit(
    pts2: np.ndarray, p2: np.ndarray, u2: np.ndarray, shifted: bool = False
) -> tuple[float, float, float]:
    """Fillet (line - circular arc - line) between line 1 = the x axis (travel +x) and line 2
    (through p2 (2,), direction u2 (2,) unit), turning left (toward +y).

    The fillet is parameterized by its tangent point s1 on line 1: the center is (s1, rho) and
    tangency to line 2 fixes rho = (n2x s1 - n2 . p2) / (1 - n2y), n2 = the left normal of u2.
    This holds for any turn up to 180 deg and beyond (antiparallel legs: rho = half their
    distance, s1 from the arc). pts2: (m, 2) mm, the bend's points. Returns (s1, rho, rho's
    standard error), mm. A shallow bend's radius is ill-determined: the arc departs from the
    lines' corner by rho (1 / cos(theta / 2) - 1), 0.4 % of rho at 10 deg.

    shifted: the points' arc may also sit off the fillet's circle by a radial offset (fitted, at
    most ARC_SHIFT_MAX_MM, fading over BLEND_MM into the lines: :func:`_arc_shift`), for a bend
    whose centerline is placed from one face of the pair in its plane: the section thins in
    its plane, so that centerline steps by half the thinning across the arc and not along the
    lines, and a fillet held to both would turn the step into a radius change 1 / (1 /
    cos(theta / 2) - 1) times larger (28 times at 30 deg). The offset is kept only where it
    pays its way (the cost falls by SHIFT_GAIN times the residual variance): a free offset
    makes a short arc's radius less certain.
    """
    n2 = np.array([-u2[1], u2[0]])
    den = 1.0 - n2[1]
    if den < 1e-12:
        raise ScanError("a bend's straights are parallel and turn the same way")

    def rho_of(s1: float) -> float:
        return (n2[0] * s1 - float(n2 @ p2)) / den

    held = _fillet_cost(pts2, p2, u2, rho_of, False)
    s1, c_held = _minimize_s1(held, pts2, rho_of)
    cost = held
    if shifted:
        free = _fillet_cost(pts2, p2, u2, rho_of, True)
        s1_free, c_free = _minimize_s1(free, pts2, rho_of)
        var = c_free / max(len(pts2) - 3, 1)
        if c_held - c_free > SHIFT_GAIN * var:
            s1, cost = s1_free, free
    # standard error from the cost's curvature at the minimum (residual variance per point)
    h = 1e-3
    c0, cp, cm = cost(s1), cost(s1 + h), cost(s1 - h)
    curv = (cp - 2.0 * c0 + cm) / (h * h)
    var = c0 / max(len(pts2) - 1, 1)
    se_s1 = math.sqrt(2.0 * var / curv) if curv > 0 else float("inf")
    return s1, rho_of(s1), abs(n2[0] / den) * se_s1


def _fillet_cost(
    pts2: np.ndarray, p2: np.ndarray, u2: np.ndarray, rho_of: Any, shifted: bool
) -> Any:
    """The truncated quadratic cost (mm^2) of the fillet at tangent point s1 for the points
    pts2 (m, 2) mm (see :func:`fillet_fit`), as a function of s1: a float, or an array (g,) of
    tangent points whose costs (g,) come in one batch, each the same float as alone."""
    n2 = np.array([-u2[1], u2[0]])
    p = pts2
    beyond = -((p - p2) @ n2)  # offsets from line 2, whatever s1

    def costs(s1: np.ndarray) -> np.ndarray:
        rho = rho_of(s1)
        c = np.stack([s1, rho], axis=1)  # (g, 2)
        t2 = c - rho[:, None] * n2
        before = p[:, 0] <= s1[:, None]
        past2 = (p - t2[:, None, :]) @ u2
        after = past2 >= 0.0
        # signed offsets (g, m) from the fillet, outward (away from its center) positive
        radial = np.linalg.norm(p - c[:, None, :], axis=-1) - rho[:, None]
        off = np.where(before, -p[:, 1], np.where(after, beyond, radial))
        if shifted:  # the share of the arc's shift each point carries
            carry = np.where(
                before,
                np.clip(1.0 - (s1[:, None] - p[:, 0]) / BLEND_MM, 0.0, 1.0),
                np.where(after, np.clip(1.0 - past2 / BLEND_MM, 0.0, 1.0), 1.0),
            )
            off = off - _arc_shift(off, carry)[:, None] * carry
        out = np.sum(np.minimum(np.abs(off), 0.2) ** 2, axis=1)
        return np.where(rho > 0.05, out, 1e9)

    def cost(s1: float | np.ndarray) -> float | np.ndarray:
        if np.ndim(s1):
            return costs(np.asarray(s1, dtype=float))
        return float(costs(np.array([s1], dtype=float))[0])

    return cost


def _minimize_s1(cost: Any, pts2: np.ndarray, rho_of: Any) -> tuple[float, float]:
    """The tangent point s1 (mm) where rho is positive and below 300 mm that minimizes cost
    (a batched cost: :func:`_fillet_cost`), searched on a grid, then refined; returns (s1, its
    cost)."""
    lo_x, hi_x = float(pts2[:, 0].min()) - 20.0, float(pts2[:, 0].max()) + 20.0
    grid = np.linspace(lo_x, hi_x, 60)
    for _ in range(2):  # coarse, then finer around the best
        rho = rho_of(grid)
        vals = np.where((0.05 < rho) & (rho < 300.0), cost(grid), 1e9)
        k = int(np.argmin(vals))
        lo, hi = grid[max(k - 2, 0)], grid[min(k + 2, len(grid) - 1)]
        grid = np.linspace(lo, hi, 20)
    k = int(np.argmin(cost(grid)))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    s1 = float(res.x)
    return s1, cost(s1)


#: how far the arc may sit off the fillet's circle, mm (see _arc_shift)
ARC_SHIFT_MAX_MM = 0.05
#: over how much of the lines a bend's section change fades out, mm
BLEND_MM = 1.0
#: the fall of the fillet's cost, in residual variances, that a free arc offset must bring
SHIFT_GAIN = 9.0


def _arc_shift(off: np.ndarray, carry: np.ndarray) -> np.ndarray:
    """The radial offsets (g,) mm, outward, of the arc from the fillet's circle that fit the
    points' signed offsets off (g, k) mm, each carrying carry (g, k) of it (one row per tangent
    point): a bend's section thins in its plane and, seen from one side, its center moves by
    half of that across the arc (fading into the straights), not along the lines; a fillet held
    tangent to the lines would turn that step into a radius change many times larger."""
    clipped = np.clip(off, -0.2, 0.2)
    den = np.sum(carry * carry, axis=1)
    few = den < 1.0  # too little of the arc to say
    mean = np.sum(carry * clipped, axis=1) / np.where(few, 1.0, den)
    return np.where(few, 0.0, np.clip(mean, -ARC_SHIFT_MAX_MM, ARC_SHIFT_MAX_MM))


#: a bend's centerline counts as placed from one face when this share of its stations sees one
#: face of the pair in its plane only
ONE_SIDED_SHARE = 0.5


def one_sided_in_plane(cl: WireCenterline, arc_in_mm: float, arc_out_mm: float, axis: str) -> bool:
    """Whether the bend between arc_in_mm and arc_out_mm along cl (bent in direction axis, "h"
    or "w") was seen from one face of the pair in its plane (the flats of an h bend, the
    flanks of a w bend) at ONE_SIDED_SHARE of its stations or more: then its centerline there
    is that face moved in by the straights' half size, off by half the bend's thinning."""
    if cl.stations is None:
        return False
    st = bend_stations(cl, arc_in_mm, arc_out_mm, 1.0)
    st = st[cl.stations.valid[st]]
    if len(st) == 0:
        return False
    pair = 1 if axis == "h" else 0
    return bool(np.mean(cl.stations.sides_seen[st, pair] < 2) >= ONE_SIDED_SHARE)


def _nearest_arc(cl: WireCenterline, p: np.ndarray) -> float:
    """Arc position (mm) of p (3,) projected on the centerline (nearest sample + along t)."""
    i = int(np.argmin(np.linalg.norm(cl.points_mm - p, axis=1)))
    return float(cl.arc_mm[i] + np.dot(p - cl.points_mm[i], cl.tangents[i]))


def _bend(
    cl: WireCenterline, r: Region, l1: Line, l2: Line, sel: np.ndarray, shifted: bool = False
) -> dict[str, Any]:
    """Angle, fillet, axis and curvature integral of one bend between lines l1 and l2.

    sel: sample indices of the bend's points for the fillet fit (with some straight each side);
    shifted: the fillet's arc may sit off its circle (:func:`fillet_fit`).
    """
    pts = cl.points_mm
    d1, d2 = l1.direction, l2.direction
    sel = sel[cl.valid[sel]]
    if len(sel) < 4:
        sel = np.arange(r.i0, r.i1 + 1)
    bp = pts[sel]
    # the bend plane: spanned by the two legs, which turn toward +ey (so an angle below 180
    # deg, whatever the arc's points: a bend seen at 6 to 25 % of its section whose arc the
    # spline bridged had them on the far side, and read 30 deg as 330), or (legs nearly
    # parallel: a U) by the arc, which then says which way it turns
    b = np.cross(d1, d2)
    parallel = np.linalg.norm(b) < 0.1
    if parallel:
        _, _, vt = np.linalg.svd(bp - bp.mean(axis=0), full_matrices=False)
        b = vt[2]
    b = b - np.dot(b, d1) * d1
    b /= np.linalg.norm(b)
    ey = np.cross(b, d1)
    origin = l1.center + np.dot(bp.mean(axis=0) - l1.center, d1) * d1
    if parallel and np.dot(bp.mean(axis=0) - origin, ey) < 0:  # the bend turns toward +ey
        b, ey = -b, -ey
    rel = bp - origin
    pts2 = np.stack([rel @ d1, rel @ ey], axis=1)
    u2 = np.array([d2 @ d1, d2 @ ey])
    u2 /= np.linalg.norm(u2)
    c2 = l2.center - origin
    p2 = np.array([c2 @ d1, c2 @ ey])
    theta = math.atan2(float(u2[1]), float(u2[0]))
    if theta < 0:  # a U bend measured a hair past 180 deg
        theta += 2.0 * math.pi
    s1, rho, rho_se = fillet_fit(pts2, p2, u2, shifted)
    n2 = np.array([-u2[1], u2[0]])
    center = origin + s1 * d1 + rho * ey
    t_in = origin + s1 * d1
    c2d = np.array([s1, rho]) - rho * n2
    t_out = origin + c2d[0] * d1 + c2d[1] * ey
    n_in = ey  # curvature direction at the entry
    n_out = (center - t_out) / np.linalg.norm(center - t_out)  # ... and at the exit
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
    return dict(
        theta=theta,
        theta_se=angle_se_rad(l1.direction_cov, l2.direction_cov, d1, d2, b),
        rho=rho,
        rho_se=rho_se,
        d1=d1,
        d2=d2,
        n_in=n_in,
        n_out=n_out,
        axis=axis,
        extent=cl.width_mm if axis == "w" else cl.height_mm,
        integral=integral,
        axis_alignment=max(along_w, along_h),
        t_in=t_in,
        t_out=t_out,
        center=center,
    )


def _refit_lines(
    cl: WireCenterline, lines: list[Line], bend_info: list[dict[str, Any]]
) -> list[Line]:
    """Regression lines again, between the fillets' tangent points (minus TANGENT_MARGIN_MM)."""
    s = cl.arc_mm
    iv = np.flatnonzero(cl.valid)
    out = []
    for j, line in enumerate(lines):
        lo = (
            _nearest_arc(cl, bend_info[j - 1]["t_out"]) + TANGENT_MARGIN_MM
            if j > 0
            else s[iv[0]] + 1.0
        )
        hi = (
            _nearest_arc(cl, bend_info[j]["t_in"]) - TANGENT_MARGIN_MM
            if j < len(bend_info)
            else s[iv[-1]] - 1.0
        )
        sel = np.flatnonzero((s >= lo) & (s <= hi) & cl.valid)
        if len(sel) < 5 or s[sel[-1]] - s[sel[0]] < MIN_LINE_MM:
            out.append(line)
            continue
        fit = straight_line(cl.points_mm[sel])
        out.append(Line(fit.center, fit.direction, int(sel[0]), int(sel[-1]), fit.direction_cov))
    return out


def _second_round(
    cl: WireCenterline,
    r: Region,
    l1: Line,
    l2: Line,
    first: dict[str, Any],
    points: np.ndarray | None,
    seams: bool,
) -> dict[str, Any]:
    """Bend r's fillet again between the refitted lines l1 and l2, on the samples from its
    first round's (first) tangent points +- FILLET_SIDE_MM; its radius off its faces too
    (points, seams: :func:`geometry.face_radius.radius_keys`)."""
    s = cl.arc_mm
    a0 = _nearest_arc(cl, first["t_in"]) - FILLET_SIDE_MM
    a1 = _nearest_arc(cl, first["t_out"]) + FILLET_SIDE_MM
    sel = np.flatnonzero((s >= a0) & (s <= a1))
    shifted = one_sided_in_plane(cl, a0 + FILLET_SIDE_MM, a1 - FILLET_SIDE_MM, first["axis"])
    bi = _bend(cl, r, l1, l2, sel, shifted)
    bi["one_sided"] = shifted
    # its radius off its faces too, and the straights' ends at the tangent points of the fillet
    # of that radius (the fillet's own read the 3-D part's 30 deg bend 0.9 mm over the design's
    # radius and its straights 0.25 mm short, where the faces' radius was 0.04 mm off)
    bi["radius_keys"] = keys = radius_keys(cl, bi, points, seams)
    bi["ends"] = tangent_points(bi, keys["centerline_radius_mm"])
    return bi


def elements(
    cl: WireCenterline, regs: list[Region], points: np.ndarray | None = None, seams: bool = True
) -> tuple[list[Element], dict[str, Any]]:
    """Design elements (:mod:`geometry.elements`) of a segmented centerline, and per-bend extras.

    Two rounds: lines from the curvature segmentation give the fillets' tangent points; the
    lines are fitted again on the whole straights between the tangent points, then the fillets.
    points (n, 3) mm: the scan's surface samples, for the bends' radii read off their faces too
    (None: from the fillets alone); seams: look for registration seams in those (a mesh's, not
    a cloud's: :mod:`geometry.face_seams`).
    """
    bends = [r for r in regs if r.kind == "B"]
    s = cl.arc_mm
    pts = cl.points_mm
    lines = straight_lines(cl, regs)
    bend_info = [
        _bend(cl, r, lines[k], lines[k + 1], np.arange(lines[k].i1, lines[k + 1].i0 + 1))
        for k, r in enumerate(bends)
    ]
    lines = _refit_lines(cl, lines, bend_info)
    if points is not None and not seams:  # a cloud's straights' faces (geometry.surface_line)
        for j, ln in enumerate(lines):
            ln.direction, ln.direction_cov = face_line(cl, ln, points, (j > 0, j < len(bends)))
    bend_info = [
        _second_round(cl, r, lines[k], lines[k + 1], bend_info[k], points, seams)
        for k, r in enumerate(bends)
    ]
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
    out: list[Element] = []
    nS = len(lines)
    for j, line in enumerate(lines):
        d = line.direction
        if j == 0:
            start = float((pts[0] - line.center) @ d)
            arc0 = float(s[0])
        else:
            bi = bend_info[j - 1]
            start = float((bi["ends"][1] - line.center) @ d)
            arc0 = _nearest_arc(cl, bi["t_out"])
        if j == nS - 1:
            end = float((pts[-1] - line.center) @ d)
            arc1 = float(s[-1])
        else:
            bi = bend_info[j]
            end = float((bi["ends"][0] - line.center) @ d)
            arc1 = _nearest_arc(cl, bi["t_in"])
        # the twist search window reaches half into the neighbouring bends (their level)
        w0 = arc0 - (0.5 * bend_info[j - 1]["rho"] * bend_info[j - 1]["theta"] if j > 0 else 0.0)
        w1 = arc1 + (0.5 * bend_info[j]["rho"] * bend_info[j]["theta"] if j < nS - 1 else 0.0)
        out.extend(_straight_elements(cl, line, start, end, w0, w1))
        if j < len(bend_info):
            bi = bend_info[j]
            arcs = (_nearest_arc(cl, bi["t_in"]), _nearest_arc(cl, bi["t_out"]))
            section = section_figures(cl, *arcs, bi["axis"], name=f"bend {j + 1}")
            bend: Bend = {
                "kind": "B",
                "angle_deg": math.degrees(bi["theta"]),
                "angle_se_deg": None if bi["theta_se"] is None else math.degrees(bi["theta_se"]),
                "axis": bi["axis"],
                "rotation_deg": float(bi["rotation"]),
                "bend_angle_integral_deg": bi["integral"],
                **bi["radius_keys"],
                **section,  # type: ignore[typeddict-item]
            }
            out.append(bend)
    extras = {"lines": lines, "bends": bend_info}
    return out, extras


def _straight_elements(
    cl: WireCenterline, line: Line, start: float, end: float, w0: float, w1: float
) -> list[Straight | Torsion]:
    """S (or S, T, S) elements of the straight on line from line coordinate start to end (mm).

    [w0, w1]: arc window for the twist search. The section angle theta is taken relative to the
    rotation-minimizing frame, which does not turn about the tangent in straights or bends, so a
    torsion is a ramp between two levels; its ends are the centerline's points at the ramp's
    ends, on the line (the straight's ends are the fillets' tangent points, there too).
    """
    s = cl.arc_mm
    idx = np.flatnonzero((s >= w0) & (s <= w1) & cl.valid)
    if len(idx) >= 12:
        ramp = torsion_ramp(s[idx], np.degrees(cl.theta_rad[idx]))
        if ramp is not None:
            # a torsion stays inside its straight
            l0, l1 = (
                min(max(_line_coordinate(cl, line, a), start), end)
                for a in (ramp.s0_mm, ramp.s1_mm)
            )
            if l1 - l0 < MIN_TORSION_MM:  # a ramp mostly in a bend: its frames, no torsion
                return [{"kind": "S", "length_mm": end - start}]
            # each length with the standard error of its torsion's ends (a gap that hides a
            # ramp's end leaves it to the slope of what the scan saw of the ramp)
            parts: list[Straight | Torsion] = []
            if l0 - start > 0.05:
                parts.append({"kind": "S", "length_mm": l0 - start, "length_se_mm": ramp.s0_se_mm})
            torsion: Torsion = {
                "kind": "T",
                "twist_deg": ramp.twist_deg,
                "length_mm": l1 - l0,
                "length_se_mm": ramp.length_se_mm,
            }
            parts.append(torsion)
            if end - l1 > 0.05:
                parts.append({"kind": "S", "length_mm": end - l1, "length_se_mm": ramp.s1_se_mm})
            return parts
    return [{"kind": "S", "length_mm": end - start}]


def _line_coordinate(cl: WireCenterline, line: Line, arc_mm: float) -> float:
    """The line coordinate (mm) of the centerline's point at arc_mm (its samples interpolated)."""
    p = np.array([np.interp(arc_mm, cl.arc_mm, cl.points_mm[:, k]) for k in range(3)])
    return float((p - line.center) @ line.direction)

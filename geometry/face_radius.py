"""A bend's inner radius read off its seen faces, not its centerline.

Inside a bend's arc the faces of the pair in its bending plane (the inner face toward the die,
the outer face away from it) are surfaces of revolution about the bend's axis: every point of
the inner face's flat lies at one radius r_in from it, every point of an edge arc at a radius
that depends only on where it lies across the bending plane. So the seen points of a face, in
cylinder coordinates about an axis through the fillet's center along the bend plane's normal,
give the axis' position (where their radius stops varying along the arc) and the face's radius,
from hundreds to thousands of surface points and independently of where the stations' centers
were placed. With one face of the pair seen, a bend's centerline is that face moved in by the
straights' half size, and the bend's thinning in its plane steps it across the arc, which a
fillet held to its lines turns into a radius error 1 / (1 / cos(theta / 2) - 1) times larger
(28 times at 30 deg): the face fit does not see the lines at all.

The design's inner radius is the centerline radius minus half the straights' extent t in the
bending plane. In an arc that thins by (1 - e) of t, the inner face lies at that radius plus
(1 - e) t / 2 and the outer face at it plus t - (1 - e) t / 2: a face read alone carries that
half thinning (0.02 mm for a 30 deg R 3 bend across the narrow side of the 4.70 x 2.56 wire,
0.7 % of t), toward a larger radius from the inner face and a smaller from the outer; with both
faces seen their mean cancels it.

The fit (:func:`_revolution_fit`): the flat's radius, one radius per thin bin of the edge arcs
and the axis' position in the bend plane, robust Gauss-Newton started about the fillet's center
(the radii first, the axis held, so that outliers are out before it moves; its steps bounded:
a 30 deg arc pins the axis along its bisector only by its sagitta). The bend's radius
(:func:`combined`) is the inverse-variance mean of the fillet's and the faces' readings; on the
realistic profile's scans the faces' own error runs to 0.2 mm on a 30 deg bend (a few
micrometres of waviness along its arc, the views' seams), where the fillet's runs to 1.2 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from geometry.centerline import WireCenterline

#: the share of the arc's angle left out at each end (its tangent points are the fillet's)
ARC_MARGIN = 0.04
#: how far a face point may lie off the face's expected radius, outward of its flat, mm
BAND_MM = 0.2
#: width of the bins across the bending plane over which a face's radius is one, mm
BIN_MM = 0.025
#: how far into an edge arc past the flat a face is taken, a share of the edge radius
EDGE_SHARE = 0.5
#: points a face needs on its flat to be read
MIN_FLAT_POINTS = 40
#: residuals beyond this many robust standard deviations are left out of the face fit
CLIP_SD = 3.5
#: the farthest the fitted axis may lie from the fillet's center, and the face's radius from
#: the fillet's, mm (else the fit is lost)
MAX_AXIS_SHIFT_MM = 3.0
#: the most one Gauss-Newton step moves the axis, mm
MAX_STEP_MM = 0.3
#: what a face's radius carries beyond its fit's own error, mm: the half thinning in the
#: bending plane (up to 0.03 mm in the FE relation's bends) and the views' seams (0.01 mm)
FACE_SYSTEMATIC_MM = 0.01


@dataclass(frozen=True)
class FaceRadius:
    """A bend's inner radius (mm) from its seen faces, its standard error (mm), which faces
    ("inner", "outer" or "both") and how many surface points read it."""

    radius_mm: float
    se_mm: float
    faces: str
    points: int


def bend_frame(
    center: np.ndarray, d1: np.ndarray, t_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bend's in-plane axes and normal (each (3,) unit): x along the first leg d1, y from
    the fillet's center toward its entry tangent point t_in, b = their normal (the bend's
    axis)."""
    y = t_in - center
    y /= np.linalg.norm(y)
    x = d1 - np.dot(d1, y) * y
    x /= np.linalg.norm(x)
    return x, y, np.cross(x, y)


def face_radius(
    points: np.ndarray,
    center: np.ndarray,
    frame: tuple[np.ndarray, np.ndarray, np.ndarray],
    theta_rad: float,
    rho_mm: float,
    extent_mm: float,
    across_half_mm: float,
    edge_radius_mm: float,
) -> FaceRadius | None:
    """The inner radius of the bend (centerline radius minus extent_mm / 2, mm) from the
    surface points (n, 3) mm of its inner and outer faces inside its arc.

    center (3,) mm: the centerline fillet's center; frame: :func:`bend_frame`; theta_rad: the
    bend's angle; rho_mm: the fillet's radius (to find the faces, within BAND_MM);
    extent_mm: the straights' extent in the bending plane; across_half_mm, edge_radius_mm: the
    straights' half size across it and edge radius. None where neither face shows
    MIN_FLAT_POINTS on its flat.
    """
    x_ax, y_ax, b_ax = frame
    rel = np.asarray(points, float) - center
    x, y, z = rel @ x_ax, rel @ y_ax, rel @ b_ax
    phi = np.arctan2(x, y)  # 0 at the entry, theta at the exit
    margin = ARC_MARGIN * theta_rad
    in_arc = (phi > margin) & (phi < theta_rad - margin)
    flat_half = across_half_mm - edge_radius_mm
    reads = []
    for face, sign in (("inner", -1.0), ("outer", 1.0)):
        r0 = rho_mm + sign * 0.5 * extent_mm
        off = (np.hypot(x, y) - r0) * -sign  # toward the section's inside positive
        keep = (
            in_arc
            & (off > -BAND_MM)
            & (off < EDGE_SHARE * edge_radius_mm + BAND_MM)
            & (np.abs(z) < flat_half + EDGE_SHARE * edge_radius_mm)
        )
        fit = _revolution_fit(np.stack([x[keep], y[keep]], 1), z[keep], flat_half - 0.15)
        if fit is not None and abs(fit[0] - r0) < MAX_AXIS_SHIFT_MM:
            radius, se, n = fit
            reads.append(FaceRadius(radius - (0.0 if sign < 0 else extent_mm), se, face, n))
    if len(reads) == 2:  # both faces: their mean cancels the half thinning each carries
        a, b = reads
        return FaceRadius(
            0.5 * (a.radius_mm + b.radius_mm),
            0.5 * math.hypot(a.se_mm, b.se_mm),
            "both",
            a.points + b.points,
        )
    return reads[0] if reads else None


def _revolution_fit(
    q: np.ndarray, z: np.ndarray, flat_half_mm: float
) -> tuple[float, float, int] | None:
    """The radius (mm) of a face's flat about an axis fitted with it, its standard error and
    the points used: q (m, 2) mm the points in the bend plane (about the fillet's center), z
    (m,) mm across it. The flat (|z| < flat_half_mm) has one radius; every BIN_MM bin of z
    beyond it (the edge arcs) its own; the axis' position in the plane is free. The radii are
    the bins' mean radii about the axis (eliminated), Gauss-Newton moves the axis, residuals
    beyond CLIP_SD robust standard deviations left out; None where the flat has fewer than
    MIN_FLAT_POINTS points or the axis runs off."""
    flat = np.abs(z) < flat_half_mm
    if flat.sum() < MIN_FLAT_POINTS:
        return None
    bins = np.where(flat, 0, 1 + np.floor((z - z.min()) / BIN_MM).astype(int))
    _, col = np.unique(bins, return_inverse=True)
    k = int(col.max()) + 1
    c, use = np.zeros(2), np.ones(len(q), bool)
    for it in range(7):
        res, ju, radii = _projected(q, col, k, c, use)
        if it > 0:  # the axis held at first: the outliers go before it moves
            a = ju[use]
            step = -np.linalg.solve(a.T @ a, a.T @ res[use])
            shift = float(np.linalg.norm(step))
            if shift > MAX_STEP_MM:  # a trust region: one step moves the axis at most so far
                step *= MAX_STEP_MM / shift
            c = c + step
            if not np.all(np.isfinite(c)) or np.linalg.norm(c) > MAX_AXIS_SHIFT_MM:
                return None
            res, ju, radii = _projected(q, col, k, c, use)
        sd = max(1.4826 * float(np.median(np.abs(res[use]))), 1e-3)
        use = np.abs(res) < CLIP_SD * sd
    res, ju, radii = _projected(q, col, k, c, use)
    n = int(use.sum())
    var = float(np.sum(res[use] ** 2)) / max(n - (2 + k), 1)
    a = ju[use]
    flat_use = flat & use
    # the flat's radius: its points' mean radius, and the axis' own error through it
    g = -np.mean((q[flat_use] - c) / np.linalg.norm(q[flat_use] - c, axis=1)[:, None], axis=0)
    se2 = var / max(int(flat_use.sum()), 1) + float(g @ np.linalg.solve(a.T @ a, g)) * var
    flat_col = int(col[np.flatnonzero(flat)[0]])
    return (float(radii[flat_col]), math.sqrt(se2), n) if se2 > 0 else None


def _projected(
    q: np.ndarray, col: np.ndarray, k: int, c: np.ndarray, use: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """About an axis at c (2,) mm: the points' residuals (m,) from their bin's mean radius
    (bins col (m,) of k; means over the used points), the residuals' derivative (m, 2) by c
    with the bins' radii eliminated, and the bins' radii (k,), mm."""
    d = q - c
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    w = use.astype(float)
    count = np.maximum(np.bincount(col, w, k), 1.0)
    radii = np.bincount(col, w * r, k) / count
    u_mean = np.stack([np.bincount(col, w * u[:, j], k) / count for j in range(2)], 1)
    return r - radii[col], -(u - u_mean[col]), radii


def combined(radius_mm: float, se_mm: float, face: FaceRadius | None) -> tuple[float, float, str]:
    """The bend's inner radius from its centerline fillet (radius_mm, its standard error se_mm)
    and its faces' reading: their inverse-variance mean, the face's error taken with
    FACE_SYSTEMATIC_MM -> (radius mm, its standard error mm, "centerline" or
    "centerline+face"). The two err independently: the fillet by where the stations' centers
    were placed, the faces by their points' noise along a short arc."""
    if face is None or not (se_mm > 0):
        return radius_mm, se_mm, "centerline"
    w_line = 1.0 / se_mm**2
    w_face = 1.0 / (face.se_mm**2 + FACE_SYSTEMATIC_MM**2)
    mean = (w_line * radius_mm + w_face * face.radius_mm) / (w_line + w_face)
    return mean, 1.0 / math.sqrt(w_line + w_face), "centerline+face"


def _face_reading(cl: WireCenterline, bi: dict[str, Any], points: np.ndarray) -> FaceRadius | None:
    """The inner radius of the bend bi (its record in :func:`geometry.features.elements`) from
    its seen faces in points (n, 3) mm (:func:`face_radius`)."""
    across = cl.height_mm if bi["axis"] == "w" else cl.width_mm
    frame = bend_frame(bi["center"], bi["d1"], bi["t_in"])
    return face_radius(
        points,
        bi["center"],
        frame,
        bi["theta"],
        bi["rho"],
        bi["extent"],
        0.5 * across,
        cl.edge_radius_mm,
    )


def radius_keys(
    cl: WireCenterline, bi: dict[str, Any], points: np.ndarray | None
) -> dict[str, Any]:
    """A bend's radius keys (radius_mm, centerline_radius_mm, arc_length_mm, radius_se_mm,
    radius_from, face_radius_mm, face_radius_se_mm): its fillet's (bi: its record in
    :func:`geometry.features.elements`: rho, rho_se, theta, extent, axis, center, d1, t_in),
    weighed with its faces' reading where points (n, 3) mm are given (:func:`combined`)."""
    face = None if points is None else _face_reading(cl, bi, points)
    radius, se, source = combined(float(bi["rho"] - 0.5 * bi["extent"]), float(bi["rho_se"]), face)
    keys: dict[str, Any] = {
        "radius_mm": radius,
        "centerline_radius_mm": radius + 0.5 * float(bi["extent"]),
        "arc_length_mm": (radius + 0.5 * float(bi["extent"])) * float(bi["theta"]),
        "radius_se_mm": se,
        "radius_from": source,
    }
    if face is not None:
        keys.update(face_radius_mm=face.radius_mm, face_radius_se_mm=face.se_mm)
    return keys

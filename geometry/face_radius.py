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
a 30 deg arc pins the axis along its bisector only by its sagitta), and with them the step
of a registration seam where a face passes from one view to the next at a view boundary and
the residuals show it (:mod:`geometry.face_seams`). The bend's radius (:func:`combined`) is
the inverse-variance mean of the fillet's and the faces' readings, each
with what its own fit does not see: a read of a bend's curvature is one of a sagitta, theta^2 / 8
of the radius (0.034 at 30 deg), so micrometres of the face's position across its arc are a
tenth of a millimetre of radius. For the faces that is what the seams' steps the fit did not
find and the face's waviness add (FACE_SHALLOW_MM), and the half thinning a face read alone
carries (FACE_ONE_FACE_MM); for the fillet of a bend whose centerline was placed from one face
of the pair in its plane, the half thinning that moves that centerline across the arc and not
along the lines (FILLET_OFFSET_MM), 28 times larger at 30 deg: there the fillet read 0.4 to 0.9
mm off where its fit said 0.1. A radius whose standard error so taken is above
MAX_RADIUS_SE_MM is not measured (:func:`geometry.analyze._covered`), nor the lengths of its
straights, which end at the tangent points of the fillet of that radius on the two lines
(:func:`tangent_points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from geometry.face_seams import SEAM_MAX_DEG, boundary_step

if TYPE_CHECKING:
    from geometry.centerline import WireCenterline

#: the share of the arc's angle left out at each end (its tangent points are the fillet's)
ARC_MARGIN = 0.04
#: how far a face point may lie off the face's expected radius, outward of its flat, mm
BAND_MM = 0.2
#: points a face needs on its flat to be read
MIN_FLAT_POINTS = 40
#: residuals beyond this many robust standard deviations are left out of the face fit
CLIP_SD = 3.5
#: the farthest the fitted axis may lie from the fillet's center, and the face's radius from
#: the fillet's, mm (else the fit is lost)
MAX_AXIS_SHIFT_MM = 3.0
#: the most one Gauss-Newton step moves the axis, mm
MAX_STEP_MM = 0.3
#: what a face's radius carries beyond its fit's own error, mm, read off both faces of the pair
#: (their half thinnings cancel; measured, independent scan generators, realistic profile, the
#: paper part's 60 deg bends at full density, 90 scans: an rms error of 0.011 to 0.014 mm where
#: the fits' own said 0.005) ...
FACE_SYSTEMATIC_MM = 0.01
#: ... read off one face, mm: its half thinning in the bending plane (up to 0.03 mm in the FE
#: relation's bends; the 3-D part's 45 to 75 deg bends, 90 scans: 0.015 to 0.026 mm where the
#: fits' own said 0.006 to 0.012) ...
FACE_ONE_FACE_MM = 0.015
#: ... and what the views' seams the fit did not find (:mod:`geometry.face_seams`) and the face's
#: waviness add at a bend of 30 deg, mm, falling as 1 / theta^4 (the 3-D part's 30 deg bend at
#: full density, 90 scans: an rms error of 0.057 mm where its fit's own said 0.046; with 0.07,
#: the area samples' figure, the bend's reported standard errors ran 1.4 times its errors)
FACE_SHALLOW_MM = 0.025
#: how far (mm) the arc of a bend's centerline placed from one face of the pair in its plane
#: may sit off the lines' fillet beyond what its fit sees (the half thinning the fillet's free
#: offset did not take), a radius error 1 / (1 / cos(theta / 2) - 1) times larger (0.2 mm at
#: 30 deg: there the fillet's error had an sd of 0.2 mm, up to 0.9, where its fit's was 0.1)
FILLET_OFFSET_MM = 0.007
#: the largest standard error (mm) of a measured radius: above it the radius is None
MAX_RADIUS_SE_MM = 0.15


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
    seams: bool = True,
) -> FaceRadius | None:
    """The inner radius of the bend (centerline radius minus extent_mm / 2, mm) from the
    surface points (n, 3) mm of its inner and outer faces inside its arc (points: the scan's,
    at any density; the bend's share is cut out first, :func:`near`).

    center (3,) mm: the centerline fillet's center; frame: :func:`bend_frame`; theta_rad: the
    bend's angle; rho_mm: the fillet's radius (to find the faces, within BAND_MM);
    extent_mm: the straights' extent in the bending plane; across_half_mm, edge_radius_mm: the
    straights' half size across it and edge radius; seams: look for a registration seam's step
    (a mesh's points; a cloud's views interleave, :mod:`geometry.face_seams`). None where
    neither face shows MIN_FLAT_POINTS on its flat.
    """
    x_ax, y_ax, b_ax = frame
    # no face point lies farther from the center (its flat's band twice: about the median)
    reach = math.hypot(rho_mm + 0.5 * extent_mm + 2.0 * BAND_MM, across_half_mm + BAND_MM)
    rel = near(points, center, reach + CUT_MARGIN_MM) - center
    x, y, z = rel @ x_ax, rel @ y_ax, rel @ b_ax
    phi = np.arctan2(x, y)  # 0 at the entry, theta at the exit
    margin = ARC_MARGIN * theta_rad
    in_arc = (phi > margin) & (phi < theta_rad - margin)
    q, z = np.stack([x[in_arc], y[in_arc]], 1), z[in_arc]
    r = np.linalg.norm(q, axis=1)
    flat_half = across_half_mm - edge_radius_mm
    col, normal = np.full(len(q), -1), np.zeros((len(q), 2))
    for k, sign in enumerate((-1.0, 1.0)):
        _face_bins(
            r, z, rho_mm + sign * 0.5 * extent_mm, sign, flat_half, edge_radius_mm, col, normal, k
        )
    s = col >= 0
    seams = seams and math.degrees(theta_rad) <= SEAM_MAX_DEG
    fits = _revolution_fit(q[s], normal[s], z[s], col[s], seams)
    reads = [
        FaceRadius(radius - (0.0 if k == 0 else extent_mm), se, face, n)
        for k, face in enumerate(("inner", "outer"))
        if (fit := fits.get(k)) is not None
        for radius, se, n in [fit]
        if abs(radius - (rho_mm + (k - 0.5) * extent_mm)) < MAX_AXIS_SHIFT_MM
    ]
    if len(reads) == 2:  # both faces: their mean cancels the half thinning each carries
        a, b = reads  # (about one axis: its error is common to both, and stays)
        return FaceRadius(
            0.5 * (a.radius_mm + b.radius_mm),
            0.5 * (a.se_mm + b.se_mm),
            "both",
            a.points + b.points,
        )
    return reads[0] if reads else None


#: beyond the farthest a face point can lie from the fillet's center, the cut keeps, mm
CUT_MARGIN_MM = 0.5


def near(points: np.ndarray, center: np.ndarray, radius_mm: float) -> np.ndarray:
    """The points (n, 3) mm (float32 or float64) within radius_mm of center (3,) mm, in their
    order, as float64 (k, 3) mm: a bend's share of a scan at full density (a million points of a
    cloud, a mesh's vertices) without a float64 copy of the whole. A box first (one coordinate
    at a time, no (n, 3) temporary: the first slab leaves a tenth of a part), then the sphere on
    what it kept."""
    pts = np.asarray(points)
    c = np.asarray(center, pts.dtype)
    sub = np.take(pts, np.flatnonzero(np.abs(pts[:, 0] - c[0]) < radius_mm), axis=0)
    box = (np.abs(sub[:, 1] - c[1]) < radius_mm) & (np.abs(sub[:, 2] - c[2]) < radius_mm)
    sub = np.asarray(np.compress(box, sub, axis=0), float)
    d = sub - center  # the sphere's sum as np.sum(d ** 2, axis=1) adds it, column by column
    return np.compress(
        (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2] < radius_mm**2, sub, axis=0
    )


#: width of the bins of the edge arcs by the angle about their centers in the section, deg
ANGLE_BIN_DEG = 6.0
#: bins per edge arc; a face's bins: its flat, then its two edge arcs'
N_EDGE_BINS = int(round(90.0 / ANGLE_BIN_DEG))


def _flat_bin(face: int) -> int:
    """The bin of face's flat (0 the inner, 1 the outer face), :func:`_face_bins`."""
    return face * (1 + 2 * N_EDGE_BINS)


def _face_bins(
    r: np.ndarray,
    z: np.ndarray,
    r0: float,
    sign: float,
    flat_half_mm: float,
    edge_radius_mm: float,
    col: np.ndarray,
    normal: np.ndarray,
    face: int,
) -> None:
    """The points of one face in the bending plane (sign -1: the inner, +1: the outer face,
    about radius r0 mm) and of its two edge arcs: each in a bin (col (m,) int, -1: none) with
    its section's normal (normal (m, 2): outward in (r, z)); r, z (m,) mm the points' radius
    about the fillet's axis and their coordinate across the bending plane. The flat (|z| <
    flat_half_mm - 0.15, bin :func:`_flat_bin`) finds the face's radius first (its
    median); the edge arcs' bins are ANGLE_BIN_DEG of the angle about their centers, the flat's
    end at 0. In place."""
    off = sign * (r - r0)  # outward of the face positive
    flat = (np.abs(z) < flat_half_mm - 0.15) & (np.abs(off) < BAND_MM) & (col < 0)
    if flat.sum() >= MIN_FLAT_POINTS:
        r0 = float(np.median(r[flat]))
        off = sign * (r - r0)
    base = _flat_bin(face)
    flat = (np.abs(z) < flat_half_mm - 0.15) & (np.abs(off) < BAND_MM) & (col < 0)
    col[flat], normal[flat] = base, (sign, 0.0)
    # the edge arcs about their centers r_e inside the face, at the flat's ends
    dr, dz = off + edge_radius_mm, np.abs(z) - flat_half_mm
    alpha = np.degrees(np.arctan2(dz, dr))
    edge = (
        ~flat
        & (col < 0)
        & (dr > 0.0)
        & (alpha < 90.0)
        & (np.abs(np.hypot(dr, np.maximum(dz, 0.0)) - edge_radius_mm) < BAND_MM)
    )
    k = np.clip(alpha / ANGLE_BIN_DEG, 0, N_EDGE_BINS - 1).astype(int)
    a = np.radians((k + 0.5) * ANGLE_BIN_DEG)
    col[edge] = (base + 1 + k + N_EDGE_BINS * (z > 0))[edge]
    normal[edge] = np.stack([sign * np.cos(a), np.sign(z) * np.sin(a)], 1)[edge]


def _revolution_fit(
    q: np.ndarray, normal: np.ndarray, z: np.ndarray, col: np.ndarray, seams: bool = True
) -> dict[int, tuple[float, float, int]]:
    """The radii (mm) of the faces' flats about an axis fitted with them, their standard errors
    and the points used, per face (0 inner, 1 outer) whose flat shows MIN_FLAT_POINTS: q (m, 2)
    mm the points in the bend plane (about the fillet's center), normal (m, 2) their section's
    normal in (r, z), z (m,) mm across the plane, col (m,) their bins (:func:`_face_bins`).
    Every bin lies at one distance along its normal (eliminated); Gauss-Newton moves the axis
    (its steps bounded), residuals beyond CLIP_SD robust standard deviations left out; then,
    with one face's flat read and seams, a registration seam's step at a view boundary where the
    residuals show one (:func:`geometry.face_seams.boundary_step`), fitted with the axis. {} where
    the axis runs off."""
    flats = {k: col == _flat_bin(k) for k in (0, 1)}
    flats = {k: f for k, f in flats.items() if f.sum() >= MIN_FLAT_POINTS}
    if not flats:
        return {}
    _, col = np.unique(col, return_inverse=True)
    fit = _axis_fit(q, normal, z, col, None)
    if fit is None:
        return {}
    # a seam's step where one face's flat is read (both: each face has views of its own, and
    # their mean halves what a step on one does)
    step = boundary_step(q, normal, col, fit) if seams and len(flats) == 1 else None
    if step is not None:
        try:
            fit = _axis_fit(q, normal, z, col, step) or fit
        except np.linalg.LinAlgError:  # the step no other than a bin's own distance
            pass
    out = {}
    for face, flat in flats.items():
        f = flat & fit.use
        if f.sum() < MIN_FLAT_POINTS // 2:
            continue
        # the flat's radius: its points' mean radius less their step, and the errors of the
        # axis and the step through it
        d = q[f] - fit.c
        g = -np.mean(d / np.linalg.norm(d, axis=1)[:, None], axis=0)
        if fit.step is not None:
            g = np.concatenate([g, -np.mean(fit.step[f], axis=0) * np.sign(normal[f][0, 0])])
        se2 = fit.var / int(f.sum()) + float(g @ fit.cov @ g)
        out[face] = (float(abs(fit.dist[col[np.flatnonzero(f)[0]]])), math.sqrt(se2), fit.n)
    return out


@dataclass(frozen=True)
class AxisFit:
    """A revolution fit about one axis: c (2,) mm its position in the bend plane, t (p,) mm the
    seam step's size (none: empty), step (m, p) its regressors or None, use (m,) the points
    kept, res (m,) their residuals, jac (m, 2 + p) the residuals' derivative by (c, t), dist
    (k,) mm the bins' distances, var mm^2 the residuals' variance, cov the parameters'
    covariance, n the points used."""

    c: np.ndarray
    t: np.ndarray
    step: np.ndarray | None
    use: np.ndarray
    res: np.ndarray
    jac: np.ndarray
    dist: np.ndarray
    var: float
    cov: np.ndarray
    n: int


def _axis_fit(
    q: np.ndarray, normal: np.ndarray, z: np.ndarray, col: np.ndarray, step: np.ndarray | None
) -> AxisFit | None:
    """Robust Gauss-Newton for the axis (and a seam's step of the points step (m, p) mm per mm
    of its size, or None) about the bins col (m,) of points q (m, 2), normal (m, 2), z (m,):
    the axis held at first so that the outliers go before it moves, its steps bounded; None
    where it runs off."""
    k = int(col.max()) + 1
    p = 0 if step is None else step.shape[1]
    c, t, use = np.zeros(2), np.zeros(p), np.ones(len(q), bool)
    for it in range(8):
        res, ju, _ = _projected(q, normal, z, col, k, c, use, step, t)
        if it > 0:  # the axis held at first: the outliers go before it moves
            a = ju[use]
            delta = -np.linalg.solve(a.T @ a, a.T @ res[use])
            shift = float(np.linalg.norm(delta[:2]))
            if shift > MAX_STEP_MM:  # a trust region: one step moves the axis at most so far
                delta *= MAX_STEP_MM / shift
            c, t = c + delta[:2], t + delta[2:]
            if not np.all(np.isfinite(c)) or np.linalg.norm(c) > MAX_AXIS_SHIFT_MM:
                return None
            res, ju, _ = _projected(q, normal, z, col, k, c, use, step, t)
        sd = max(1.4826 * float(np.median(np.abs(res[use]))), 1e-3)
        use = np.abs(res) < CLIP_SD * sd
    res, ju, dist = _projected(q, normal, z, col, k, c, use, step, t)
    n = int(use.sum())
    var = float(np.sum(res[use] ** 2)) / max(n - (2 + p + k), 1)
    cov = np.linalg.inv(ju[use].T @ ju[use]) * var
    return AxisFit(c, t, step, use, res, ju, dist, var, cov, n)


def _projected(
    q: np.ndarray,
    normal: np.ndarray,
    z: np.ndarray,
    col: np.ndarray,
    k: int,
    c: np.ndarray,
    use: np.ndarray,
    step: np.ndarray | None = None,
    t: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """About an axis at c (2,) mm, a seam's step t (p,) mm taken out along step (m, p): the
    points' residuals (m,) along their normals (m, 2) in (r, z) from their bin's mean distance
    (bins col (m,) of k; means over the used points), the residuals' derivative (m, 2 + p) by
    (c, t) with the bins' distances eliminated, and the bins' distances (k,), mm (a flat of the
    inner face: minus its radius)."""
    d = q - c
    r = np.linalg.norm(d, axis=1)
    val = normal[:, 0] * r + normal[:, 1] * z
    jac = -normal[:, :1] * d / r[:, None]
    if step is not None and t is not None:
        val = val - step @ t
        jac = np.concatenate([jac, -step], 1)
    w = use.astype(float)
    count = np.maximum(np.bincount(col, w, k), 1.0)
    dist = np.bincount(col, w * val, k) / count
    j_mean = np.stack([np.bincount(col, w * jac[:, j], k) / count for j in range(jac.shape[1])], 1)
    return val - dist[col], jac - j_mean[col], dist


def combined(
    radius_mm: float,
    se_mm: float,
    face: FaceRadius | None,
    theta_rad: float,
    one_sided: bool,
) -> tuple[float, float, str]:
    """The bend's inner radius from its centerline fillet (radius_mm, its fit's standard error
    se_mm) and its faces' reading: their inverse-variance mean, each error taken with what its
    fit does not see (:func:`systematics`; theta_rad the bend's angle, one_sided: its centerline
    placed from one face of the pair in its plane) -> (radius mm, its standard error mm,
    "centerline" or "centerline+face"). The two err independently: the fillet by where the
    stations' centers were placed, the faces by their points along a short arc."""
    line_sys, face_sys = systematics(theta_rad, one_sided)
    se_line = math.hypot(se_mm, line_sys)
    if face is None or not (se_mm > 0):
        return radius_mm, se_line, "centerline"
    w_line = 1.0 / se_line**2
    one = FACE_SYSTEMATIC_MM if face.faces == "both" else FACE_ONE_FACE_MM
    w_face = 1.0 / (face.se_mm**2 + one**2 + face_sys**2)
    mean = (w_line * radius_mm + w_face * face.radius_mm) / (w_line + w_face)
    return mean, 1.0 / math.sqrt(w_line + w_face), "centerline+face"


def systematics(theta_rad: float, one_sided: bool) -> tuple[float, float]:
    """What the fillet's and the faces' radii (mm) carry beyond their fits' errors at a bend of
    theta_rad: FILLET_OFFSET_MM over the fillet's lever 1 / cos(theta / 2) - 1 where its
    centerline was placed from one face (one_sided; else 0), FACE_SHALLOW_MM times
    (30 deg / theta)^4."""
    half = 0.5 * min(float(theta_rad), 0.999 * math.pi)
    lever = 1.0 / math.cos(half) - 1.0
    line = FILLET_OFFSET_MM / lever if one_sided and lever > 0 else 0.0
    return line, FACE_SHALLOW_MM * (math.radians(30.0) / max(float(theta_rad), 1e-3)) ** 4


def tangent_points(bi: dict[str, Any], rho_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The tangent points (each (3,) mm) on a bend's two lines of the fillet of centerline
    radius rho_mm (bi: its record, with its own fillet's rho, theta, t_in, t_out, d1, d2): each
    moves away from the lines' corner by tan(theta / 2) per mm of radius."""
    shift = (rho_mm - float(bi["rho"])) * math.tan(0.5 * float(bi["theta"]))
    return bi["t_in"] - shift * bi["d1"], bi["t_out"] + shift * bi["d2"]


def _face_reading(
    cl: WireCenterline, bi: dict[str, Any], points: np.ndarray, seams: bool
) -> FaceRadius | None:
    """The inner radius of the bend bi (its record in :func:`geometry.features.elements`) from
    its seen faces in points (n, 3) mm (:func:`face_radius`, seams as there)."""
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
        seams,
    )


def radius_keys(
    cl: WireCenterline, bi: dict[str, Any], points: np.ndarray | None, seams: bool = True
) -> dict[str, Any]:
    """A bend's radius keys (radius_mm, centerline_radius_mm, arc_length_mm, radius_se_mm,
    radius_from, face_radius_mm, face_radius_se_mm): its fillet's (bi: its record in
    :func:`geometry.features.elements`: rho, rho_se, theta, extent, axis, center, d1, t_in and
    one_sided), weighed with its faces' reading where points (n, 3) mm are given
    (:func:`combined`; seams: as for :func:`face_radius`)."""
    face = None if points is None else _face_reading(cl, bi, points, seams)
    radius, se, source = combined(
        float(bi["rho"] - 0.5 * bi["extent"]),
        float(bi["rho_se"]),
        face,
        float(bi["theta"]),
        bool(bi.get("one_sided", False)),
    )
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

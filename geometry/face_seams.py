"""Registration seams across a bend's faces: a view boundary's step, found in the face fit's residuals.

A scanner registers each of its views with a small error (about 0.01 mm, :mod:`geometry.views`),
so where a bend's face passes from one view to the next the points beyond sit a few micrometres
off those before. A bend's radius is read off its faces' sagitta, theta^2 / 8 of the radius
(0.034 at 30 deg), so such a step where the arc is not halved turns into a tenth of a
millimetre of radius: on the 3-D part's 30 deg bend (independent scan generators, realistic
profile) seed 415 (5.00x2.00) read its face 0.12 mm off, 0.01 without the seams.

Where views meet is the scanner's physics, not a generator's: a mesh merged from several views
keeps each patch of surface from the view that sees it best, the one whose direction u makes
the smallest angle with the surface's normal n (the range reading is best conditioned there);
two views a and b swap that rank where n . u_a = n . u_b, so the boundary between them is the
great circle n . w = 0 on the sphere of normals, w = u_a - u_b, and which side a point lies on
depends on its normal alone (over a bend's few millimetres the views' directions hardly turn).
On the flat, whose normal turns only along the arc, that is a cut at one angle of the arc; on
the edge arcs, whose normals tilt across the bending plane, a cut that may run elsewhere or
leave one side's edge arcs to another view altogether. :func:`boundary_step` knows neither the
views nor their directions (nor the generator's labels): it tries the boundary of every
direction w of a grid on the half sphere (coarse, then finer about the best,
:func:`_directions`), each a step (dr, dz) mm of the points on its positive side along their
section's normal (the radial and axial parts of the view's registration shift; its part along
the arc, which moves the points' distance from the axis as the cosine of their angle, is left
out: it is a slope along the arc, as the axis' own position is, and fitted with it read a
half-arc seam of the face tests 0.15 mm off with a standard error of 0.08), and keeps the best
where it lowers the residuals' sum of squares by STEP_GAIN residual variances (linearized about
the axis fitted without it: the axis and the step are then fitted together,
:func:`geometry.face_radius._axis_fit`). The threshold is the seamless world's: the 3-D part's
scans made without seams (noise, spikes and views drawn alike) and the gains of their bends
(see STEP_GAIN). The step takes sagitta out of the reading with it, so the face's standard
error grows (by about a third on a 30 deg arc).

Only on a mesh, and only where one face's flat is read (:func:`geometry.face_radius._revolution_fit`):
a point cloud keeps, where several views see a point, one of them at random, so its views
interleave across the overlap and no side of any boundary is one view's; with both faces read,
each has views of its own and their mean halves what a step on one does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geometry.frames import perpendicular_pair

if TYPE_CHECKING:
    from geometry.face_radius import AxisFit

#: the fall of the residuals' sum of squares, in residual variances, a step must bring: above
#: what seamless faces show (independent scan generators: the realistic profile without seams,
#: the 3-D part's bends of 30 to 60 deg, 3 wires, 60 scans, 179 readings: median 12, 99 % below
#: 20.4, the highest 24.1; the synthetic bend of tests/geometry/test_face_radius, 8 faces: 8 to
#: 15). With the seams (45 other scans) the steps so kept brought the rms radius error of the
#: 30 / 45 / 60 deg bends from 0.063 / 0.038 / 0.025 mm to 0.055 / 0.026 / 0.016; those
#: between 25 and 30 brought nothing (0.054 / 0.027 / 0.017 with them)
STEP_GAIN = 30.0
#: the steepest bend whose faces are searched, deg: a seam of 0.01 mm moves a radius read off
#: the sagitta as 1 / theta^2, at 65 deg a fifth of what it does at 30 (0.12 mm there), while a
#: tight bend's face parts from a surface of revolution enough for a boundary's step to fit it
#: (the 3-D part's 75 deg bend of R 2, under half its 4.5 mm extent, without seams: 7 of its 60
#: readings above STEP_GAIN, up to 74)
SEAM_MAX_DEG = 65.0
#: the share of the face's used points each side of a boundary keeps at least
MIN_SIDE_SHARE = 0.08
#: the coarse grid of boundary directions on the half sphere (points of a Fibonacci lattice)
N_COARSE = 150
#: directions refined, the refinement's grid (REFINE x REFINE about each) and its rounds
N_REFINED = 3
REFINE = 5
N_ROUNDS = 3
#: the most points one product of the sums takes
CHUNK = 64


def boundary_step(
    q: np.ndarray, normal: np.ndarray, col: np.ndarray, fit: AxisFit
) -> np.ndarray | None:
    """The step of a registration seam at a view boundary in a bend's face fit: q (m, 2) mm the
    points in the bend plane, normal (m, 2) their section's normal in (r, z), col (m,) their
    bins (0..k-1), fit the revolution fit without a step -> the step's regressors (m, p) mm per
    mm of (dr, dz) (zero on the boundary's negative side; the components its points move
    along), or None where no boundary brings STEP_GAIN."""
    n3 = _normals3(q - fit.c, normal)
    gain, w = _best_boundary(n3, normal, col, fit)
    if gain < STEP_GAIN:
        return None
    step = (n3 @ w > 0.0)[:, None] * normal
    return step[:, np.any(step != 0.0, axis=0)]


def _normals3(d: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The points' section normals (m, 3) in the bend frame (x, y in the bend plane, z along the
    axis): d (m, 2) mm their offsets from the axis in the plane, normal (m, 2) in (r, z)."""
    radial = d / np.linalg.norm(d, axis=1)[:, None]
    return np.concatenate([radial * normal[:, :1], normal[:, 1:]], 1)


def _best_boundary(
    n3: np.ndarray, normal: np.ndarray, col: np.ndarray, fit: AxisFit
) -> tuple[float, np.ndarray]:
    """The best boundary's gain (residual variances) and its direction w (3,): the coarse grid,
    then N_ROUNDS rounds of finer grids about the N_REFINED best (n3 (m, 3) the points' normals,
    normal (m, 2) in (r, z), col (m,) their bins)."""
    use = fit.use
    stats = _Stats(n3[use], normal[use], col[use], fit)
    ws, spacing = _directions(N_COARSE), np.sqrt(2.0 * np.pi / N_COARSE)
    for _ in range(N_ROUNDS):
        g = stats.gains(ws)
        ws = np.concatenate([_about(w, spacing) for w in ws[np.argsort(g)[-N_REFINED:]]])
        spacing *= 2.0 / (REFINE - 1)
    g = stats.gains(ws)  # each grid holds its center: the best only rises
    top = int(np.argmax(g))
    return float(g[top]), ws[top]


class _Stats:
    """A face fit's used points for the gains of many boundaries at once: n3 (m, 3) their
    normals (which side of a boundary), nu (m, 2) their section's normals in (r, z) (which way
    a step moves them), bins (m,) their bins, fit the fit (residuals, the axis' derivatives)."""

    def __init__(self, n3: np.ndarray, nu: np.ndarray, bins: np.ndarray, fit: AxisFit) -> None:
        order = np.argsort(bins, kind="stable")
        self.n3, nu = n3[order], nu[order]
        b = bins[order]
        self.starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        # the axis' derivatives made orthonormal; the residuals with them taken out (both sum
        # to zero over a bin: the bins' distances are eliminated)
        qj, _ = np.linalg.qr(fit.jac[fit.use][order][:, :2])
        res = fit.res[fit.use][order]
        res = res - qj @ (qj.T @ res)
        m, ends = len(b), np.r_[self.starts[1:], len(b)]
        self.count = (ends - self.starts).astype(float)
        # each point's nu nu^T, its axis' derivatives times nu, its residual times nu, nu and 1
        self.cols = np.concatenate(
            [
                (nu[:, :, None] * nu[:, None, :]).reshape(m, 4),
                (qj[:, :, None] * nu[:, None, :]).reshape(m, 4),
                nu * res[:, None],
                nu,
                np.ones((m, 1)),
            ],
            1,
        )
        # the sums in chunks of at most CHUNK points of one bin each: products that small run
        # on one thread (a threaded BLAS spends more on starting its threads than on them)
        cuts = [np.arange(a, e, CHUNK) for a, e in zip(self.starts, ends)]
        self.chunk_bin = np.r_[0, np.cumsum([len(c) for c in cuts])[:-1]]
        firsts = np.concatenate(cuts)
        self.chunks = list(zip(firsts.tolist(), np.r_[firsts[1:], m].tolist()))
        self.var = fit.var

    def gains(self, ws: np.ndarray) -> np.ndarray:
        """(W,) the fall of the sum of squares, in residual variances, of a step (dr, dz) of the
        points on each boundary's positive side (ws (W, 3) unit) along their section's normal
        nu; 0 where a side keeps less than MIN_SIDE_SHARE of the points.

        The step's regressors are the moved points' nu less their bin's mean (a bin's distance
        is free) and less the axis' share, so its normal matrix is sum nu nu^T over the moved
        points, less sum over bins of (their sum of nu)(their sum of nu)^T / the bin's points,
        less C^T C with C the axis' derivatives' sums against nu; its projection of the
        residuals their sum of nu times the residual."""
        wt = ws.T
        parts = np.stack(
            [(self.n3[a:e] @ wt > 0.0).astype(float).T @ self.cols[a:e] for a, e in self.chunks]
        )  # (chunks, W, 13): the sums over each chunk's points on the positive side
        sums = parts.sum(0)
        nn, qn, proj = sums[:, :4].reshape(-1, 2, 2), sums[:, 4:8].reshape(-1, 2, 2), sums[:, 8:10]
        per_bin = np.add.reduceat(parts[:, :, 10:12], self.chunk_bin, axis=0)  # (k, W, 2)
        gram = (
            nn
            - np.einsum("bwi,bwj,b->wij", per_bin, per_bin, 1.0 / self.count)
            - np.einsum("wai,waj->wij", qn, qn)
            + 1e-12 * np.eye(2)
        )
        g = np.einsum("wi,wi->w", proj, np.linalg.solve(gram, proj[..., None])[..., 0])
        share = sums[:, 12] / len(self.n3)
        ok = (share > MIN_SIDE_SHARE) & (share < 1.0 - MIN_SIDE_SHARE)
        return np.where(ok, g / self.var, 0.0)


def _directions(n: int) -> np.ndarray:
    """n unit directions (n, 3) spread evenly over the half sphere z >= 0 (a Fibonacci
    lattice): w and -w bound the same two sides."""
    i = np.arange(n) + 0.5
    z = 1.0 - i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)


def _about(w: np.ndarray, spacing: float) -> np.ndarray:
    """A REFINE x REFINE grid (REFINE^2, 3) of unit directions about w (3,) unit, spanning
    +-spacing rad in its tangent plane."""
    e1, e2 = perpendicular_pair(w)
    a, b = np.meshgrid(*(2 * [np.linspace(-spacing, spacing, REFINE)]))
    out = w + a.reshape(-1, 1) * e1 + b.reshape(-1, 1) * e2
    return out / np.linalg.norm(out, axis=1)[:, None]

"""Registration seams across a bend's faces: a step along the arc, found in the face fit's residuals.

A scanner registers each of its views with a small error (about 0.01 mm, :mod:`geometry.views`),
so where a bend's face passes from one view to the next along its arc, the points beyond sit a
few micrometres off those before. A bend's radius is read off its faces' sagitta, theta^2 / 8 of
the radius (0.034 at 30 deg), so such a step where the arc is not halved turns into a tenth of
a millimetre of radius: on the 3-D part's 30 deg bend (independent scan generators, realistic
profile) the seen flat passed from one view to the next at 18 of 30 deg on seed 418
(4.50x2.36, a step of 13 um) and at 22 on seed 424 (3.20x2.80, 11 um), and the face read 0.144
and 0.178 mm off; without the seam 0.015 and 0.037.

Where views meet on a face depends on which view sees a point best, and so on its normal: on
the flat, whose normal turns only along the arc, at one angle of the arc; on an edge arc at
another, and the edge arcs on either side of the bending plane are often seen by other views
altogether. :func:`arc_step` therefore tries a step beyond each of N_CUTS angles along the arc,
on each of six sets of the fit's bins (:func:`_subsets`: all of them; the flat with the edge
arcs of one side; the flat; one side's edge arcs), each a shift of the points beyond it along
their normal in the section, (dr, dz) mm, and keeps the best where it lowers the residuals' sum
of squares by STEP_GAIN residual variances (linearized about the axis fitted without it: the
axis and the step are then fitted together, :func:`geometry.face_radius._axis_fit`). The
threshold is the seamless world's: the same 90 scans of the 3-D part made without seams (noise
and spikes drawn alike) showed a best gain above 25 in 1 of 360 bend readings (median 8, 90 %
below 13), with the seams in 56. The step takes sagitta out of the reading with it, so the
face's standard error grows (by a third on a 30 deg arc). Only where one face's flat is read
(:func:`geometry.face_radius._revolution_fit`): with both, each face has views of its own and
their mean halves what a step on one does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from geometry.face_radius import AxisFit

#: the fall of the residuals' sum of squares, in residual variances, a step must bring
STEP_GAIN = 25.0
#: the share of the face's used points each side of a step keeps at least
MIN_SIDE_SHARE = 0.08
#: candidate steps along the arc per subset of the bins (quantiles of the points' angle)
N_CUTS = 41


def arc_step(q: np.ndarray, normal: np.ndarray, col: np.ndarray, fit: AxisFit) -> np.ndarray | None:
    """The step of a registration seam along a bend's arc in its face fit: q (m, 2) mm the
    points in the bend plane, normal (m, 2) their section's normal in (r, z) (one per bin),
    col (m,) their bins (0..k-1), fit the revolution fit without a step -> the step's
    regressors (m, p) mm per mm of (dr, dz) (zero before it; the components its points move
    along), or None where no candidate brings STEP_GAIN.

    Each candidate's gain, from sums per bin: a step's points are a bin's points beyond the
    cut, minus the bin's share of them (its distance is free), so with nu the bin's normal,
    n its used points, b of them beyond the cut, R their residuals' sum and P their sum of the
    axis' derivatives made orthonormal (the residuals and those sum to zero over a bin), the
    step's normal matrix is sum b (1 - b / n) nu nu^T less the axis' share (sum P nu^T)^T
    (sum P nu^T), and its projection of the residuals sum R nu."""
    use = fit.use
    d = q[use] - fit.c
    phi = np.arctan2(d[:, 0], d[:, 1])
    cuts = np.quantile(phi, np.linspace(MIN_SIDE_SHARE, 1.0 - MIN_SIDE_SHARE, N_CUTS))
    k = int(col.max()) + 1
    bins = col[use]
    qj, _ = np.linalg.qr(fit.jac[use][:, :2])
    res = fit.res[use] - qj @ (qj.T @ fit.res[use])
    # the used points' sums per (interval between cuts, bin), then beyond each cut
    cell = np.searchsorted(cuts, phi) * k + bins
    sums = np.stack(
        [np.bincount(cell, w, (N_CUTS + 1) * k) for w in (None, res, qj[:, 0], qj[:, 1])]
    ).reshape(4, N_CUTS + 1, k)
    beyond = np.cumsum(sums[:, ::-1], axis=1)[:, ::-1][:, 1:]  # (4, cuts, k): phi > cut
    b, r_sum, p_sum = beyond[0], beyond[1], beyond[2:].transpose(1, 2, 0)  # p: (cuts, k, 2)
    n = np.maximum(sums[0].sum(0), 1.0)  # (k,)
    nu = np.zeros((k, 2))
    nu[bins] = normal[use]
    inside = _subsets(nu).astype(float)  # (s, k)
    # per subset and cut: the normal matrix, the axis' share and the projection
    xtx = np.einsum("sk,ck,ki,kj->scij", inside, b * (1.0 - b / n), nu, nu)
    qtx = np.einsum("sk,cka,kj->scaj", inside, p_sum, nu)
    gram = xtx - np.einsum("scai,scaj->scij", qtx, qtx) + 1e-12 * np.eye(2)
    proj = np.einsum("sk,ck,kj->scj", inside, r_sum, nu)
    gain = np.einsum("sci,sci->sc", proj, np.linalg.solve(gram, proj[..., None])[..., 0])
    s, c = np.unravel_index(int(np.argmax(gain)), gain.shape)
    if gain[s, c] / fit.var < STEP_GAIN:
        return None
    moved = (np.arctan2(*(q - fit.c).T) > cuts[c]) & (inside[s][col] > 0)
    step = moved[:, None] * normal
    return step[:, np.any(step != 0.0, axis=0)]


def _subsets(nu: np.ndarray) -> np.ndarray:
    """The subsets (6, k) bool of a face's bins a step may move (nu (k, 2) their section's
    normal in (r, z): the flat's has no z part, the edge arcs' the side they lie on): all; the
    flat with the edge arcs of z > 0, of z < 0; the flat; the edge arcs of z > 0, of z < 0."""
    side = np.sign(nu[:, 1])
    return np.stack([np.ones(len(nu), bool), side >= 0, side <= 0, side == 0, side > 0, side < 0])

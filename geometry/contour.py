"""The keystone's contour and the signed distance of points to it.

A station's shape is the array (n, 4) float ``(hw, hh, tx, ty)`` (mm, mm, 1, 1) of
:mod:`geometry.keystone`: in the station's frame q = (x along the width axis, y along the
height), mm, the flanks are the lines |x| = hw - ty y, the flats |y| = hh - tx x, all four edges
rounded with the part's one edge radius r. Here: the edge lines, the inner quadrilateral's
corners (the corner circles' centres) and their derivatives, and :func:`keystone_distance`, the
distance the keystone fit and its readers (faces, coverage, edge radius) work on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry import rows

_CORNERS = ((0, 1), (1, 2), (2, 3), (3, 0))  # corner k joins edge k and edge k + 1 (CCW)


def _edges(shape: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The four edge lines of shapes (k, 4): a x + b y = c with unit (a, b) -> (a (k, 4),
    b (k, 4), c (k, 4)); edge 0 right, 1 top, 2 left, 3 bottom (counter-clockwise)."""
    hw, hh, tx, ty = shape.T
    ny, nx = np.sqrt(1.0 + ty * ty), np.sqrt(1.0 + tx * tx)
    one = np.ones_like(hw)
    a = np.stack([one / ny, tx / nx, -one / ny, tx / nx], axis=1)
    b = np.stack([ty / ny, one / nx, ty / ny, -one / nx], axis=1)
    c = np.stack([hw / ny, hh / nx, hw / ny, hh / nx], axis=1)
    return a, b, c


def inner_vertices(shape: np.ndarray, r: float | np.ndarray) -> np.ndarray:
    """Corner circles' centres (k, 4, 2) mm of shapes (k, 4): the inner lines (moved in by r,
    mm, one or (k,)) meet there; corner 0 top right, 1 top left, 2 bottom left, 3 bottom right."""
    a, b, c = _edges(shape)
    c = c - np.reshape(r, (-1, 1))
    out = np.empty((len(shape), 4, 2))
    for k, (i, j) in enumerate(_CORNERS):
        det = a[:, i] * b[:, j] - a[:, j] * b[:, i]
        out[:, k, 0] = (c[:, i] * b[:, j] - c[:, j] * b[:, i]) / det
        out[:, k, 1] = (a[:, i] * c[:, j] - a[:, j] * c[:, i]) / det
    return out


def _vertex_jacobian(shape: np.ndarray, r: float) -> np.ndarray:
    """d(inner vertices)/d(shape, r): (k, 4 corners, 2, 5) by central differences (the ten
    shifted shapes in one batch: rows 2 p k.. the lower, (2 p + 1) k.. the upper of p)."""
    step, k = 1e-6, len(shape)
    shifted = np.tile(shape, (10, 1))
    radius = np.full(10 * k, float(r))
    for p in range(4):
        shifted[2 * p * k : (2 * p + 1) * k, p] -= step
        shifted[(2 * p + 1) * k : (2 * p + 2) * k, p] += step
    radius[8 * k : 9 * k], radius[9 * k :] = r - step, r + step
    v = inner_vertices(shifted, radius).reshape(5, 2, k, 4, 2)
    return np.moveaxis((v[:, 1] - v[:, 0]) / (2 * step), 0, -1)


@dataclass
class Distance:
    """The signed distance (outside > 0) of points to their keystone and what the fit needs:
    sd (m,) mm, grad (m, 2) unit outward normal, jac (m, 5) d sd / d (hw, hh, tx, ty, r) (or
    None), feature (m,) int (0-3 on an edge's flat, 4-7 on corner k - 4's arc) and along (m,)
    in [0, 1], the position along that feature (counter-clockwise)."""

    sd: np.ndarray
    grad: np.ndarray
    jac: np.ndarray | None
    feature: np.ndarray
    along: np.ndarray


def keystone_distance(
    q: np.ndarray,
    shape: np.ndarray,
    sec: np.ndarray,
    r: float,
    jacobian: bool = True,
    positions: bool = True,
) -> Distance:
    """Signed distance of points q (m, 2) mm, in their stations' frames, to their stations'
    keystones (shape (n_sec, 4); sec (m,) int the station of each point; edge radius r mm).

    Exact for the rounded quadrilateral: the nearest edge line of the inner quadrilateral, or
    its vertex where the foot falls beyond the edge's ends, minus r. The two flanks (and the two
    flats) mirror each other, so the nearer of each pair is found from |x| (|y|). What depends
    on the station and edge only (normals, ends) is looked up, and the corners' arithmetic is
    done on the points beyond an edge's end only.
    """
    hw, hh, tx, ty, ny, nx = np.take(_station_table(shape), sec, axis=1)
    x, y = q[:, 0], q[:, 1]
    f_flank = (np.abs(x) + ty * y - hw) / ny
    f_flat = (tx * x + np.abs(y) - hh) / nx
    flank = f_flank >= f_flat
    sd = np.where(flank, f_flank, f_flat)  # signed distance to the nearest side's line
    right, top = (x >= 0.0).view(np.uint8), (y >= 0.0).view(np.uint8)
    edge = np.take(_EDGE_OF_CODE, (flank.view(np.uint8) << 2) | (right << 1) | top)  # 0-3
    verts, normals, table = _edge_table(shape, r)
    key = 4 * sec + edge  # edge k runs from corner k - 1 to corner k
    start_x, start_y, run_x, run_y, length, j_hw, j_hh = np.take(table, key, axis=1)
    tau = ((x - start_x) * run_x + (y - start_y) * run_y) / length
    before = tau < 0.0
    ic = np.flatnonzero(before | (tau > length))
    before_ic, edge_ic = np.take(before, ic), np.take(edge, ic)
    corner_ic = np.where(before_ic, (edge_ic + 3) & 3, edge_ic)
    at = 4 * np.take(sec, ic) + corner_ic  # the points' corners
    d = rows.take(q, ic) - rows.take(verts, at)
    dn = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    grad_ic = d / dn[:, None]
    grad = rows.take(normals, key)  # the edge's outward normal
    n_edge_ic = rows.take(grad, ic)
    jac = None
    if jacobian:
        jt = np.zeros((5, len(q)))  # jac = jt.T (columns contiguous: the fit takes them as rows)
        jt[0], jt[1] = j_hw, j_hh
        jt[2] = np.where(flank, 0.0, x / nx - sd * tx / (nx * nx))
        jt[3] = np.where(flank, y / ny - sd * ty / (ny * ny), 0.0)
        jac = jt.T
        if len(ic):  # -grad . d(vertex) / d(shape, r), and -1 for r itself
            dv = rows.take(_vertex_jacobian(shape, r).reshape(-1, 2, 5), at)
            jac[ic] = -np.einsum("kj,kjp->kp", grad_ic, dv)
            jac[ic, 4] -= 1.0
    grad[ic], sd[ic] = grad_ic, dn - r
    if not positions:  # a Gauss-Newton step needs none
        return Distance(sd, grad, jac, np.zeros(0, int), np.zeros(0))
    along = tau / length
    along[ic] = _corner_along(grad_ic, n_edge_ic, before_ic)
    feature = edge.copy()
    feature[ic] = 4 + corner_ic
    return Distance(sd, grad, jac, feature, np.clip(along, 0.0, 1.0, out=along))


#: the edge (0 right, 1 top, 2 left, 3 bottom) of a point by 4 flank + 2 (x >= 0) + (y >= 0)
_EDGE_OF_CODE = np.array([3, 1, 3, 1, 2, 2, 0, 0])


def _station_table(shape: np.ndarray) -> np.ndarray:
    """Of shapes (n, 4): rows (hw, hh, tx, ty, the flanks' norm sqrt(1 + ty^2), the flats'
    sqrt(1 + tx^2)), (6, n)."""
    hw, hh, tx, ty = shape.T
    return np.stack([hw, hh, tx, ty, np.sqrt(1.0 + ty * ty), np.sqrt(1.0 + tx * tx)])


def _edge_table(shape: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of shapes (n, 4): the inner corners (4 n, 2) mm (row 4 station + corner), the edges'
    outward unit normals (4 n, 2) (row 4 station + edge; edge k runs from corner k - 1 to
    corner k) and per edge (column 4 station + edge) its start, its vector to its end (mm), its
    length (mm, at least 1e-12) and d (signed distance) / d (hw, hh) on its line, (7, 4 n)."""
    a, b, _ = _edges(shape)
    verts = inner_vertices(shape, r)
    starts = np.roll(verts, 1, axis=1).reshape(-1, 2)
    edges = verts.reshape(-1, 2) - starts
    table = np.zeros((7, len(starts)))
    table[:2], table[2:4] = starts.T, edges.T
    table[4] = np.maximum(np.hypot(*edges.T), 1e-12)
    flank = np.arange(len(starts)) % 2 == 0  # edges 0 and 2
    table[5] = np.where(flank, -np.abs(a.reshape(-1)), 0.0)
    table[6] = np.where(flank, 0.0, -np.abs(b.reshape(-1)))
    return verts.reshape(-1, 2), np.stack([a.reshape(-1), b.reshape(-1)], 1), table


def _corner_along(grad: np.ndarray, n_edge: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Position (0..1) on a corner arc from the direction grad (m, 2): the arc turns by about
    90 deg from the normal of its first edge (the foot's edge when it lies beyond that edge's
    end, else the edge after: then the normal is the arc's end)."""
    cross = n_edge[:, 0] * grad[:, 1] - n_edge[:, 1] * grad[:, 0]
    dot = n_edge[:, 0] * grad[:, 0] + n_edge[:, 1] * grad[:, 1]
    turn = np.arctan2(np.abs(cross), dot) / (0.5 * np.pi)
    return np.where(before, 1.0 - turn, turn)

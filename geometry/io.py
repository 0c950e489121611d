"""Reading scans into surface samples, cleaning them (fragments, units, plausibility), a budget.

Every input kind becomes one (n, 3) float array of surface samples in mm. A mesh is sampled
area-weighted (:func:`surface_samples`: the same density on every part of the surface, whatever
the tessellation, so a CAD export of a thousand long slivers is as good as a fine scan mesh); a
cloud gives its points. Both are capped at :data:`POINT_BUDGET` (the paper's "triangle
budget" is a point budget here: a deterministic uniform subsample, what decimation buys for a
sample-based section fit, at no cost). The file formats are :mod:`geometry.readers` (memory
maps and chunked text, no copy of the file); whoever needs the triangles, e.g. to show the
scan, reads them with :func:`read_triangles`. Beside the samples a scan carries its full
density for the bends' face fits (:mod:`geometry.dense`): a mesh's vertices, gathered in the
sampling's pass over the faces, and a binary cloud's every point. A file that is no readable scan
raises ScanError with a one-line reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry import dense, readers, rows
from geometry.errors import ScanError
from geometry.halves import in_row_halves
from geometry.source import ScanSource, Source, as_source

MESH_SUFFIXES = (".stl", ".ply", ".obj")
CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".asc")
#: fewest samples a hairpin scan can have and still give sections
MIN_POINTS = 2000
#: surface samples kept for the analysis (the paper's "triangle budget")
POINT_BUDGET = 100_000
#: faces whose areas are computed at once (bounds the memory of a huge mesh)
_AREA_CHUNK = 1 << 16


@dataclass
class Scan:
    """Surface samples of one scan.

    points_mm: (n, 3) float64, mm. kind: "mesh" or "points". n_triangles: faces in the file (0
    for a cloud). source: the path or a label. dense_mm: the scan at its full density for the
    bends' face fits (:mod:`geometry.dense`): a mesh's vertices, a binary cloud's every point (up
    to DENSE_MAX_POINTS), (v, 3) float32 mm; None: the samples are all (a text cloud).
    """

    points_mm: np.ndarray
    kind: str
    n_triangles: int = 0
    source: str = ""
    dense_mm: np.ndarray | None = None


# ------------------------------------------------------------------------------------- reading
#: how far a sample inside a face is moved from its plane toward the surface its corners'
#: normals describe (Phong tessellation; 1/2 would put a chord's points on a circular arc if the
#: corners' normals were the surface's; averaged over the faces around a corner they lean toward
#: the neighbouring flats, and 0.6, measured on CAD tessellations of 8 to 24 facets per bend,
#: reads their radii within 0.007 mm, where 0.5 left 0.021 mm)
PHONG = 0.6
#: ... on faces whose corners' normals are within 20 deg of the face's and whose edges are
#: shorter than this, mm
PHONG_CREASE = float(np.cos(np.radians(20.0)))
PHONG_EDGE_MM = 4.0


def _corner_normals(
    tri: readers.Triangles,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ids (f, 3) int32 of the faces' corners, unit normals (v, 3) of the corners: the
    area-weighted mean of the faces around each, area-weighted face normals (f, 3) float32 whose
    length is twice the face's area, the corners (v, 3) float32 mm: the mesh's vertices that
    faces use), computed in chunks (no (f, 3, 3) copy)."""
    ids, last = tri.vertex_ids()
    n_v = int(ids.max()) + 1
    normals = np.empty((tri.n_faces, 3), np.float32)
    if last is None:  # indexed faces: the vertices they use
        used = np.bincount(ids.ravel(), minlength=n_v) > 0
        vertices = np.asarray(tri.vertices[:n_v], np.float32)[used]
    else:  # a soup: each vertex is its last corner (every id is used)
        vertices = np.empty((n_v, 3), np.float32)
    for i, c in tri.blocks(_AREA_CHUNK):
        _face_normals(c, normals[i : i + len(c)])
        if last is not None:
            pick = last[3 * i : 3 * (i + len(c))]
            vertices[ids[i : i + len(c)].ravel()[pick]] = c.reshape(-1, 3)[pick]
    corner_n = np.zeros((n_v, 3), np.float32)
    for k in range(3):  # each corner adds its face's normal to its vertex
        for j in range(3):
            corner_n[:, j] += np.bincount(ids[:, k], weights=normals[:, j], minlength=n_v)
    corner_n /= np.maximum(rows.norm(corner_n), 1e-30)[:, None]
    return ids, corner_n, normals, vertices


def _face_normals(c: np.ndarray, out: np.ndarray) -> None:
    """Into out (k, 3): the faces' normals of corners c (k, 3, 3), ``np.cross(c1 - c0, c2 -
    c0)`` as numpy makes it (a1 b2 - a2 b1, ...), a coordinate at a time on (k,) columns."""
    cc = _columns(c)
    a, b = cc[1] - cc[0], cc[2] - cc[0]
    for j, (k, m) in enumerate(((1, 2), (2, 0), (0, 1))):
        out[:, j] = a[k] * b[m] - a[m] * b[k]


def face_weights(ids: np.ndarray, corner_n: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The share of the surface (f,) mm^2 each face stands for: its area projected onto the
    mean normal of its corners (:func:`_corner_normals`). A face on the surface counts with its
    area; the long faces of a spike (a vertex thrown off the surface) stand nearly edge-on to
    their corners' normals and count with the small footprint they had before."""
    weights = np.empty(len(ids))
    for i in range(0, len(ids), _AREA_CHUNK):
        f = ids[i : i + _AREA_CHUNK]
        mean_n = rows.take(corner_n, f[:, 0]) + rows.take(corner_n, f[:, 1])
        mean_n += rows.take(corner_n, f[:, 2])
        mean_n /= np.maximum(rows.norm(mean_n), 1e-30)[:, None]
        weights[i : i + len(f)] = rows.dot(normals[i : i + len(f)], mean_n)
    return 0.5 * np.maximum(weights, 0.0)


def surface_samples(
    tri: readers.Triangles, n_points: int = POINT_BUDGET, seed: int = 0, name: str = "mesh"
) -> np.ndarray:
    """n_points samples spread over the surface -> (n, 3) float64 mm, deterministic
    (:func:`mesh_samples`)."""
    return mesh_samples(tri, n_points, seed, name)[0]


def mesh_samples(
    tri: readers.Triangles, n_points: int = POINT_BUDGET, seed: int = 0, name: str = "mesh"
) -> tuple[np.ndarray, np.ndarray]:
    """n_points samples spread over the surface, (n, 3) float64 mm, deterministic, and the
    mesh's vertices (v, 3) float32 mm (its full density, :mod:`geometry.dense`).

    Each face gets its share (:func:`face_weights`) of the samples, to within one (stratified
    along the cumulative weight), uniform inside it and lifted off the face's plane toward the
    surface its corners' normals describe (:data:`PHONG`: a coarse CAD facet is a chord of a
    curved surface, and its samples would lie inside it). ScanError when the faces have no area.
    """
    ids, corner_n, normals, vertices = _corner_normals(tri)
    cdf = np.cumsum(face_weights(ids, corner_n, normals))
    if not (len(cdf) and cdf[-1] > 0 and np.isfinite(cdf[-1])):
        raise ScanError(f"{name}: the mesh's triangles have no area")
    rng = np.random.default_rng(seed)
    u = (np.arange(n_points) + rng.random(n_points)) * (cdf[-1] / n_points)
    fid = np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
    s = np.sqrt(rng.random(n_points))
    r2 = rng.random(n_points)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)  # barycentric (n, 3)
    # each sample alone: two halves on two threads (geometry.halves)
    parts = in_row_halves(lambda k: _lifted(tri, fid[k], w[k], ids, corner_n, normals), n_points)
    return np.concatenate(parts), vertices


def _lifted(
    tri: readers.Triangles,
    fid: np.ndarray,
    w: np.ndarray,
    ids: np.ndarray,
    corner_n: np.ndarray,
    normals: np.ndarray,
) -> np.ndarray:
    """The samples (k, 3) mm at barycentric w (k, 3) in the faces fid (k,) int, sorted, lifted
    toward the corners' normals (:func:`surface_samples`; ids, corner_n, normals as
    :func:`_corner_normals` gives them). Worked a coordinate at a time on (k,) columns (the
    same sums in the same order as row-wise: (a0 b0 + a1 b1) + a2 b2; strided (k, 3, 3) rows
    cost twice as much)."""
    c = _columns(tri.corners(fid))  # (3 corners, 3 coordinates, k)
    wk = np.ascontiguousarray(w.T)
    p = wk[0] * c[0]
    p += wk[1] * c[1]
    p += wk[2] * c[2]
    n = _columns(np.take(corner_n, rows.take(ids, fid), axis=0))  # the corners' normals
    # Phong: the mean of the point's projections onto the corners' tangent planes; only on
    # small faces off no crease (a long sliver lies on a flat, and a normal averaged across a
    # crease or an end face's edge says nothing of the surface inside the face)
    face_n = np.ascontiguousarray(rows.take(normals, fid).T)
    face_n = face_n / np.maximum(np.sqrt(_dot(face_n, face_n)), 1e-30)
    edge = np.maximum.reduce([np.sqrt(_dot(e, e)) for e in (c[k] - c[k - 1] for k in range(3))])
    crease = np.minimum.reduce([_dot(n[k], face_n) for k in range(3)])
    smooth = (crease > PHONG_CREASE) & (edge < PHONG_EDGE_MM)
    lift = np.zeros_like(p)
    for k in range(3):
        lift += wk[k] * (-_dot(p - c[k], n[k]) * n[k])
    return np.ascontiguousarray((p + PHONG * lift * smooth).T)


def _columns(a: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rows -> (3, 3, k) contiguous columns."""
    return np.ascontiguousarray(a.transpose(1, 2, 0))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products (k,) of columns a, b (3, k), summed as ``rows.dot`` sums."""
    return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]


def _mesh_file(src: Source) -> readers.Triangles:
    """The triangles of an STL, PLY or OBJ mesh file; ScanError for a PLY cloud."""
    if src.suffix == ".stl":
        data = src.map()
        if readers.is_binary_stl(data):
            return readers.binary_stl(data, src.name)
        return readers.ascii_stl(data, src.name)
    if src.suffix == ".obj":
        return readers.read_obj(src)
    tri, _ = readers.read_ply(src, 0, 0)
    if tri is None:
        raise ScanError(f"{src.name}: the file holds no triangles")
    return tri


def _check_source(src: Source, suffixes: tuple[str, ...], what: str) -> None:
    if src.suffix not in suffixes:
        raise ScanError(f"{src.name}: unsupported file type {src.suffix or '(none)'!r}; use {what}")
    if src.is_dir():
        raise IsADirectoryError(f"{src.name} is a directory")
    if src.stat().st_size == 0:
        raise ScanError(f"{src.name}: empty file")


def load_scan(
    source: ScanSource | Source,
    max_points: int = POINT_BUDGET,
    seed: int = 0,
    *,
    name: str | None = None,
) -> Scan:
    """Read a scan file (STL binary/ASCII, PLY binary/ASCII, OBJ, PCD, XYZ/ASC) -> :class:`Scan`
    of at most max_points surface samples (mm, unchecked): a mesh sampled by area, a cloud's
    points (a deterministic subset of a larger one); and its full density (``dense_mm``).

    source: a path, or an open binary file (read through its descriptor, never opened again
    by name); name: the scan's name for messages and its format's suffix (default: the path's
    or the file's). Raises ScanError for an unknown suffix, an empty, truncated or unreadable
    file. FileNotFoundError passes through (the CLI reports it).
    """
    src = as_source(source, name)
    _check_source(src, MESH_SUFFIXES + CLOUD_SUFFIXES, "STL, PLY, OBJ, PCD, XYZ or ASC")
    label = str(src.path) if src.path is not None else src.name
    if src.suffix == ".ply":
        tri, pts = readers.read_ply(src, max_points, seed)
        if pts is not None:
            return Scan(pts, "points", 0, label, dense.binary_cloud(src))
        assert tri is not None
    elif src.suffix == ".pcd":
        pts = readers.read_pcd(src, max_points, seed)
        return Scan(pts, "points", 0, label, dense.binary_cloud(src))
    elif src.suffix in (".xyz", ".asc"):
        return Scan(readers.read_xyz(src, max_points, seed), "points", 0, label)
    else:
        tri = _mesh_file(src)
    pts, vertices = mesh_samples(tri, max_points, seed, src.name)
    return Scan(pts, "mesh", tri.n_faces, label, vertices)


def read_triangles(
    source: ScanSource | Source, *, name: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The triangles of a mesh scan file (STL binary/ASCII, PLY, OBJ; a path or an open binary
    file, as for :func:`load_scan`): vertices (v, 3) float32 mm and faces (f, 3) int64 indices
    into them. A binary STL gives its triangle soup as stored (three vertices per face).

    Raises ScanError for a point-cloud format or a file without triangles, empty, truncated or
    unreadable; OSError (a missing file) passes through.
    """
    src = as_source(source, name)
    _check_source(src, MESH_SUFFIXES, "a mesh format (STL, PLY, OBJ)")
    return _mesh_file(src).indexed()


# ------------------------------------------------------------------------------------ cleaning
def voxel_downsample(points: np.ndarray, voxel_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids of occupied voxels.

    points: (n, 3) mm. Returns (centroids (m, 3) mm, label (n,) int index of each point's voxel).
    """
    keys = np.floor(points / voxel_mm).astype(np.int64)
    keys -= rows.column_min(keys)
    span = rows.column_max(keys) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, label, counts = np.unique(flat, return_inverse=True, return_counts=True)
    cent = np.stack([np.bincount(label, weights=points[:, k]) for k in range(3)], axis=1)
    return cent / counts[:, None], label


def check_points(points: np.ndarray, name: str = "scan") -> np.ndarray:
    """Finite, enough, millimetre-sized samples -> the finite ones; else ScanError."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    finite = rows.finite(pts)
    pts = pts if finite.all() else rows.select(pts, finite)
    if len(pts) == 0:
        raise ScanError(f"{name}: no points or vertices in the file")
    if len(pts) < MIN_POINTS:
        raise ScanError(
            f"{name}: only {len(pts)} surface points; a hairpin scan has many thousands"
        )
    extent = rows.column_max(pts) - rows.column_min(pts)
    diag = float(np.linalg.norm(extent))
    if diag < 1e-6:
        raise ScanError(f"{name}: all {len(pts)} points coincide; this is no scan")
    if diag < 2.0:
        raise ScanError(
            f"{name}: the part spans only {diag:.3g} units; coordinates look like metres "
            "(or inches), expected millimetres"
        )
    if diag > 5000.0:
        raise ScanError(
            f"{name}: the part spans {diag:.4g} units; expected a hairpin in millimetres"
        )
    return pts


@dataclass
class VoxelGraph:
    """The voxel-centroid graph of surface samples (n, 3) mm: centroids cent (k, 3) mm of the
    voxels of voxel_mm, label (n,) int each sample's voxel, pairs (e, 2) int the centroids
    closer than link_mm."""

    cent: np.ndarray
    label: np.ndarray
    pairs: np.ndarray
    voxel_mm: float
    link_mm: float


def voxel_graph(points: np.ndarray, voxel_mm: float = 1.0, link_mm: float = 1.8) -> VoxelGraph:
    """The :class:`VoxelGraph` of points (n, 3) mm."""
    from scipy.spatial import cKDTree

    cent, label = voxel_downsample(points, voxel_mm)
    pairs = cKDTree(cent).query_pairs(link_mm, output_type="ndarray")
    return VoxelGraph(cent, label, pairs, voxel_mm, link_mm)


def keep_largest_component(
    points: np.ndarray, voxel_mm: float = 1.0, link_mm: float = 1.8, name: str = "scan"
) -> np.ndarray:
    """Drop small disconnected fragments; raise ScanError for two comparable parts.

    points: (n, 3) mm. Components of the voxel-centroid graph with edges shorter than link_mm.
    Returns the points of the largest component, (m, 3) mm.
    """
    return largest_component(points, voxel_mm, link_mm, name)[0]


def largest_component(
    points: np.ndarray, voxel_mm: float = 1.0, link_mm: float = 1.8, name: str = "scan"
) -> tuple[np.ndarray, VoxelGraph | None]:
    """:func:`keep_largest_component`, and the :class:`VoxelGraph` of the points it returns
    when they are all of them (None when it dropped fragments): the rough centerline's graph
    (:func:`geometry.graph_guess.initial_guess`), not built twice."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = voxel_graph(points, voxel_mm, link_mm)
    cent, label, pairs = graph.cent, graph.label, graph.pairs
    coo = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(cent), len(cent))
    )
    n_comp, comp = connected_components(coo, directed=False)
    if n_comp > 1:
        sizes = np.bincount(comp[label], minlength=n_comp)
        order = np.argsort(sizes)[::-1]
        if sizes[order[1]] > 0.25 * sizes[order[0]]:
            raise ScanError(
                f"{name}: the scan holds {int(np.sum(sizes > 0.25 * sizes[order[0]]))} "
                "separate parts of similar size (two wires?); scan one hairpin"
            )
        return points[comp[label] == order[0]], None
    return points, graph


def point_budget(points: np.ndarray, max_points: int = POINT_BUDGET, seed: int = 0) -> np.ndarray:
    """Deterministic uniform subsample to at most max_points rows of (n, 3)."""
    if len(points) <= max_points:
        return points
    rng = np.random.default_rng(seed)
    return points[np.sort(rng.choice(len(points), max_points, replace=False))]

"""A scan at its full density, for the bends' face fits (:mod:`geometry.face_radius`).

The analysis works on a budget of surface samples (:data:`geometry.io.POINT_BUDGET`), but a
bend's face fit reads the radius off the sagitta of a short arc, where every independent
measurement counts. A mesh's noise sits on its vertices (a sample inside a face is a blend of
its three corners, and across a registration seam or a spike's faces a blend of two surfaces):
its full density is its vertices. A cloud's is its every point, up to DENSE_MAX_POINTS: a binary
PLY or PCD gives them straight from its map (:func:`binary_cloud`); a text cloud's rows are picked
before they are parsed, and its face fits read the samples. Each face fit cuts its bend's share
out of the whole (:func:`geometry.face_radius.near`).
"""

from __future__ import annotations

import numpy as np

from geometry.readers import (
    _pcd_counts,
    _pcd_header,
    _pcd_records,
    _ply_header,
    _ply_vertices,
    _xyz_columns,
    picked,
)
from geometry.source import ScanSource, Source, as_source

#: the most points of a cloud the face fits read (a deterministic uniform subset beyond): 4
#: times the budget, where a 30 deg bend's one face reads with half the samples' standard error
#: (set when the seams' allowance FACE_SHALLOW_MM was 0.07 mm; measured again at full density it
#: is 0.025, so more points would still count there); a 1 M-point cloud read whole cost 0.2 s a
#: scan more (its bends' shares of 100k points each), at 400k 0.1 s
DENSE_MAX_POINTS = 400_000


def binary_cloud(
    source: ScanSource | Source, max_points: int = DENSE_MAX_POINTS, seed: int = 0
) -> np.ndarray | None:
    """Every point of a binary PLY or PCD cloud (a deterministic uniform subset of max_points of
    a larger one), (n, 3) float32 mm straight from the map (for the bends' face fits,
    :mod:`geometry.face_radius`); None for anything else: a text cloud (its rows are picked
    before they are parsed), a mesh, a layout trimesh / Open3D read."""
    src = as_source(source)
    data = src.map()
    if src.suffix == ".pcd":
        h, offset = _pcd_header(data, src.name)
        names = h.get("FIELDS", [])
        if h.get("DATA", [""])[:1] != ["binary"] or not {"x", "y", "z"} <= set(names):
            return None
        counts, n = _pcd_counts(h, len(names), src.name)
        rec, xyz = _pcd_records(data, offset, h, names, counts, n, src.name), list("xyz")
    else:
        fmt, elements, offset = _ply_header(data, src.name)
        vert = next((e for e in elements if e.name == "vertex"), None)
        faces = any(e.count for e in elements if e is not vert)
        if fmt == "ascii" or vert is None or elements[0] is not vert or faces:
            return None
        endian = "<" if fmt == "binary_little_endian" else ">"
        rec, xyz = _ply_vertices(data, offset, vert, endian, _xyz_columns(vert, src.name), src.name)
    rec = picked(rec, max_points, seed)
    out = np.empty((len(rec), 3), np.float32)  # a column at a time: no copy beside it
    for k, c in enumerate(xyz):
        out[:, k] = rec[c]
    return out

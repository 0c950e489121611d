"""The first, rough centerline of a scanned wire (paper 4.3.1, step 2): voxel centroids of the
surface, a radius graph, geodesic distance from one end (Dijkstra both ways); bin centroids along
that distance give an ordered polyline.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geometry.errors import ScanError

if TYPE_CHECKING:
    from geometry.io import VoxelGraph


def initial_guess(
    points: np.ndarray,
    voxel_mm: float = 1.0,
    link_mm: float = 1.8,
    bin_mm: float = 1.5,
    name: str = "scan",
    graph: VoxelGraph | None = None,
) -> np.ndarray:
    """Ordered rough centerline (k, 3) mm from the geodesic distance on a voxel graph (graph:
    the points' :class:`geometry.io.VoxelGraph` when built already, of voxel_mm and link_mm;
    else built here)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from geometry.io import voxel_graph

    wanted = (len(points), voxel_mm, link_mm)
    if graph is None or (len(graph.label), graph.voxel_mm, graph.link_mm) != wanted:
        graph = voxel_graph(points, voxel_mm, link_mm)
    cent, pairs = graph.cent, graph.pairs
    if len(pairs) == 0:
        raise ScanError(f"{name}: the surface samples are too sparse to form a wire")
    dist = np.linalg.norm(cent[pairs[:, 0]] - cent[pairs[:, 1]], axis=1)
    g = coo_matrix((dist, (pairs[:, 0], pairs[:, 1])), shape=(len(cent),) * 2).tocsr()
    d0 = dijkstra(g, directed=False, indices=0)
    a = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    da = dijkstra(g, directed=False, indices=a)
    b = int(np.argmax(np.where(np.isfinite(da), da, -1)))
    db = dijkstra(g, directed=False, indices=b)
    length = da[b]
    ok = np.isfinite(da) & np.isfinite(db)
    s = np.maximum(0.5 * (da[ok] + (length - db[ok])), 0.0)  # (no inf - inf off the graph)
    c = cent[ok]
    k = np.floor(s / bin_mm).astype(int)
    n = k.max() + 1
    cnt = np.bincount(k, minlength=n)
    sums = np.stack([np.bincount(k, weights=c[:, j], minlength=n) for j in range(3)], 1)
    keep = cnt > 0
    guess = sums[keep] / cnt[keep, None]
    if len(guess) < 4:
        raise ScanError(f"{name}: the part is too short for a wire ({length:.1f} mm)")
    return guess

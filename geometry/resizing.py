"""Resizing a mesh to the triangle count a scan is to have: our own sweep re-swept at that density,
another mesh refined by conforming longest-edge bisection or simplified by Open3D's quadric
decimation, whose vertices then carry less of the scanner's noise (:func:`decimated_noise_scale`).
"""

from __future__ import annotations

import numpy as np

from geometry.sweep import DEFAULT_CHORD_TOL_MM, sweep_mesh


def face_label(mesh) -> np.ndarray:
    """The sweep's face labels (f,) int8 of a mesh (0 side, 1 start cap, 2 end cap), or zeros."""
    lab = mesh.metadata.get("synth", {}).get("face_label") if mesh.metadata else None
    if lab is not None and len(lab) == len(mesh.faces):
        return np.asarray(lab, np.int8)
    return np.zeros(len(mesh.faces), np.int8)


def bisect_to(
    vertices: np.ndarray,
    faces: np.ndarray,
    target_faces: int,
    labels: np.ndarray | None = None,
    max_passes: int = 40,
):
    """Refine a triangle mesh to ~target_faces by conforming longest-edge bisection.

    vertices (n, 3) float, faces (m, 3) int, labels (m,) per face (inherited by the halves).
    In each pass the edges that are the longest edge of every face beside them are split at
    their midpoints (both neighbours at once, so no T-junctions: a watertight mesh stays
    watertight, orientation is kept). Returns (vertices, faces, labels).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    lab = np.zeros(len(f), np.int8) if labels is None else np.asarray(labels, np.int8)
    for _ in range(max_passes):
        need = target_faces - len(f)
        if need < 2:
            break
        # edge k of a face is opposite vertex k: (f[k+1], f[k+2])
        e = np.stack([f[:, [1, 2]], f[:, [2, 0]], f[:, [0, 1]]], axis=1)  # (m, 3, 2)
        length = np.linalg.norm(v[e[..., 0]] - v[e[..., 1]], axis=-1)  # (m, 3)
        longest = np.argmax(length, axis=1)
        key = np.sort(e.reshape(-1, 2), axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1, 3)
        adjacent = np.bincount(inv.ravel(), minlength=len(uniq))
        chosen_edge = inv[np.arange(len(f)), longest]
        votes = np.bincount(chosen_edge, minlength=len(uniq))
        ok = (votes == adjacent) & (votes > 0)
        cand = np.flatnonzero(ok)
        if len(cand) == 0:
            break
        # each split adds (faces beside it) triangles; split the longest first, up to the need
        elen = np.linalg.norm(v[uniq[cand, 0]] - v[uniq[cand, 1]], axis=1)
        cand = cand[np.argsort(-elen, kind="stable")]
        cum = np.cumsum(adjacent[cand])
        cand = cand[: max(1, int(np.searchsorted(cum, need, side="right")))]
        new_id = np.full(len(uniq), -1, np.int64)
        new_id[cand] = len(v) + np.arange(len(cand))
        v = np.concatenate([v, 0.5 * (v[uniq[cand, 0]] + v[uniq[cand, 1]])])
        fi = np.flatnonzero(new_id[chosen_edge] >= 0)
        k = longest[fi]
        a = f[fi, k]
        b = f[fi, (k + 1) % 3]
        c = f[fi, (k + 2) % 3]
        mid = new_id[chosen_edge[fi]]
        keep = np.ones(len(f), bool)
        keep[fi] = False
        f = np.concatenate([f[keep], np.stack([a, b, mid], 1), np.stack([a, mid, c], 1)])
        lab = np.concatenate([lab[keep], lab[fi], lab[fi]])
    return v, f, lab


def resize(mesh, target_triangles: int):
    """Mesh with ~target_triangles faces, its face labels and its vertices' noise scale (v,)
    or None for 1 (step 1 of :func:`geometry.scanner.scan`; :func:`decimated_noise_scale`)."""
    import trimesh

    meta = mesh.metadata.get("synth") if mesh.metadata else None
    if meta is not None:
        # our own sweep: re-sweep at the requested density (exact surface) if it is untouched
        again = sweep_mesh(
            meta["elements"],
            meta["wire_mm"],
            target_triangles=target_triangles,
            section_segments_per_corner=meta.get("section_segments_per_corner", 8),
            chord_tol_mm=meta.get("chord_tol_mm", DEFAULT_CHORD_TOL_MM),
            equal_area_corners=meta.get("equal_area_corners", True),
            bend_segments=meta.get("bend_segments"),
            section_map=meta.get("section_map"),
        )
        if np.allclose(again.bounds, mesh.bounds, atol=1e-6):
            return again, face_label(again), None
    labels = face_label(mesh)
    if len(mesh.faces) < target_triangles:
        v, f, lab = bisect_to(mesh.vertices, mesh.faces, target_triangles, labels)
        return trimesh.Trimesh(v, f, process=False, validate=False), lab, None
    if len(mesh.faces) > 1.02 * target_triangles:
        import open3d as o3d
        from scipy.spatial import cKDTree

        om = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)
        )
        om = om.simplify_quadric_decimation(int(target_triangles))
        out = trimesh.Trimesh(np.asarray(om.vertices), np.asarray(om.triangles), process=False)
        _, near = cKDTree(mesh.triangles_center).query(out.triangles_center)
        scale = decimated_noise_scale(out.vertices, out.faces, mesh.area / len(mesh.vertices))
        return out, labels[near], scale
    return mesh, labels, None


def decimated_noise_scale(
    vertices: np.ndarray, faces: np.ndarray, fine_area_per_vertex_mm2: float
) -> np.ndarray:
    """How much of one measured point's noise each vertex of a simplified mesh carries -> (v,)
    float in (0, 1].

    A scanner measures a dense surface and then simplifies it where it is flat: a vertex left
    standing for k of the dense vertices is placed by a least-squares fit (the quadric) over all
    of them, so its noise is sigma / sqrt(k). k is the vertex's share of the area (a third of its
    faces' area, (v, 3) mm and (f, 3) int) over the dense mesh's area per vertex (mm^2): noise of
    a full sigma on a vertex that stands for a 10 mm^2 patch would be a wave across the patch,
    which no scanner's simplification leaves.
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    face_area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    share = np.bincount(faces.ravel(), np.repeat(face_area / 3.0, 3), minlength=len(vertices))
    k = np.maximum(share / fine_area_per_vertex_mm2, 1.0)
    return 1.0 / np.sqrt(k)

"""Reading scan files: the triangles of a mesh file, the same for binary STL, ASCII STL, PLY, OBJ.

Truth: the swept mesh the file was written from (its triangles as corner coordinates).
"""

from __future__ import annotations

import numpy as np
import pytest
from geomkit import PAPER, WIRE_MM

from geometry import scanner, sweep
from geometry.errors import ScanError
from geometry.io import load_scan, read_triangles


@pytest.fixture(scope="module")
def result():
    return scanner.scan(sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5), seed=4)


@pytest.mark.parametrize(
    "suffix, ascii", [(".stl", False), (".stl", True), (".ply", False), (".obj", False)]
)
def test_read_triangles_gives_the_written_mesh(tmp_path, result, suffix, ascii):
    path = scanner.write_scan(result, tmp_path / f"part{suffix}", ascii=ascii)
    vertices, faces = read_triangles(path)
    assert vertices.shape[1] == 3 and faces.shape == (len(result.mesh.faces), 3)
    assert faces.dtype == np.int64 and faces.min() >= 0 and faces.max() < len(vertices)
    # every vertex is one of the mesh's (float32 in STL), every face one of its faces
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(result.mesh.vertices).query(vertices)
    assert dist.max() < 1e-4
    got = {tuple(sorted(t)) for t in idx[faces].tolist()}
    assert got == {tuple(sorted(t)) for t in result.mesh.faces.tolist()}


def test_read_triangles_refuses_what_holds_no_triangles(tmp_path, result):
    cloud = scanner.scan(sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5), seed=4, point_cloud=True)
    for name in ("cloud.ply", "cloud.xyz"):
        with pytest.raises(ScanError):
            read_triangles(scanner.write_scan(cloud, tmp_path / name))
    data = scanner.to_bytes(result, "stl")
    (tmp_path / "cut.stl").write_bytes(data[: len(data) // 2])
    with pytest.raises(ScanError, match="truncated"):
        read_triangles(tmp_path / "cut.stl")
    (tmp_path / "junk.obj").write_text("this is no obj\n")
    with pytest.raises(ScanError):
        read_triangles(tmp_path / "junk.obj")


@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj"])
def test_a_mesh_scan_carries_its_vertices_for_the_face_fits(tmp_path, result, suffix):
    """A mesh's full density is its vertices (where its noise sits): every one its faces use,
    once, beside the budget's area samples."""
    scan = load_scan(scanner.write_scan(result, tmp_path / f"part{suffix}"), max_points=5000)
    assert len(scan.points_mm) == 5000 and scan.dense_mm is not None
    from scipy.spatial import cKDTree

    used = np.unique(result.mesh.faces)
    dist, idx = cKDTree(result.mesh.vertices[used]).query(scan.dense_mm)
    assert dist.max() < 1e-4 and len(scan.dense_mm) == len(used) == len(np.unique(idx))


@pytest.mark.parametrize("name, dense", [("c.ply", True), ("c.pcd", True), ("c.xyz", False)])
def test_a_binary_cloud_carries_every_point_a_text_cloud_its_budget(tmp_path, name, dense):
    """A binary cloud gives every point from its map beside the budget's subset of them; a text
    cloud (rows picked before they are parsed) the subset alone."""
    cloud = scanner.scan(sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5), seed=4, point_cloud=True)
    fmt = {"c.ply": "ply", "c.pcd": "pcd_binary", "c.xyz": "xyz"}[name]
    scan = load_scan(scanner.write_scan(cloud, tmp_path / name, fmt=fmt), max_points=5000)
    assert len(scan.points_mm) == 5000
    if not dense:
        assert scan.dense_mm is None
        return
    assert scan.dense_mm is not None and scan.dense_mm.dtype == np.float32
    assert np.array_equal(scan.dense_mm, cloud.points.astype(np.float32))
    # the budget's points are some of them
    rows = {tuple(p) for p in scan.dense_mm.astype(np.float64).tolist()}
    assert all(tuple(p) in rows for p in scan.points_mm.tolist())
    # past DENSE_MAX_POINTS, a uniform subset of them
    from geometry.dense import binary_cloud

    few = binary_cloud(tmp_path / name, max_points=3000)
    assert few is not None and 2900 < len(few) <= 3000
    assert {tuple(p) for p in few.astype(np.float64).tolist()} <= rows


def test_mesh_samples_lie_where_the_phong_rule_puts_them(result):
    """A sample at barycentric w in a face moves toward its corners' normals n_k by PHONG times
    the w-weighted mean of its projections onto their tangent planes (faces on no crease and
    shorter than PHONG_EDGE_MM); worked a coordinate at a time, the same floats as row by row."""
    from geometry import io, readers

    mesh = result.mesh
    tri = readers.Triangles(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces))
    ids, corner_n, normals, _ = io._corner_normals(tri)
    rng = np.random.default_rng(0)
    fid = np.sort(rng.integers(0, len(mesh.faces), 4000))
    w = rng.dirichlet(np.ones(3), 4000)
    c = tri.corners(fid)
    p = np.einsum("nk,nkj->nj", w, c)
    n = corner_n[ids[fid]]
    face_n = normals[fid] / np.linalg.norm(normals[fid], axis=1, keepdims=True)
    edge = np.max([np.linalg.norm(c[:, k] - c[:, k - 1], axis=1) for k in range(3)], axis=0)
    smooth = (np.einsum("nkj,nj->nk", n, face_n).min(1) > io.PHONG_CREASE) & (
        edge < io.PHONG_EDGE_MM
    )
    off = -np.stack([np.einsum("nj,nj->n", p - c[:, k], n[:, k]) for k in range(3)], 1)
    want = p + io.PHONG * np.einsum("nk,nkj->nj", w, off[..., None] * n) * smooth[:, None]
    got = io._lifted(tri, fid, w, ids, corner_n, normals)
    assert smooth.mean() > 0.5 and np.abs(got - want).max() < 1e-12


def test_the_fragment_check_hands_its_voxel_graph_to_the_rough_centerline(result):
    """The voxel graph of a scan kept whole is the one the rough centerline builds (the same
    guess from it); a scan that lost a fragment hands none on (its graph is of other points)."""
    from geometry.graph_guess import initial_guess
    from geometry.io import largest_component

    points = np.asarray(result.mesh.vertices, float)
    kept, graph = largest_component(points)
    assert kept is points and graph is not None
    assert np.array_equal(initial_guess(points, graph=graph), initial_guess(points))
    fragment = points[:50] + np.array([0.0, 0.0, 40.0])
    kept, graph = largest_component(np.vstack([points, fragment]))
    assert graph is None and np.array_equal(kept, points)

"""The scanner simulation (noise, holes, partial end faces, fragments, pose, resizing) and the
scan files it writes.

The truth here is the rigid-motion definition, the set noise and the files read back by the
loader, not the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geomkit import PAPER, SPATIAL, WIRE_MM

from geometry import resizing, scanner, sweep


@pytest.fixture(scope="module")
def spatial_mesh():
    return sweep.sweep_mesh(SPATIAL, WIRE_MM)


def test_noise_along_vertex_normals_has_the_set_sd(spatial_mesh):
    r = scanner.scan(
        spatial_mesh, seed=3, sigma_mm=0.02, holes=0, random_pose=False, partial_end_faces=False
    )
    assert len(r.mesh.vertices) == len(spatial_mesh.vertices)
    disp = r.mesh.vertices - spatial_mesh.vertices
    n = spatial_mesh.vertex_normals
    along = np.einsum("ij,ij->i", disp, n)
    assert np.linalg.norm(disp - along[:, None] * n, axis=1).max() < 1e-12
    assert np.std(along) == pytest.approx(0.02, rel=0.02)
    assert abs(np.mean(along)) < 0.001


def test_point_cloud_noise_and_normals(spatial_mesh):
    r = scanner.scan(
        spatial_mesh,
        seed=4,
        sigma_mm=0.01,
        holes=0,
        random_pose=False,
        point_cloud=True,
        n_points=60_000,
    )
    p, n = r.points, r.normals
    assert p.shape == (60_000, 3) and n.shape == (60_000, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    # first leg, points on the two wide flats: signed distance to the flat = |y| - h/2
    w, h, rr = WIRE_MM["width_mm"], WIRE_MM["height_mm"], WIRE_MM["edge_radius_mm"]
    sel = (
        (p[:, 0] > 5)
        & (p[:, 0] < 45)
        & (np.abs(p[:, 2]) < w / 2 - rr - 0.05)
        & (np.abs(p[:, 1]) > 0.5)
    )
    dist = np.abs(p[sel, 1]) - h / 2
    assert sel.sum() > 2000
    assert np.std(dist) == pytest.approx(0.01, rel=0.06)
    np.testing.assert_allclose(np.abs(n[sel, 1]), 1.0, atol=1e-9)
    # area-weighted: the share on those flats matches their share of the area
    share_area = 2 * 40 * (w - 2 * rr - 0.1) / spatial_mesh.area
    assert sel.mean() == pytest.approx(share_area, rel=0.05)


def test_holes_remove_patches_not_sections(spatial_mesh):
    r = scanner.scan(
        spatial_mesh,
        seed=5,
        sigma_mm=0.0,
        holes=6,
        hole_radius_mm=1.5,
        random_pose=False,
        partial_end_faces=False,
    )
    removed = spatial_mesh.area - r.mesh.area
    assert 0.8 * 6 * math.pi * 1.5**2 < removed < 1.2 * 6 * math.pi * 1.5**2
    assert r.info["removed_area_mm2"] == pytest.approx(removed, rel=1e-9)
    centers = r.info["hole_centers_mm"]
    assert centers.shape == (6, 3)
    tc, tn = r.mesh.triangles_center, r.mesh.face_normals
    from scipy.spatial import cKDTree

    _, near = cKDTree(spatial_mesh.triangles_center).query(centers)
    for c, cn in zip(centers, spatial_mesh.face_normals[near]):
        d = np.linalg.norm(tc - c, axis=1)
        assert d.min() > 1.5 - 0.3  # a hole around the centre ...
        assert np.any((d < 6.0) & (tn @ cn < -0.9))  # ... but the opposite wall is there
    assert not r.mesh.is_watertight


def test_partial_end_faces_drop_part_of_each_cap(spatial_mesh):
    lab = spatial_mesh.metadata["synth"]["face_label"]
    r = scanner.scan(spatial_mesh, seed=6, sigma_mm=0.0, holes=0, random_pose=False)
    lab2 = r.mesh.metadata["scan_face_label"]
    assert (lab2 == 0).sum() == (lab == 0).sum()  # the side is untouched
    for cap in (1, 2):
        kept = (lab2 == cap).sum() / (lab == cap).sum()
        assert 0.15 < kept < 0.85


def test_pose_is_rigid(spatial_mesh):
    r = scanner.scan(spatial_mesh, seed=7, sigma_mm=0.0, holes=0, partial_end_faces=False)
    rot, shift = r.pose[:3, :3], r.pose[:3, 3]
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert np.abs(r.pose[3]).tolist() == [0, 0, 0, 1]
    assert np.linalg.norm(shift) > 1.0 and not np.allclose(rot, np.eye(3))
    np.testing.assert_allclose(r.mesh.vertices, spatial_mesh.vertices @ rot.T + shift, atol=1e-9)
    i = np.random.default_rng(0).integers(0, len(spatial_mesh.vertices), (500, 2))
    v0, v1 = spatial_mesh.vertices, r.mesh.vertices
    np.testing.assert_allclose(
        np.linalg.norm(v1[i[:, 0]] - v1[i[:, 1]], axis=1),
        np.linalg.norm(v0[i[:, 0]] - v0[i[:, 1]], axis=1),
        atol=1e-9,
    )
    assert r.mesh.volume == pytest.approx(spatial_mesh.volume, rel=1e-9)


def test_deterministic_for_a_seed(spatial_mesh):
    kw = dict(holes=4, fragments=2)
    a, b = scanner.scan(spatial_mesh, seed=11, **kw), scanner.scan(spatial_mesh, seed=11, **kw)
    c = scanner.scan(spatial_mesh, seed=12, **kw)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.array_equal(a.pose, c.pose)
    p = scanner.scan(spatial_mesh, seed=11, point_cloud=True, n_points=5000)
    q = scanner.scan(spatial_mesh, seed=11, point_cloud=True, n_points=5000)
    np.testing.assert_array_equal(p.points, q.points)


def test_fragments_are_small_blobs_beside_the_wire(spatial_mesh):
    import trimesh
    from scipy.spatial import cKDTree

    r = scanner.scan(
        spatial_mesh,
        seed=8,
        sigma_mm=0.0,
        holes=0,
        random_pose=False,
        partial_end_faces=False,
        fragments=3,
    )
    lab = r.mesh.metadata["scan_face_label"]
    blobs = trimesh.Trimesh(r.mesh.vertices, r.mesh.faces[lab == 3], process=True)
    parts = blobs.split(only_watertight=False)
    assert len(parts) == 3
    tree = cKDTree(spatial_mesh.vertices)
    for part in parts:
        d = tree.query(part.vertices)[0]
        assert 0.3 < d.min() < 4.0 and np.ptp(part.vertices, axis=0).max() < 3.0
    wire = trimesh.Trimesh(r.mesh.vertices, r.mesh.faces[lab != 3], process=True)
    assert len(wire.split(only_watertight=False)) == 1


def test_target_triangles(spatial_mesh):
    import trimesh

    r = scanner.scan(
        spatial_mesh,
        seed=9,
        target_triangles=170_000,
        holes=0,
        partial_end_faces=False,
        sigma_mm=0.0,
        random_pose=False,
    )
    assert abs(len(r.mesh.faces) - 170_000) < 0.03 * 170_000
    assert r.mesh.is_watertight
    assert r.mesh.volume == pytest.approx(spatial_mesh.volume, rel=1e-4)
    # a foreign mesh (no synth metadata) is refined by conforming bisection: still closed
    plain = trimesh.Trimesh(spatial_mesh.vertices, spatial_mesh.faces, process=False)
    r = scanner.scan(
        plain, seed=9, target_triangles=200_000, holes=0, sigma_mm=0.0, random_pose=False
    )
    assert abs(len(r.mesh.faces) - 200_000) <= 2
    assert r.mesh.is_watertight and r.mesh.is_winding_consistent
    assert r.mesh.volume == pytest.approx(spatial_mesh.volume, rel=1e-9)


def test_decimated_vertex_noise_is_that_of_the_points_it_stands_for():
    # a flat 4 x 2 mm rectangle in two triangles: each corner's share is a third of its faces'
    # area; over a dense mesh of 0.1 mm^2 per vertex it stands for that many measured points
    v = np.array([[0.0, 0, 0], [4, 0, 0], [4, 2, 0], [0, 2, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    share = np.array([8 / 3, 4 / 3, 8 / 3, 4 / 3])
    assert resizing.decimated_noise_scale(v, f, 0.1) == pytest.approx(1 / np.sqrt(share / 0.1))
    # never more than one point's noise, however small a vertex's share
    assert resizing.decimated_noise_scale(v, f, 100.0) == pytest.approx(np.ones(4))


def test_a_decimated_scan_carries_its_vertices_share_of_the_noise():
    import trimesh

    fine = sweep.sweep_mesh(SPATIAL, WIRE_MM, target_triangles=120_000)
    plain = trimesh.Trimesh(fine.vertices, fine.faces, process=False)  # decimated, not re-swept
    kw = dict(seed=5, target_triangles=20_000, holes=0, partial_end_faces=False)
    clean = scanner.scan(plain, sigma_mm=0.0, random_pose=False, **kw).mesh
    noisy = scanner.scan(plain, sigma_mm=0.01, random_pose=False, **kw).mesh
    along = np.einsum("ij,ij->i", noisy.vertices - clean.vertices, clean.vertex_normals)
    scale = resizing.decimated_noise_scale(
        clean.vertices, clean.faces, fine.area / len(fine.vertices)
    )
    # the straights' big faces stand for tens of dense vertices: their noise is sigma / sqrt(k)
    coarse = scale < 0.3
    assert coarse.sum() > 100
    assert np.std(along[coarse]) < 0.004
    assert np.std(along / scale) == pytest.approx(0.01, rel=0.05)


@pytest.mark.parametrize(
    "suffix, ascii", [(".stl", False), (".stl", True), (".ply", False), (".obj", False)]
)
def test_mesh_files_read_back(tmp_path, suffix, ascii):
    import open3d as o3d
    import trimesh

    mesh = sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5)
    r = scanner.scan(mesh, seed=1)
    path = scanner.write_scan(r, tmp_path / f"part{suffix}", ascii=ascii)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temp file left
    if suffix == ".stl":
        head = path.read_bytes()[:5]
        assert (head == b"solid") == ascii
    back = trimesh.load(path, force="mesh")
    assert len(back.faces) == len(r.mesh.faces)
    assert back.area == pytest.approx(r.mesh.area, rel=1e-5)
    o = o3d.io.read_triangle_mesh(str(path))
    assert len(o.triangles) == len(r.mesh.faces)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_point_files_read_back(tmp_path, suffix):
    import open3d as o3d

    mesh = sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5)
    r = scanner.scan(mesh, seed=2, point_cloud=True, n_points=3000)
    path = scanner.write_scan(r, tmp_path / f"cloud{suffix}")
    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points)
    np.testing.assert_allclose(pts, r.points, atol=2e-5 * np.abs(r.points).max())
    if suffix != ".xyz":
        np.testing.assert_allclose(np.asarray(pc.normals), r.normals, atol=1e-6)
    if suffix == ".ply":
        import trimesh

        assert len(trimesh.load(path).vertices) == 3000


def test_bad_format_and_bad_elements_raise(tmp_path):
    mesh = sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5)
    r = scanner.scan(mesh, seed=1, point_cloud=True, n_points=100)
    with pytest.raises(ValueError, match="stl"):
        scanner.write_scan(r, tmp_path / "x.stl")
    with pytest.raises(ValueError, match="element 1"):
        sweep.centerline([PAPER[0], {"kind": "B", "angle_deg": -5, "radius_mm": 4}], WIRE_MM)
    with pytest.raises(ValueError, match="element 0"):
        sweep.centerline([{"kind": "Q"}], WIRE_MM)


def test_write_scan_takes_the_last_known_suffix(tmp_path):
    import trimesh

    r = scanner.scan(sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.5), seed=1)
    path = scanner.write_scan(r, tmp_path / ".part.stl.tmp")
    assert path.read_bytes()[:5] != b"solid"
    assert len(trimesh.load(path, file_type="stl").faces) == len(r.mesh.faces)
    assert scanner.to_bytes(r, "stl") == path.read_bytes()
    with pytest.raises(ValueError, match="no scan format"):
        scanner.write_scan(r, tmp_path / "part.tmp")

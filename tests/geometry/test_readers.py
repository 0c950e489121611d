"""Reading scans: every format gives samples on the scanned surface; clouds beyond the point
budget are subsampled while reading; binary files are mapped and text parsed in chunks, so a
file is never copied into memory whole.

Truth: the swept mesh / the scanner's cloud the file was written from.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from geomkit import PAPER, WIRE_MM
from scipy.spatial import cKDTree

from geometry import io, readers, scanner, sweep
from geometry.errors import ScanError


@pytest.fixture(scope="module")
def mesh_scan():
    return scanner.scan(sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.4), seed=4, sigma_mm=0.0)


@pytest.fixture(scope="module")
def cloud_scan():
    mesh = sweep.sweep_mesh(PAPER, WIRE_MM, step_mm=0.4)
    return scanner.scan(mesh, seed=4, sigma_mm=0.0, point_cloud=True, n_points=60_000)


@pytest.mark.parametrize("fmt", ["stl", "stl_ascii", "ply", "ply_ascii", "obj"])
def test_mesh_formats_sample_the_surface(tmp_path, mesh_scan, fmt):
    suffix = {"stl_ascii": "stl", "ply_ascii": "ply"}.get(fmt, fmt)
    path = tmp_path / f"part.{suffix}"
    path.write_bytes(scanner.to_bytes(mesh_scan, fmt))
    scan = io.load_scan(path, max_points=50_000)
    assert scan.kind == "mesh" and scan.n_triangles == len(mesh_scan.mesh.faces)
    assert scan.points_mm.shape == (50_000, 3)
    # every sample lies on the mesh's surface (its triangles; the lift toward the corners'
    # normals stays within the facets' sag)
    assert np.max(_surface_distance(mesh_scan.mesh, scan.points_mm)) < 0.01
    # and they cover it: every vertex has a sample near it
    near = cKDTree(scan.points_mm).query(mesh_scan.mesh.vertices[::7])[0]
    assert np.percentile(near, 99) < 0.5


@pytest.mark.parametrize(
    "fmt", ["ply", "ply_xyz", "ply_ascii", "pcd", "pcd_binary", "xyz", "xyzn", "asc"]
)
def test_cloud_formats_give_the_points(tmp_path, cloud_scan, fmt):
    suffix = {"ply_xyz": "ply", "ply_ascii": "ply", "pcd_binary": "pcd", "xyzn": "xyz"}.get(
        fmt, fmt
    )
    path = tmp_path / f"cloud.{suffix}"
    path.write_bytes(scanner.to_bytes(cloud_scan, fmt))
    scan = io.load_scan(path)
    assert scan.kind == "points" and len(scan.points_mm) == len(cloud_scan.points)
    dist = cKDTree(cloud_scan.points).query(scan.points_mm)[0]
    assert dist.max() < 1e-4  # float32 or 6 decimals


def test_text_with_commas_comments_and_a_header(tmp_path, cloud_scan):
    pts = cloud_scan.points[:5000]
    lines = ["# exported by a scanner", "X,Y,Z"] + [f"{x:.5f},{y:.5f},{z:.5f}" for x, y, z in pts]
    path = tmp_path / "cloud.asc"
    path.write_text("\n".join(lines) + "\n")
    got = readers.read_xyz(path, 10_000, 0)
    assert np.allclose(got, pts, atol=1e-5)


def test_a_large_cloud_is_subsampled_while_read_deterministically(tmp_path, cloud_scan):
    for fmt, suffix in (("ply", "ply"), ("xyz", "xyz")):
        path = tmp_path / f"cloud.{suffix}"
        path.write_bytes(scanner.to_bytes(cloud_scan, fmt))
        a = io.load_scan(path, max_points=20_000)
        b = io.load_scan(path, max_points=20_000)
        assert np.array_equal(a.points_mm, b.points_mm)
        assert 18_500 <= len(a.points_mm) <= 20_000
        # a uniform subset: the points spread over the whole part like the full cloud
        assert np.allclose(a.points_mm.mean(axis=0), cloud_scan.points.mean(axis=0), atol=1.5)


def _surface_distance(mesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (m,) mm of points (m, 3) to the mesh's triangles (Open3D ray casting
    scene: exact point-triangle distance)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
    )
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _traced_peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_readers_do_not_copy_the_file(tmp_path):
    """A binary STL is mapped: what is allocated is per-face weights and corner ids (the mesh's
    topology, for the spike-robust weights) and the samples, under twice the file; a text cloud
    is parsed a chunk at a time."""
    mesh = sweep.sweep_mesh(PAPER, WIRE_MM, target_triangles=400_000)
    stl = tmp_path / "big.stl"
    stl.write_bytes(scanner.to_bytes(scanner.ScanResult(mesh, None, None, np.eye(4), 0), "stl"))
    peak = _traced_peak(lambda: io.load_scan(stl, max_points=50_000))
    assert peak < 2.0 * stl.stat().st_size, peak
    rng = np.random.default_rng(1)
    pts = rng.uniform(-50, 50, (1_000_000, 3))
    xyz = tmp_path / "big.xyz"
    xyz.write_text(("%.5f %.5f %.5f\n" * len(pts)) % tuple(pts.ravel()))
    peak = _traced_peak(lambda: io.load_scan(xyz, max_points=50_000))
    assert peak < 0.6 * xyz.stat().st_size, peak


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("cut.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
         b"property float x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 40,
         "truncated"),
        ("empty.ply", b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no vertices"),
        ("words.xyz", b"1 2 3\n4 five 6\n", "corrupt"),
        ("noheader.pcd", b"1 2 3\n", "PCD header"),
        ("bad.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2\nendloop\nendfacet\n",
         "ASCII STL"),
    ],
)  # fmt: skip
def test_bad_files_are_scan_errors(tmp_path, name, content, match):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ScanError, match=match):
        io.load_scan(path)


def test_an_open_file_reads_as_its_path(tmp_path, mesh_scan, cloud_scan):
    """The daemon opens a scan itself (O_NOFOLLOW) and hands over the open file: the samples
    are those of the path, the name and format come from the file's name (or ``name=``)."""
    import os

    for fmt, suffix, result in (("stl", "stl", mesh_scan), ("pcd", "pcd", cloud_scan)):
        path = tmp_path / f"part.{suffix}"
        path.write_bytes(scanner.to_bytes(result, fmt))
        by_path = io.load_scan(path, max_points=20_000)
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as fh:
            by_file = io.load_scan(fh, max_points=20_000)
            fh.seek(0)
            renamed = io.load_scan(fh, max_points=20_000, name=f"r2.{suffix}")
        assert np.array_equal(by_path.points_mm, by_file.points_mm)
        assert np.array_equal(by_path.points_mm, renamed.points_mm)
        assert by_file.kind == by_path.kind and by_file.source == f"part.{suffix}"
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\0" * 80 + np.uint32(1000).tobytes() + b"\0" * 50)
    with open(bad, "rb") as fh, pytest.raises(ScanError, match="^scan_7.stl: truncated"):
        io.load_scan(fh, name="scan_7.stl")


@pytest.mark.parametrize(
    "header, match",
    [
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nDATA ascii\n", "no valid WIDTH line"),
        (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nDATA ascii\n", "no valid POINTS"),
        (b"FIELDS x y z\nWIDTH 3\nHEIGHT 1\nPOINTS 4\nDATA ascii\n", r"3 x 1\) is not its POINTS"),
        (b"FIELDS x y z\nCOUNT 1 1\nWIDTH 3\nPOINTS 3\nDATA ascii\n", "COUNT does not match"),
    ],
)
def test_a_pcd_header_without_its_counts_is_refused(tmp_path, header, match):
    """Open3D reads a PCD header without WIDTH/POINTS with uninitialised counts; here it is a
    clear one-line refusal."""
    path = tmp_path / "cloud.pcd"
    path.write_bytes(b"# .PCD v0.7\nVERSION 0.7\n" + header + b"1 2 3\n4 5 6\n7 8 9\n")
    with pytest.raises(ScanError, match=match):
        io.load_scan(path)


SECRET = b"root:x:0:0:secret"


@pytest.mark.parametrize(
    "name, content",
    [
        ("a.ply", b"ply\nformat ascii 1.0\n" + SECRET + b"\nend_header\n"),
        ("b.ply", b"ply\nformat " + SECRET + b"\nelement vertex 1\nend_header\n"),
        ("c.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty "
         + SECRET + b" x\nproperty float y\nproperty float z\nend_header\n" + b"\0" * 12),
        ("d.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE " + SECRET + b"\nCOUNT 1 1 1\nWIDTH 1\n"
         b"POINTS 1\nDATA binary\n" + b"\0" * 12),
        ("e.pcd", b"FIELDS x y z\nWIDTH " + SECRET + b"\nPOINTS 1\nDATA ascii\n1 2 3\n"),
        ("f.xyz", SECRET + b"\n"),
        ("g.stl", b"solid " + SECRET + b"\nfacet normal 0 0 1\nouter loop\nvertex 1 2\n"),
        ("h.obj", b"v 1 2 " + SECRET + b"\nf 1 2 3\n"),
    ],
)  # fmt: skip
def test_no_reader_message_quotes_the_file(tmp_path, name, content):
    """A reject reason goes to the journal and the log: what it says comes from the name and
    numbers, never from the file's bytes (a link to a secret must not leak it)."""
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ScanError) as info:
        io.load_scan(path)
    message = str(info.value)
    assert "secret" not in message and "root" not in message, message
    assert message.startswith(name) and "\n" not in message


def test_a_pcd_whose_types_miss_a_field_is_refused(tmp_path):
    path = tmp_path / "cloud.pcd"
    path.write_bytes(
        b"FIELDS x y z\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA binary\n" + b"\0" * 12
    )
    with pytest.raises(ScanError, match="TYPE and SIZE do not match"):
        io.load_scan(path)


@pytest.mark.parametrize("n, max_points, seed", [(1_000_000, 100_000, 0), (100_001, 100_000, 5)])
def test_the_subset_of_rows_is_the_distinct_draws(n, max_points, seed):
    """A cloud's subset (textrows.pick: sorted, the repeats dropped) is what np.unique of the same
    draws and the same choice among them give: sorted, distinct, max_points of them or fewer."""
    from geometry.textrows import pick

    rng = np.random.default_rng(seed)
    draws = np.unique(rng.integers(0, n, int(max_points * (1.0 + 1.2 * max_points / n)) + 16))
    if len(draws) > max_points:
        draws = draws[np.sort(rng.choice(len(draws), max_points, replace=False))]
    got = pick(n, max_points, seed)
    assert np.array_equal(got, draws) and np.all(np.diff(got) > 0) and len(got) <= max_points

"""The scanner simulation: a swept mesh -> a 3-D scan as a scanner delivers it, and its files.

A scan is made deterministic for a seed: resizing (re-sweep, bisection or decimation), fragments
beside the wire, holes, partial end faces, noise and a random pose (:func:`scan`). The result is
written as STL (binary or ASCII), PLY, OBJ (meshes) or PLY, PCD, XYZ (point clouds) bytes
(:func:`to_bytes`) or files (:func:`write_scan`, atomic).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from geometry import views as views_mod
from geometry.frames import unit
from geometry.resizing import bisect_to, face_label, resize


@dataclass
class ScanResult:
    """A simulated scan.

    mesh: trimesh.Trimesh (scan coordinates, mm) or None for a point cloud.
    points: (n, 3) float mm or None; normals: (n, 3) unit outward normals of the points (exact
    surface normals, before noise) or None.
    pose: (4, 4) rigid transform applied, scan = pose @ [design coords, 1].
    seed: the seed. info: what was done (hole centres in design coordinates, removed area, ...).
    """

    mesh: Any
    points: np.ndarray | None
    normals: np.ndarray | None
    pose: np.ndarray
    seed: int
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def is_point_cloud(self) -> bool:
        return self.mesh is None


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation (3, 3) from a normalized Gaussian quaternion."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _surface_samples(tris: np.ndarray, n: int, rng: np.random.Generator):
    """n area-weighted uniform samples on triangles (m, 3, 3) -> points (n, 3), face ids (n,)."""
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    cdf = np.cumsum(area)
    fid = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(tris) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    wa, wb, wc = 1 - s, s * (1 - r2), s * r2
    t = tris[fid]
    pts = wa[:, None] * t[:, 0] + wb[:, None] * t[:, 1] + wc[:, None] * t[:, 2]
    return pts, fid


def _fragments(
    vertices: np.ndarray,
    tris: np.ndarray,
    normals: np.ndarray,
    count: int,
    rng: np.random.Generator,
):
    """Small closed blobs (icospheres, squashed and turned) 0.5..3 mm off the wire's surface.

    Returns (vertices (k, 3), faces (j, 3)) to append; a blob is re-drawn if it would come
    closer than 0.3 mm to any wire vertex.
    """
    import trimesh
    from scipy.spatial import cKDTree

    tree = cKDTree(vertices)
    base = trimesh.creation.icosphere(subdivisions=2)
    out_v, out_f, n0 = [], [], 0
    for _ in range(count):
        for _attempt in range(50):
            radius = rng.uniform(0.3, 0.9)
            scale = rng.uniform(0.5, 1.5, size=3)
            ext = radius * scale.max()
            p, fid = _surface_samples(tris, 1, rng)
            center = p[0] + normals[fid[0]] * (ext + rng.uniform(0.5, 3.0))
            blob = (base.vertices * scale * radius) @ _random_rotation(rng).T + center
            if tree.query(blob)[0].min() > 0.3:
                break
        out_v.append(blob)
        out_f.append(base.faces + n0)
        n0 += len(blob)
    if not out_v:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.concatenate(out_v), np.concatenate(out_f)


@dataclass
class _Surface:
    """The mesh being scanned: vertices (v, 3) mm and their normals, faces (f, 3) int and their
    normals, face labels (f,) int8 (0 side, 1 start cap, 2 end cap, 3 fragment), and the share
    of the noise each vertex carries (v,) or None for all of it (a decimated mesh's vertex stands
    for many measured points: :func:`decimated_noise_scale`)."""

    v: np.ndarray
    vn: np.ndarray
    f: np.ndarray
    fn: np.ndarray
    labels: np.ndarray
    noise_scale: np.ndarray | None = None


def _add_fragments(s: _Surface, count: int, rng: np.random.Generator) -> int:
    """Append ``count`` fragments (label 3) beside the side surface, in place; their face count."""
    import trimesh

    side = s.labels == 0
    fv, ff = _fragments(s.v, s.v[s.f[side]], s.fn[side], count, rng)
    blob = trimesh.Trimesh(fv, ff, process=False)
    n_v = len(s.v)
    s.v = np.concatenate([s.v, fv])
    s.vn = np.concatenate([s.vn, blob.vertex_normals])
    s.f = np.concatenate([s.f, ff + n_v])
    s.fn = np.concatenate([s.fn, blob.face_normals])
    s.labels = np.concatenate([s.labels, np.full(len(ff), 3, np.int8)])
    if s.noise_scale is not None:
        s.noise_scale = np.concatenate([s.noise_scale, np.ones(len(fv))])
    return len(ff)


def _punch_holes(
    s: _Surface,
    centroids: np.ndarray,
    keep: np.ndarray,
    count: int,
    radius_mm: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Clear ``keep`` (f,) for the faces of ``count`` holes on the side surface, in place: faces
    within radius_mm of a centre facing its side. Returns the centres (count, 3) mm."""
    side = np.flatnonzero(s.labels == 0)
    c, fid = _surface_samples(s.v[s.f[side]], count, rng)
    cn = s.fn[side][fid]
    for ci, ni in zip(c, cn):
        near = np.einsum("ij,ij->i", centroids - ci, centroids - ci) <= radius_mm**2
        keep &= ~(near & (s.fn @ ni > 0.0))
    return c


def _cut_end_faces(
    s: _Surface, centroids: np.ndarray, keep: np.ndarray, rng: np.random.Generator
) -> None:
    """Clear ``keep`` for the part of each end cap beyond a random line (20..80 %), in place."""
    for lab in (1, 2):
        cap = np.flatnonzero(s.labels == lab)
        if len(cap) == 0:
            continue
        nrm = s.fn[cap].mean(axis=0)
        direction = unit(np.cross(nrm, rng.normal(size=3)))
        proj = centroids[cap] @ direction
        cut = np.quantile(proj, 1.0 - rng.uniform(0.2, 0.8))
        keep[cap[proj > cut]] = False


def _pose(random_pose: bool, rng: np.random.Generator) -> np.ndarray:
    """(4, 4) rigid transform: a uniform random rotation and a shift in [-150, 150]^3 mm."""
    pose = np.eye(4)
    if random_pose:
        pose[:3, :3] = _random_rotation(rng)
        pose[:3, 3] = rng.uniform(-150.0, 150.0, size=3)
    return pose


def scan(
    mesh,
    *,
    seed: int,
    sigma_mm: float = 0.01,
    holes: int = 6,
    hole_radius_mm: float = 1.5,
    random_pose: bool = True,
    point_cloud: bool = False,
    n_points: int = 200_000,
    fragments: int = 0,
    partial_end_faces: bool = True,
    target_triangles: int | None = None,
    views: int = 0,
    spikes: int = 0,
    seam_mm: float = 0.0,
    table: bool = True,
) -> ScanResult:
    """Simulate a 3-D scan of a (swept) mesh; deterministic for a seed.

    Steps, in this order, all from one ``numpy.random.default_rng(seed)``:
    1. ``target_triangles``: our own sweep is re-swept at that density (exact surface); another
       mesh is refined by conforming longest-edge bisection or decimated (Open3D quadric).
    2. ``fragments`` small closed blobs 0.5..3 mm beside the wire (an analysis must drop them).
    3. Holes: ``holes`` centres drawn area-weighted on the wire's side surface; faces whose
       centroid is within ``hole_radius_mm`` of a centre and whose normal faces the same side
       (n . n_centre > 0) are removed: a missed patch, never a whole section.
    4. Partial end faces: each end cap (face labels of :func:`geometry.sweep.sweep_mesh`) loses
       the part beyond a random line (20..80 % of its faces removed).
    5. ``views`` > 0: the part lies on a table and is seen from that many positions above it
       (:mod:`geometry.views`, ray casting): what no view sees is not in the scan (table=False:
       every other view from below, a part held in a fixture); 0: seen from all around.
    6. Noise: meshes get N(0, sigma_mm) along the vertex normals (of the closed mesh; a
       decimated mesh's vertex sigma_mm / sqrt(the dense vertices it stands for)); point
       clouds get ``n_points`` area-weighted surface samples (those no view sees dropped) moved
       N(0, sigma_mm) along their face normal. ``spikes`` samples are thrown 0.3..2 mm along
       their normal; with ``seam_mm`` every view but the first carries a registration error of
       about that size (:func:`geometry.views.registration_errors`).
    7. Pose: a uniform random rotation and a translation in [-150, 150]^3 mm
       (``random_pose=False``: identity).
    Returns :class:`ScanResult`; ``info`` holds ``hole_centers_mm`` (k, 3) in design coordinates,
    ``removed_area_mm2``, ``fragment_faces``/``fragment_points``, ``triangles``, ``views_mm``
    (the view positions in the table frame) and ``seen_fraction`` (of the surface area).
    """
    rng = np.random.default_rng(seed)
    s, info = _surface(mesh, target_triangles, fragments, rng)
    keep = np.ones(len(s.f), bool)
    centroids = s.v[s.f].mean(axis=1)
    if holes:
        info["hole_centers_mm"] = _punch_holes(s, centroids, keep, int(holes), hole_radius_mm, rng)
    if partial_end_faces:
        _cut_end_faces(s, centroids, keep, rng)
    area = 0.5 * np.linalg.norm(
        np.cross(s.v[s.f[:, 1]] - s.v[s.f[:, 0]], s.v[s.f[:, 2]] - s.v[s.f[:, 0]]), axis=1
    )
    info["removed_area_mm2"] = float(area[~keep].sum())
    sight = _Sight.none(len(s.f))
    if views:
        sight = _look(s, centroids, views, table, rng)
        keep &= sight.face_view >= 0
        info["views_mm"], info["seen_fraction"] = (
            sight.views_mm,
            float(area[keep].sum() / area.sum()),
        )
    pose = _pose(random_pose, rng)
    artifacts = _Artifacts(sigma_mm, spikes, seam_mm, sight)
    if point_cloud:
        pts, nrm, info["fragment_points"] = _cloud(s, keep, int(n_points), artifacts, rng)
        return ScanResult(
            None, pts @ pose[:3, :3].T + pose[:3, 3], nrm @ pose[:3, :3].T, pose, seed, info
        )
    import trimesh

    v, f, labels = _noisy_mesh(s, keep, artifacts, rng)
    out = trimesh.Trimesh(v @ pose[:3, :3].T + pose[:3, 3], f, process=False, validate=False)
    out.metadata["scan_face_label"] = labels
    info["triangles"] = len(f)
    return ScanResult(mesh=out, points=None, normals=None, pose=pose, seed=seed, info=info)


def _surface(mesh, target_triangles: int | None, fragments: int, rng: np.random.Generator):
    """Steps 1-2: the mesh to scan (resized, fragments beside it) as a :class:`_Surface`, and
    the scan's info so far."""
    noise_scale = None
    if target_triangles:
        mesh, labels, noise_scale = resize(mesh, int(target_triangles))
    else:
        labels = face_label(mesh)
    s = _Surface(
        v=np.asarray(mesh.vertices, float),
        vn=np.asarray(mesh.vertex_normals, float),
        f=np.asarray(mesh.faces, np.int64),
        fn=np.asarray(mesh.face_normals, float),
        labels=labels,
        noise_scale=noise_scale,
    )
    info: dict[str, Any] = {}
    if fragments:
        info["fragment_faces"] = _add_fragments(s, int(fragments), rng)
    return s, info


@dataclass
class _Sight:
    """What the views see: face_view (f,) int the view that sees a face best (-1: none, or
    every face 0 without views), the views (n, 3) mm and the table rotation (3, 3) of the
    table frame they are given in (points @ rot.T)."""

    face_view: np.ndarray
    views_mm: np.ndarray
    rot: np.ndarray

    @classmethod
    def none(cls, n_faces: int) -> _Sight:
        return cls(np.zeros(n_faces, int), np.zeros((0, 3)), np.eye(3))


def _look(
    s: _Surface, centroids: np.ndarray, n_views: int, table: bool, rng: np.random.Generator
) -> _Sight:
    """Step 5: the part on a table, the views above it, which view sees each face best."""
    rot = views_mod.table_rotation(s.v, rng)
    tv = s.v @ rot.T
    views = views_mod.view_positions(tv, n_views, rng, table)
    fn = s.fn @ rot.T
    seen = views_mod.visible(tv, s.f, centroids @ rot.T, fn, views)
    facing = np.stack([np.sum(fn * unit(v - centroids @ rot.T), 1) for v in views])
    face_view = np.where(seen.any(axis=0), np.argmax(np.where(seen, facing, -2.0), axis=0), -1)
    return _Sight(face_view, views, rot)


@dataclass
class _Artifacts:
    """Step 6's settings: noise sigma_mm, spike count, seam size (mm), and the views' sight."""

    sigma_mm: float
    spikes: int
    seam_mm: float
    sight: _Sight


def _finish_samples(
    pts: np.ndarray,
    nrm: np.ndarray,
    view_of: np.ndarray,
    a: _Artifacts,
    rng: np.random.Generator,
    noise_scale: np.ndarray | None = None,
) -> np.ndarray:
    """Noise along the normals (times noise_scale (k,) if given), spikes, and each view's
    registration error on samples (k, 3)."""
    noise = rng.normal(0.0, a.sigma_mm, size=len(pts))
    if noise_scale is not None:
        noise = noise * noise_scale
    pts = pts + noise[:, None] * nrm
    if a.spikes:
        idx, length = views_mod.spike_offsets(len(pts), a.spikes, rng)
        pts[idx] += length[:, None] * nrm[idx]
    n_views = len(a.sight.views_mm)
    if a.seam_mm and n_views > 1:
        errors = views_mod.registration_errors(n_views, pts.mean(axis=0), a.seam_mm, rng)
        pts = views_mod.apply_registration(pts, view_of, errors)
    return pts


def _cloud(
    s: _Surface, keep: np.ndarray, n_points: int, a: _Artifacts, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, int]:
    """n_points area-weighted samples of the kept faces (those no view sees dropped), with the
    artifacts of step 6: (points (n, 3) mm, normals (n, 3), how many lie on fragments)."""
    pts, fid = _surface_samples(s.v[s.f[keep]], n_points, rng)
    nrm = s.fn[keep][fid]
    view_of = a.sight.face_view[keep][fid]
    if len(a.sight.views_mm):
        rot = a.sight.rot
        seen = views_mod.visible(s.v @ rot.T, s.f, pts @ rot.T, nrm @ rot.T, a.sight.views_mm)
        ok = seen.any(axis=0)
        # a sample seen by several views comes from one of them, at random
        pick = np.argmax(seen * rng.random(seen.shape), axis=0)
        pts, nrm, fid, view_of = pts[ok], nrm[ok], fid[ok], pick[ok]
    pts = _finish_samples(pts, nrm, view_of, a, rng)
    return pts, nrm, int(np.sum(s.labels[keep][fid] == 3))


def _noisy_mesh(
    s: _Surface, keep: np.ndarray, a: _Artifacts, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kept faces with the artifacts of step 6 on their vertices (a vertex carries the view
    of a face it belongs to, a decimated mesh's vertex its share of the noise), unused vertices
    dropped: (vertices (v, 3) mm, faces (f, 3) int,
    face labels (f,))."""
    f = s.f[keep]
    used = np.zeros(len(s.v), bool)
    used[f.ravel()] = True
    view_of = np.zeros(len(s.v), int)
    view_of[f.ravel()] = np.repeat(a.sight.face_view[keep], 3)
    scale = None if s.noise_scale is None else s.noise_scale[used]
    v = _finish_samples(s.v[used], s.vn[used], view_of[used], a, rng, scale)
    remap = np.cumsum(used) - 1
    return v, remap[f], s.labels[keep]


# ------------------------------------------------------------------------------------------ files
# the writers live in geometry.scanfiles; here for the callers of scanner.write_scan & co.
from geometry.scanfiles import MESH_FORMATS, POINT_FORMATS, to_bytes, write_scan  # noqa: E402

__all__ = [
    "MESH_FORMATS",
    "POINT_FORMATS",
    "ScanResult",
    "bisect_to",
    "scan",
    "to_bytes",
    "write_scan",
]

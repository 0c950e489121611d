"""The part in 3-D for the recording: mesh, centerline, bends coloured by tolerance, the nominal.

Pure functions for the geometry (decimation, element spans, a rigid best fit of the design's
nominal centerline onto the measured one) and :func:`log_part`, which logs one scan's part under
``/part`` (:mod:`hairpin_watch.review_layout`): the centerline thin and grey, each bend a strip
coloured green / amber / red against its tolerance with a label "BOP k measured / reference
(deviation)", the straights blue, the nominal centerline white after the best fit, and the
(decimated, translucent) mesh only when the caller passes one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hairpin_watch.review_layout import bop_text, tolerance_colour

LEG_RGB = (70, 120, 220)
NOMINAL_RGB = (255, 255, 255)
MESH_RGBA = (190, 190, 200, 70)  # translucent: the strips inside stay visible
FIT_POINTS = 200
CENTERLINE_POINTS = 240  # a logged centerline: about 3 KiB
MEASURED = "/part/measured"  # the measured part, under its best-fit transform
REJECTED = "/part/rejected"  # a rejected scan's mesh, as scanned
REJECTED_RGBA = (230, 60, 60, 110)


def decimate_mesh(
    vertices_mm: np.ndarray, faces: np.ndarray, cell_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: vertices (v, 3) mm snapped into cubes of ``cell_mm``, merged
    to their cluster mean; faces (f, 3) re-indexed, collapsed and duplicate faces dropped.
    Vectorized, linear time (Open3D's quadric decimation costs ~1 s for 125k triangles)."""
    vertices_mm = np.asarray(vertices_mm, float)
    faces = np.asarray(faces, dtype=np.int64)
    if cell_mm <= 0 or len(faces) == 0:
        return vertices_mm, faces
    cells = np.floor(vertices_mm / cell_mm).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]  # 1-D: fast unique
    _, cluster, counts = np.unique(keys, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    centres = np.zeros((len(counts), 3))
    for axis in range(3):
        centres[:, axis] = np.bincount(cluster, weights=vertices_mm[:, axis], minlength=len(counts))
    centres /= counts[:, None]
    f = cluster[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    if len(f):  # drop faces that collapsed onto the same three clusters (either orientation)
        s3 = np.sort(f, axis=1)
        m = np.int64(len(counts))
        _, first = np.unique((s3[:, 0] * m + s3[:, 1]) * m + s3[:, 2], return_index=True)
        f = f[np.sort(first)]
    return centres.astype(np.float32), f.astype(np.uint32)


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and faces of a mesh scan file (:func:`geometry.io.read_triangles`); None for a
    point cloud or an unreadable file."""
    from geometry.errors import ScanError
    from geometry.io import read_triangles

    try:
        return read_triangles(path)
    except ScanError:
        return None


def element_spans(
    elements: Sequence[Mapping[str, Any]], n_points: int, total_mm: float | None = None
) -> np.ndarray:
    """(len(elements) + 1,) point indices where each element starts along a centerline of
    n_points points, from the elements' lengths (bend arcs: centerline radius x angle), scaled to
    the centerline (the analysis may cut the ends a little). A length the scan did not measure
    (None: a bend seen too little for its radius, the straights beside it) gets an equal share of
    what the measured ones leave of ``total_mm``, the centerline's length (none without it)."""
    lengths: list[float | None] = []
    for e in elements:
        if e.get("kind") == "B":
            r = e.get("centerline_radius_mm", e.get("radius_mm"))
            angle = e.get("angle_deg")
            lengths.append(None if r is None or angle is None else r * np.radians(angle))
        else:
            lengths.append(e.get("length_mm"))
    known = sum(v for v in lengths if v is not None)
    n_unknown = sum(v is None for v in lengths)
    share = max(float(total_mm) - known, 0.0) / n_unknown if n_unknown and total_mm else 0.0
    cum = np.concatenate([[0.0], np.cumsum([share if v is None else v for v in lengths])])
    if cum[-1] <= 0:
        return np.linspace(0, n_points - 1, len(elements) + 1).astype(int)
    return np.round(cum / cum[-1] * (n_points - 1)).astype(int)


def resample(points_mm: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) points at equal arc-length steps along a polyline (m, 3) mm."""
    p = np.asarray(points_mm, float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    s = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(s, arc, p[:, i]) for i in range(3)], axis=1)


def best_fit(
    nominal_mm: np.ndarray, measured_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """The rigid motion that puts the nominal centerline (m, 3) mm best onto the measured one
    (k, 3) mm: points paired at equal arc-length fractions (both directions tried), the Kabsch
    method. Returns the rotation (3, 3) and translation (3,) mm with measured ~ nominal @ rot.T
    + shift, and the fit's RMS distance, mm."""
    a = resample(nominal_mm, FIT_POINTS)
    best: tuple[np.ndarray, np.ndarray, float] | None = None
    for b in (resample(measured_mm, FIT_POINTS), resample(measured_mm[::-1], FIT_POINTS)):
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        moved = (a - ca) @ rot.T + cb
        rms = float(np.sqrt(((moved - b) ** 2).sum(axis=1).mean()))
        if best is None or rms < best[2]:
            best = (rot, cb - ca @ rot.T, rms)
    assert best is not None
    return best


def log_rejected(
    rec: Any, mesh: tuple[np.ndarray, np.ndarray], label: str, hide: Sequence[str]
) -> None:
    """A rejected scan's mesh in red under ``/part/rejected`` (in its own pose: no fit), the
    last part's entities ``hide`` (what :func:`log_part` returned) cleared."""
    import rerun as rr

    rec.log(
        f"{REJECTED}/mesh",
        rr.Mesh3D(vertex_positions=mesh[0], triangle_indices=mesh[1], albedo_factor=REJECTED_RGBA),
    )
    centre = np.asarray(mesh[0], float).mean(axis=0)
    rec.log(f"{REJECTED}/label", rr.Points3D([centre], radii=0.5, labels=[label]))
    for path in hide:
        rec.log(path, rr.Clear(recursive=False))


def log_mesh(rec: Any, mesh: tuple[np.ndarray, np.ndarray]) -> None:
    """The part's (decimated) mesh, translucent, at the stream's current time."""
    import rerun as rr

    rec.log(
        f"{MEASURED}/mesh",
        rr.Mesh3D(vertex_positions=mesh[0], triangle_indices=mesh[1], albedo_factor=MESH_RGBA),
    )


def eye_of(nominal_mm: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """A camera (position, look target) mm that shows the whole nominal part from above and a
    little in front (the measured parts are shown in the design's pose)."""
    if nominal_mm is None or len(nominal_mm) < 2:
        return None
    lo, hi = np.min(nominal_mm, axis=0), np.max(nominal_mm, axis=0)
    centre, size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    return centre + np.array([0.0, -0.45 * size, 1.1 * size]), centre


def log_nominal(rec: Any, nominal_mm: np.ndarray | None) -> None:
    """The design's centerline in white, once per segment (static: it never changes)."""
    import rerun as rr

    if nominal_mm is not None and len(nominal_mm) >= 2:
        rec.log(
            "/part/nominal",
            rr.LineStrips3D([nominal_mm], colors=[NOMINAL_RGB], radii=0.2),
            static=True,
        )


def nominal_centerline(elements: Sequence[Mapping[str, Any]], wire: Mapping[str, Any]) -> Any:
    """A design's ideal centerline (m, 3) mm (:func:`geometry.sweep.centerline`, 1 mm steps)
    for the overlay; None when the design cannot be swept."""
    from geometry.sweep import centerline
    from geometry.wire import scanned_wire

    try:
        return centerline(elements, scanned_wire(wire), step_mm=1.0).points_mm
    except (ValueError, KeyError):
        return None


def bend_label(k: int, measured_deg: float, reference_deg: float) -> str:
    """``BOP 2: 59.93 / 60.00 deg (-0.07)``: measured / reference (deviation)."""
    return (
        f"{bop_text(k)}: {measured_deg:.2f} / {reference_deg:.2f} deg "
        f"({measured_deg - reference_deg:+.2f})"
    )


def log_part(
    rec: Any,
    *,
    centerline_mm: np.ndarray,
    elements: Sequence[Mapping[str, Any]],
    reversed_scan: bool,
    reference_deg: np.ndarray,
    tolerance_deg: np.ndarray,
    nominal_mm: np.ndarray | None,
    mesh: tuple[np.ndarray, np.ndarray] | None,
) -> list[str]:
    """One part: the measured part under ``/part/measured``, moved by its best fit onto the
    design's nominal centerline ``/part/nominal`` (so every part shows in the design's pose);
    ``elements`` in the design's order (as matched); ``reversed_scan``: the centerline runs from
    the design's last element to its first. The mesh (vertices, faces) is logged when given,
    else cleared (no older part's mesh shows). Returns the entity paths it logged."""
    import rerun as rr

    c = np.asarray(centerline_mm, float)
    if reversed_scan:
        c = c[::-1]
    if len(c) > CENTERLINE_POINTS:  # the analysis' spacing is finer than a view needs
        c = resample(c, CENTERLINE_POINTS)
    if mesh is not None:
        log_mesh(rec, mesh)
    else:
        rec.log(f"{MEASURED}/mesh", rr.Clear(recursive=False))
    for path in (f"{REJECTED}/mesh", f"{REJECTED}/label"):  # a reject before this part
        rec.log(path, rr.Clear(recursive=False))
    logged = [f"{MEASURED}/mesh", f"{MEASURED}/centerline", "/part/fit"]
    if len(c) < 2:
        return logged
    if nominal_mm is not None and len(nominal_mm) >= 2:
        rot, shift, rms = best_fit(nominal_mm, c)
        rec.log(MEASURED, rr.Transform3D(translation=-(rot.T @ shift), mat3x3=rot.T))
        rec.log(  # at the nominal's start, clear of the bends' labels
            "/part/fit",
            rr.Points3D(
                [nominal_mm[0]],
                radii=0.3,
                colors=[NOMINAL_RGB],
                labels=[f"nominal; best fit {rms:.2f} mm rms"],
            ),
        )
    rec.log(f"{MEASURED}/centerline", rr.LineStrips3D([c], colors=[(90, 90, 90)], radii=0.15))
    spans = element_spans(elements, len(c), float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()))
    k = 0
    for i, e in enumerate(elements):  # every element every scan (or a flat clear): no stale strip
        seg = c[spans[i] : spans[i + 1] + 1]
        if e.get("kind") == "B":
            path = f"{MEASURED}/bends/BOP{k + 1}"
            measured = float(e.get("angle_deg", np.nan))
            error = measured - float(reference_deg[k])
            strip = rr.LineStrips3D(
                [seg],
                colors=[tolerance_colour(error, float(tolerance_deg[k]))],
                radii=0.7,
                labels=[bend_label(k, measured, float(reference_deg[k]))],
            )
            k += 1
        else:
            path = f"{MEASURED}/straights/{i:02d}_{e.get('kind')}"
            strip = rr.LineStrips3D([seg], colors=[LEG_RGB], radii=0.45)
        rec.log(path, strip if len(seg) >= 2 else rr.Clear(recursive=False))
        logged.append(path)
    return logged

"""The seam to the geometry model: one scan file -> measured elements (+ what to record).

Kept thin on purpose: the daemon only needs ``measure_file``. A bad file is a
:class:`~hairpin_watch.rejects.BadScan` with its kind; any other exception is a defect and
propagates (the daemon rejects the scan as ``internal-error`` with the traceback in its log).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from geometry.elements import Element
from hairpin_watch.config import SCAN_SUFFIXES
from hairpin_watch.rejects import BadScan, RejectKind


@dataclass
class Measurement:
    analysis: dict[str, Any]  # Analysis.to_dict(): the `analyze --json` shape
    elements: list[Element]  # measured design elements
    centerline_mm: np.ndarray  # (m, 3) mm
    curvature_per_mm: np.ndarray | None  # (m,) 1/mm, if the analysis gives it
    vertices_mm: np.ndarray | None  # (v, 3) mm, the scan mesh (or points) for the recording
    faces: np.ndarray | None  # (f, 3) int or None for a point cloud
    seconds: float

    @property
    def unmeasured(self) -> list[str]:
        """Why quantities of the part are not measured (the geometry model's coverage contract:
        a bend seen too little for its radius and section, its straights' lengths), each reason
        once; empty when everything is."""
        elements = cast(list[dict[str, Any]], self.elements)
        gaps = (u["reason"] for e in elements for u in e.get("unmeasured", ()))
        return list(dict.fromkeys(gaps))


def _geometry_of(analysis_obj: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Vertices/faces from the Analysis object if it carries them (no second file read)."""
    mesh = getattr(analysis_obj, "mesh", None)
    if mesh is not None and hasattr(mesh, "vertices"):
        faces = getattr(mesh, "faces", None)
        return np.asarray(mesh.vertices, float), None if faces is None else np.asarray(faces)
    points = getattr(analysis_obj, "points", None)
    if points is not None:
        return np.asarray(points, float), None
    return None, None


def check_file(path: Path) -> None:
    """Cheap checks before the geometry model: format by suffix, not empty."""
    if path.suffix.lower() not in SCAN_SUFFIXES:
        raise BadScan(
            RejectKind.WRONG_FORMAT,
            f"wrong format: {path.suffix or 'no suffix'} is not a scan format "
            f"({', '.join(s[1:] for s in SCAN_SUFFIXES)})",
        )
    if path.stat().st_size == 0:
        raise BadScan(RejectKind.EMPTY, "empty file")


def measure_file(path: str | Path, wire: Mapping[str, float] | None = None) -> Measurement:
    """Analyze one scan file with the geometry model; wire: the design's nominal conductor
    (+ coating_mm), which a scan from one side needs for the dimension it never shows whole.

    Raises BadScan (kind and one-line reason) for a bad file: a wrong suffix, an empty file, a file
    the geometry model calls no usable scan (ScanError), or one that cannot be read (OSError).
    Anything else is a defect and propagates unchanged."""
    import time

    from geometry.analyze import analyze_file
    from geometry.errors import ScanError

    path = Path(path)
    check_file(path)
    t0 = time.perf_counter()
    try:
        analysis = analyze_file(path, wire=wire)
    except ScanError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else "unusable scan"
        # the geometry model names the file first; the reject names it already
        reason = reason.removeprefix(f"{path.name}: ") or "unusable scan"
        raise BadScan(RejectKind.UNREADABLE, reason) from None
    except OSError as exc:  # the file cannot be read (permissions, I/O error, gone meanwhile)
        raise BadScan(
            RejectKind.UNREADABLE, f"unreadable scan ({exc.strerror or type(exc).__name__})"
        ) from None
    d = analysis.to_dict()
    vertices, faces = _geometry_of(analysis)
    curvature = d.get("curvature_per_mm")
    return Measurement(
        analysis=d,
        elements=list(d["elements"]),
        centerline_mm=np.asarray(d.get("centerline_mm") or np.zeros((0, 3)), float),
        curvature_per_mm=None if curvature is None else np.asarray(curvature, float),
        vertices_mm=vertices,
        faces=faces,
        seconds=time.perf_counter() - t0,
    )

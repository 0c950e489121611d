"""The geometry model's pipeline: scan -> centerline -> segments -> design elements.

``analyze_file(path)``, ``analyze_mesh(mesh)`` and ``analyze_points(points)`` return an
:class:`Analysis`; ``Analysis.to_dict()`` is exactly the ``hairpin-watch analyze --json`` shape:
``{"file", "seconds", "wire": {...}, "centerline_mm": [[x, y, z], ...], "elements": [...]}`` plus
``curvature_per_mm`` (one per centerline point, and its signed components along the section's
height and width axes ``curvature_h_per_mm``, ``curvature_w_per_mm``), ``stage_seconds``,
``n_points``, ``section_rms_mm`` and, per bend, ``bend_angle_integral_deg`` (the curvature
integral, a consistency check), ``angle_se_deg`` (the angle's standard error from its two
straights' lines), ``arc_length_mm`` and ``radius_se_mm`` (standard error of the
fillet fit: a shallow bend's radius is poorly determined by any scan) and the section as bent
(:mod:`geometry.bent_section`: ``inner_width_mm``, ``outer_width_mm``, ``section_height_mm``,
``keystone_ratio``, ``inner_width_ratio``, ``outer_width_ratio``, ``section_height_ratio``,
``section_coverage``), and for the part ``section_coverage`` (median share of a section's
contour seen) and ``wire_from_nominal`` (the dimensions of the wire the scan never showed whole,
taken from the nominal wire given as ``wire=``).

Coverage contract, per measured quantity: a cut is a section when at least MIN_SECTION_COVERAGE
(30 %) of its contour is seen and, across each of its axes, a face or a face along it with both
its edge arcs. A bend's angle needs its straights: each straight's line fitted on
MIN_LINE_SECTIONS (3) measured sections, else the scan is rejected with the figure ("straight 3:
2 of its sections measured, 3 needed for the angles of its bends"); of its own arc it needs
nothing (measured: benchmarks/coverage_contract.py). Its radius and section need
MIN_RADIUS_COVERAGE (30 %) of its section seen (the median over its arc's stations): below it
they are None, and so are the lengths of its two straights (they end at its tangent points),
each named in the element's ``unmeasured`` list
(``{"quantity": key, "reason": "bend 2: 28 % of its section seen, 30 % needed for its radius,
its section and the lengths of its straights"}``); a bend seen enough whose radius no reading
pins (its fillet's standard error infinite, no face read) has its radius and those lengths None
the same way (its section stays). A scan from one side (the face on the table never seen)
needs the nominal wire for the dimension it never shows whole.

Direction: a scan does not say which end is first. The traversal starts at the end of the
longer end leg (ties within 0.5 mm: at the end point with the smaller x, then y, then z;
:mod:`geometry.direction`); ``reverse=True`` gives the other direction (the element list
reversed, same values).

Errors: a file that is no readable scan, or a scan that is no hairpin (a cube, a plate, a round
wire, two wires, metres, too few points, too short), raises ScanError with a one-line reason from
the check that finds it. Any other exception is a defect of the analysis and propagates as itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from geometry import io, readers
from geometry.bent_section import SECTION_KEYS
from geometry.centerline import WireCenterline, centerline_from_points
from geometry.direction import length_mm, oriented_elements
from geometry.elements import Bend, Element, bends
from geometry.errors import ScanError
from geometry.face_radius import MAX_RADIUS_SE_MM
from geometry.features import elements as extract_elements
from geometry.passes import MIN_SECTION_COVERAGE
from geometry.segment import MIN_BEND_DEG, Region, regions
from geometry.source import ScanSource, as_source
from geometry.timing import timed
from geometry.wire import scanned_wire, wire_sizes

MIN_SLENDERNESS = 8.0  # centerline length / section width of a wire
MAX_SECTION_RMS_MM = 0.08
MIN_COVERAGE = 0.85  # of the surface samples within the wire's tube (spikes, fragments aside)


@dataclass
class Analysis:
    """Result of one analysis (see module doc). Arrays in mm, scan coordinates."""

    file: str
    seconds: float
    wire: dict[str, float]
    centerline_mm: np.ndarray  # (n, 3)
    curvature_per_mm: np.ndarray  # (n,)
    elements: list[Element]
    stage_seconds: dict[str, float] = field(default_factory=dict)
    points: np.ndarray | None = None  # (m, 3) surface samples used (for the recording)
    section_rms_mm: float = float("nan")
    centerline: WireCenterline | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "seconds": round(float(self.seconds), 4),
            "wire": {k: round(float(v), 4) for k, v in self.wire.items()},
            "centerline_mm": np.round(self.centerline_mm, 4).tolist(),
            "elements": [_clean(e) for e in self.elements],
            "curvature_per_mm": np.round(self.curvature_per_mm, 5).tolist(),
            **self._curvature_components(),
            "stage_seconds": {k: round(v, 4) for k, v in self.stage_seconds.items()},
            "n_points": 0 if self.points is None else int(len(self.points)),
            "section_rms_mm": round(float(self.section_rms_mm), 5),
            **self._coverage(),
        }

    def _coverage(self) -> dict[str, Any]:
        """What the scan showed of the wire: the median share of a section's contour seen, and
        the dimensions of the straights' section it never showed whole (taken from the nominal
        wire)."""
        cl = self.centerline
        if cl is None or cl.stations is None:
            return {}
        return {
            "section_coverage": round(float(np.median(cl.stations.coverage)), 4),
            "wire_from_nominal": list(cl.from_nominal),
        }

    def _curvature_components(self) -> dict[str, list[float]]:
        """Signed curvature (1/mm) along the section's height and width axes, per point."""
        cl = self.centerline
        if cl is None:
            return {}
        return {
            "curvature_h_per_mm": np.round(np.sum(cl.curvature * cl.a_h, 1), 5).tolist(),
            "curvature_w_per_mm": np.round(np.sum(cl.curvature * cl.a_w, 1), 5).tolist(),
        }

    @property
    def bends(self) -> list[Bend]:
        return bends(self.elements)


def _clean(e: Element) -> dict[str, Any]:
    """The element with its floats rounded to 5 decimals (JSON out)."""
    out = {}
    for k, v in e.items():
        out[k] = round(float(v), 5) if isinstance(v, (float, np.floating)) else v
    return out


def _elements_of(
    cl: WireCenterline, points: np.ndarray, seams: bool = True
) -> tuple[list[Element], list[int]]:
    """The design elements along the centerline's direction, the curvature's segmentation
    corrected by what the elements show (:func:`_merged`, up to MERGE_ROUNDS times), and per
    straight (its line, in order) the measured sections its line was fitted on; points (n, 3)
    mm: the surface samples, for the bends' radii off their faces (seams: a mesh's, where views
    meet at boundaries, :mod:`geometry.face_seams`)."""
    regs = regions(cl)
    elems, extras = extract_elements(cl, regs, points, seams)
    for _ in range(MERGE_ROUNDS):
        merged = _merged(regs, elems)
        if merged is None:
            break
        regs = merged
        elems, extras = extract_elements(cl, regs, points, seams)
    return elems, [int(np.sum(cl.valid[ln.i0 : ln.i1 + 1])) for ln in extras["lines"]]


#: how often the segmentation is corrected by the elements it gave
MERGE_ROUNDS = 3
#: a turn below this whose fillet has no positive inner radius is a kink of the centerline, deg
KINK_DEG = 3.0
#: a bend turning less than JOIN_DEG within JOIN_MM of another is that bend's start or end,
#: which the segmentation split off (deg, mm)
JOIN_DEG, JOIN_MM = 10.0, 5.0


def _merged(regs: list[Region], elems: list[Element]) -> list[Region] | None:
    """The regions corrected, or None (nothing to correct):

    - a bend whose straights turn by less than MIN_BEND_DEG between them, or by less than
      KINK_DEG with a fillet of no positive inner radius, is none: a wobble of the centerline
      that the curvature's segmentation took for one (merged into the straights around it);
    - two bends with a straight of negative length between them (their fillets overlap), or
      of less than JOIN_MM where one turns less than JOIN_DEG, are one: a bend whose curvature
      the segmentation split (a one-sided scan's 5.00 x 2.00 part read a 60 deg bend as 5.9
      and 60.0 deg with -0.8 mm between them, a 3-D part's 60 deg bend as 7.1 and 53.1 deg
      with 3.2 mm between them).
    """
    turns = bends(elems)
    bend_at = [i for i, r in enumerate(regs) if r.kind == "B"]
    flat = [
        k
        for k, b in enumerate(turns)
        if (a := min(b["angle_deg"] % 360.0, -b["angle_deg"] % 360.0)) < MIN_BEND_DEG
        or (a < KINK_DEG and (b["radius_mm"] or 0.0) <= 0.0)
    ]
    out = list(regs)
    for k in reversed(flat):
        i = bend_at[k]
        if 0 < i < len(out) - 1:  # S B S -> one S
            out[i - 1 : i + 2] = [Region("S", out[i - 1].i0, out[i + 1].i1)]
    if flat:
        return out
    bend_el = [i for i, e in enumerate(elems) if e["kind"] == "B"]
    for k in range(len(bend_el) - 1):
        between = sum(length_mm(e) for e in elems[bend_el[k] + 1 : bend_el[k + 1]])
        slight = min(abs(turns[k]["angle_deg"]), abs(turns[k + 1]["angle_deg"])) < JOIN_DEG
        if between < 0.0 or (between < JOIN_MM and slight):
            i, j = bend_at[k], bend_at[k + 1]
            out[i : j + 1] = [Region("B", out[i].i0, out[j].i1)]
            return out
    return None


def analyze_points(
    points: np.ndarray,
    *,
    name: str = "points",
    reverse: bool = False,
    wire: Mapping[str, Any] | None = None,
    contract: bool = True,
    dense: np.ndarray | None = None,
    cloud: bool = False,
) -> Analysis:
    """Analyze surface samples (m, 3) mm of one hairpin (a mesh's samples or a point cloud).

    wire: the nominal wire (a design's conductor ``width_mm``, ``height_mm``, ``edge_radius_mm``
    and ``coating_mm``; the scan shows conductor + coating), or None. With it, a dimension the
    scan never shows whole (one side of the part never seen) is taken from it; without it such
    a scan is rejected. Raises ScanError (one line) for anything that is no hairpin, from the
    check that finds it. Any other exception is a defect of the analysis and propagates.
    contract: False reads every bend's figures whatever its coverage (:func:`_covered` skipped:
    for the benchmark that measures the contract). dense: the scan at its full density (n, 3)
    mm for the bends' face fits (:mod:`geometry.dense`; default: the samples). cloud: the samples
    are a point cloud's, whose views interleave (no seam step in the face fits, :mod:`geometry.face_seams`).
    """
    t0 = time.perf_counter()
    stages: dict[str, float] = {}
    with timed(stages, "clean"):
        pts = io.check_points(points, name)
        whole, graph = io.largest_component(pts, name=name)
        pts = io.point_budget(whole)
        if len(pts) < io.MIN_POINTS:
            raise ScanError(f"{name}: too few surface points left after dropping fragments")
    with timed(stages, "centerline"):
        graph = graph if pts is whole else None  # (the graph of the points before the budget)
        cl = centerline_from_points(pts, name=name, nominal=_nominal(wire), graph=graph)
    stages.update({f"centerline.{k}": v for k, v in cl.stage_seconds.items()})
    with timed(stages, "checks"):
        _plausible(cl, name, pts)
    with timed(stages, "elements"):
        faces = pts if dense is None else dense
        cl, elems, line_sections = oriented_elements(
            cl, lambda c: _elements_of(c, faces, not cloud), reverse
        )
        _mirror_free(cl, elems)
        if contract:
            _lines_measured(line_sections, name)
            elems = _covered(elems)
    wire = {"width_mm": cl.width_mm, "height_mm": cl.height_mm, "edge_radius_mm": cl.edge_radius_mm}
    return Analysis(
        file=name,
        seconds=time.perf_counter() - t0,
        wire=wire,
        centerline_mm=cl.points_mm,
        curvature_per_mm=np.linalg.norm(cl.curvature, axis=1),
        elements=elems,
        stage_seconds=stages,
        points=pts,
        section_rms_mm=cl.section_rms_mm,
        centerline=cl,
    )


def _nominal(wire: Mapping[str, Any] | None) -> tuple[float, float, float] | None:
    """The nominal section as scanned (hw, hh, r) mm, width >= height, of a conductor wire."""
    if wire is None:
        return None
    w, h, r = wire_sizes(scanned_wire(wire))
    return (0.5 * max(w, h), 0.5 * min(w, h), r)


#: the share of a bend's section contour (the median over its arc's stations) its radius and
#: section need: below it the stations are the spline's, not the scan's
MIN_RADIUS_COVERAGE = MIN_SECTION_COVERAGE
# (its angle needs none of its arc: its straights give it; on the independent scan generators
# every angle held 0.05 deg, within 0.028 deg, at any share seen down to 0 %: 785 bends, their
# arcs thinned, 313 of them seen less than 30 %; benchmarks/coverage_contract.py)

#: why a bend seen enough has no radius: its fillet's cost is flat in the radius (a 30 deg
#: bend across the narrow side whose arc had no measured centerline sample fitted any centerline
#: radius up to 4.0 mm equally, and read the inner 1.33 mm under the design's 3;
#: benchmarks/geometry_sweep.py, spatial:4.50x2.36 seed 401) and neither of its faces showed
#: enough of its flat to be read
UNPINNED = "its fillet fits a range of radii equally and no face of its arc was read"

#: a bend's figures its arc's sections give: the fillet's, then the section as bent
RADIUS_KEYS = ("radius_mm", "centerline_radius_mm", "radius_se_mm", "arc_length_mm")


#: the measured sections a straight's line needs for the angles of its bends: with fewer it is
#: fitted on the spline's samples between them (a straight seen over one flat but for 2 stations
#: read its bends 0.04 and 0.22 deg off, with 3 to 17 within 0.03 deg; geometry.sweep's mesh)
MIN_LINE_SECTIONS = 3


def _lines_measured(line_sections: list[int], name: str) -> None:
    """The angle's other half of the coverage contract: every straight's line (1-based along
    the part) fitted on MIN_LINE_SECTIONS measured sections or more, else ScanError."""
    for j, n in enumerate(line_sections, start=1):
        if n < MIN_LINE_SECTIONS:
            raise ScanError(
                f"{name}: straight {j}: {n} of its sections measured, {MIN_LINE_SECTIONS} "
                "needed for the angles of its bends"
            )


def _covered(elems: list[Element]) -> list[Element]:
    """The coverage contract of a bend's arc: a bend whose section was seen less than
    MIN_RADIUS_COVERAGE keeps its angle (its straights give it) and its radius and section
    (RADIUS_KEYS, SECTION_KEYS) are None, and so are the lengths of the elements beside it (they
    end at its fillet's tangent points): each named in its element's ``unmeasured`` list with
    the reason and figure. A bend seen enough whose radius no reading pins (radius_se_mm not
    finite: its fillet fits a range of radii equally and no face was read, or above
    MAX_RADIUS_SE_MM: :mod:`geometry.face_radius`) has its radius (RADIUS_KEYS) and the lengths
    beside it None the same way; its section stays; so is a length a torsion's unseen end does
    not pin (:func:`_torsion_ends`). A copy."""
    out = [cast(dict[str, Any], dict(e)) for e in elems]
    k = 0
    for i, e in enumerate(out):
        if e["kind"] != "B":
            continue
        k += 1
        seen = e.get("section_coverage", float("nan"))
        # the figure rounded down: 29.7 % is not "30 % seen, 30 % needed"
        figure = f"bend {k}: {math.floor(100 * seen)} % of its section seen"
        if seen < MIN_RADIUS_COVERAGE:  # (nan: no station in its arc, nothing to judge)
            needed = f"{100 * MIN_RADIUS_COVERAGE:.0f} % needed"
            reason = (
                f"{figure}, {needed} for its radius, its section and the lengths of its straights"
            )
            _unmeasured(e, RADIUS_KEYS + SECTION_KEYS, reason)
        elif e.get("radius_se_mm") is not None and not math.isfinite(e["radius_se_mm"]):
            reason = (
                f"bend {k}: {UNPINNED}: its radius and the lengths of its straights not measured"
            )
            _unmeasured(e, RADIUS_KEYS, reason)
        elif (e.get("radius_se_mm") or 0.0) > MAX_RADIUS_SE_MM:
            reason = (
                f"bend {k}: its radius' standard error is {e['radius_se_mm']:.2f} mm, "
                f"{MAX_RADIUS_SE_MM:.2f} mm at most: its radius and the lengths of its straights "
                "not measured"
            )
            _unmeasured(e, RADIUS_KEYS, reason)
        else:
            continue
        for j in (i - 1, i + 1):
            if 0 <= j < len(out) and out[j]["kind"] != "B":
                _unmeasured(out[j], ("length_mm",), reason)  # it ends at the tangent point
    _torsion_ends(out)
    return cast(list[Element], out)


#: a length at a torsion's end with a standard error above this is not measured (issue 9's
#: bound of the straights), mm
MAX_LENGTH_SE_MM = 0.15


def _torsion_ends(elems: list[dict[str, Any]]) -> None:
    """A length (a torsion's, a straight's) whose standard error is above MAX_LENGTH_SE_MM (a
    gap hid a torsion's end: the slope of the ramp seen places it) is None, named. In place."""
    for e in elems:
        se = e.get("length_se_mm")
        if se is not None and se > MAX_LENGTH_SE_MM and e.get("length_mm") is not None:
            reason = f"a torsion's end unseen: the length's standard error is {se:.2f} mm"
            _unmeasured(e, ("length_mm",), f"{reason}, {MAX_LENGTH_SE_MM:.2f} mm at most")


def _unmeasured(e: dict[str, Any], keys: tuple[str, ...], reason: str) -> None:
    """Set keys of element e to None, each named with the reason in its ``unmeasured`` list,
    which replaces an earlier reason for that key (a width unseen in a bend seen 3 %: the
    coverage is why). In place."""
    e["unmeasured"] = [u for u in e.get("unmeasured", ()) if u["quantity"] not in keys]
    for q in keys:
        e[q] = None
        e["unmeasured"].append({"quantity": q, "reason": reason})


def _mirror_free(cl: WireCenterline, elems: list[Element]) -> None:
    """Fix the sign of the section axes (a rectangle's a_w is only known up to sign): the first
    bend curves toward +a_h (axis h) or +a_w (axis w), as :mod:`geometry.elements` defines. In place."""
    first = next(iter(bends(elems)), None)
    if first is None:
        return
    axis_vec = cl.a_h if first["axis"] == "h" else cl.a_w
    comp = np.sum(cl.curvature * axis_vec, axis=1)
    # the sign where that bend's curvature peaks (the first bend region along the traversal)
    kap = np.linalg.norm(cl.curvature, axis=1)
    peak = np.flatnonzero(kap > 0.5 * kap.max())
    i = peak[0] if len(peak) else int(np.argmax(kap))
    j = i + int(np.argmax(kap[i : i + max(int(3.0 / max(np.median(np.diff(cl.arc_mm)), 1e-3)), 1)]))
    if comp[j] < 0:
        cl.a_w = -cl.a_w
        cl.a_h = -cl.a_h
        cl.theta_rad = cl.theta_rad + np.pi


def _plausible(cl: WireCenterline, name: str, points: np.ndarray) -> None:
    if cl.length_mm < MIN_SLENDERNESS * cl.width_mm:
        raise ScanError(
            f"{name}: the part is {cl.length_mm:.1f} mm long for a "
            f"{cl.width_mm:.2f} mm section; this is no wire"
        )
    if not (cl.section_rms_mm < MAX_SECTION_RMS_MM):
        raise ScanError(
            f"{name}: the cross-sections fit no rounded rectangle "
            f"(rms {cl.section_rms_mm:.3f} mm); this is no rectangular wire"
        )
    if cl.valid.mean() < 0.6:
        seen = float(np.median(cl.stations.coverage)) if cl.stations is not None else 0.0
        raise ScanError(
            f"{name}: only {100 * cl.valid.mean():.0f} % of the sections are usable "
            f"({100 * seen:.0f} % of a section seen in the median, "
            f"{100 * MIN_SECTION_COVERAGE:.0f} % needed)"
        )
    hw, hh, r = 0.5 * cl.width_mm, 0.5 * cl.height_mm, cl.edge_radius_mm
    if hh > 0.95 * hw and r > 0.85 * hh:
        raise ScanError(
            f"{name}: the cross-section is round ({cl.width_mm:.2f} mm); "
            "a hairpin's wire is rectangular"
        )
    # nearly all of the surface must lie on the one wire along the centerline
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(cl.points_mm).query(
        points[::4], k=1, distance_upper_bound=np.hypot(hw, hh) + 1.0, workers=2
    )
    along = float(np.mean(np.isfinite(dist)))
    if along < MIN_COVERAGE:
        raise ScanError(
            f"{name}: only {100 * along:.0f} % of the surface lies along one wire; "
            "this is no hairpin (a plate, a block, several parts?)"
        )


def analyze_mesh(
    mesh: Any,
    *,
    name: str = "mesh",
    reverse: bool = False,
    wire: Mapping[str, Any] | None = None,
) -> Analysis:
    """Analyze a triangle mesh of one hairpin (a trimesh.Trimesh or anything with .vertices
    (v, 3) mm and .faces (f, 3)), sampled by area as a mesh file is; wire as for
    :func:`analyze_points`."""
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        return analyze_points(verts, name=name, reverse=reverse, wire=wire)
    pts, used = io.mesh_samples(readers.Triangles(verts, np.asarray(faces)), name=name)
    return analyze_points(pts, name=name, reverse=reverse, wire=wire, dense=used)


def analyze_file(
    source: ScanSource,
    *,
    reverse: bool = False,
    wire: Mapping[str, Any] | None = None,
    name: str | None = None,
) -> Analysis:
    """Read and analyze a scan file (STL/PLY/OBJ mesh, PLY/PCD/XYZ/ASC cloud), mm: a path or an
    open binary file (name: the scan's name, as for :func:`io.load_scan`); wire as for
    :func:`analyze_points`.

    Raises ScanError for a file that is no readable scan or no hairpin (see :func:`io.load_scan`
    and :func:`analyze_points`).
    """
    t0 = time.perf_counter()
    stages: dict[str, float] = {}
    src = as_source(source, name)
    with timed(stages, "load"):
        scan = io.load_scan(src)
    out = analyze_points(
        scan.points_mm,
        name=src.name,
        reverse=reverse,
        wire=wire,
        dense=scan.dense_mm,
        cloud=scan.kind == "points",
    )
    out.file = scan.source
    out.seconds = time.perf_counter() - t0
    out.stage_seconds = {**stages, **out.stage_seconds}
    return out

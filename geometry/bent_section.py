"""The section of a bend as measured: its keystone, from the stations of the final pass.

In a bend the wire's side across the bending plane widens toward the die and narrows away from
it, and the side in the bending plane thins (the "width" and "height" of the bend, as the
metamodel sees them: for a bend in width direction they are the wire's height and width). The
stations in the middle of the bend's arc (:data:`CORE_SHARE` of it) pool the points on the flats
of their two across faces (regression sums oriented toward the curvature center, see
:class:`geometry.passes.SectionPass`): the half width as a line over the coordinate toward the
center gives the widths at the ends of the straight faces, where the edges' arcs begin (as the
FE keystone relation measures them, models/fe/keystone.py). Where the core's stations see one
of those two faces only (the other on the table), the half width is measured from the bend's
mid-width plane as the mirror image of its seen edge arcs places it (:mod:`geometry.mid_plane`),
not from the stations' centers (the seen face moved in by the nominal's half size); where that
plane is not placed, lies on the widening side (a bend narrows that side on average), or the
faces in the bending plane are too short to lay the stations' frames (MIN_FACE_MM), about the
centers.

Keys (all mm or ratios, as scanned): ``inner_width_mm`` and ``outer_width_mm`` (toward and away
from the die), ``section_height_mm`` (the side in the bending plane), ``keystone_ratio`` (inner /
outer), ``inner_width_ratio``, ``outer_width_ratio``, ``section_height_ratio`` (to the
straights' section) and ``section_coverage`` (the share of the bend's contour seen).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from geometry.centerline import WireCenterline
from geometry.leg_plane import SeenFace, leg_plane, seen_face
from geometry.mid_plane import mid_plane

#: the middle share of a bend's arc whose stations measure its section
CORE_SHARE = 0.6
#: a bend's section as measured (the keys of the module doc but section_coverage) ...
SECTION_KEYS = (
    "inner_width_mm",
    "outer_width_mm",
    "section_height_mm",
    "keystone_ratio",
    "inner_width_ratio",
    "outer_width_ratio",
    "section_height_ratio",
)
#: ... and those that need its inner or its outer width
_NEEDS = {
    "inner": ("inner_width_mm", "keystone_ratio", "inner_width_ratio"),
    "outer": ("outer_width_mm", "keystone_ratio", "outer_width_ratio"),
}
#: the share of its flat's half length toward a side (the die, the outside) to which a bend's
#: one seen face across its bending plane must be seen for that side's width
MIN_REACH_SHARE = 0.5
#: the flat (mm) the faces in the bending plane need for the mirror of their edge arcs: the
#: stations' frames are laid along them, and a frame turned by a few tenths of a degree moves
#: the mirror plane by hundredths of a mm (a flat of 1.0 mm read it 0.02 mm off, on the
#: independent scan generators' bends across the narrow side of the 4.70 x 2.56 wire)
MIN_FACE_MM = 2.0


def bend_stations(
    cl: WireCenterline, arc_in_mm: float, arc_out_mm: float, share: float
) -> np.ndarray:
    """Indices of the final pass's stations in the middle ``share`` of the arc [arc_in_mm,
    arc_out_mm] of a bend (all of them for share = 1)."""
    assert cl.stations is not None
    mid, half = 0.5 * (arc_in_mm + arc_out_mm), 0.5 * share * (arc_out_mm - arc_in_mm)
    return np.flatnonzero(np.abs(cl.stations.arc_mm - mid) <= max(half, 0.3))


def section_figures(
    cl: WireCenterline, arc_in_mm: float, arc_out_mm: float, axis: str, name: str = "bend"
) -> dict[str, Any]:
    """The measured section of the bend (called name in a reason) between the tangent points at
    arc_in_mm and arc_out_mm along cl, bent in direction axis ("h" or "w"): the keys of the
    module doc; a quantity the scan does not measure is None and named in ``unmeasured``
    ({"quantity": key, "reason": ...}); {} where no station lies in its arc."""
    st = cl.stations
    assert st is not None
    coverage = st.coverage[bend_stations(cl, arc_in_mm, arc_out_mm, 1.0)]
    if len(coverage) == 0:  # no station in its arc (a bend the spline bridged): nothing measured
        return {}
    out: dict[str, Any] = {"section_coverage": float(np.median(coverage))}
    middle = bend_stations(cl, arc_in_mm, arc_out_mm, CORE_SHARE)
    core = middle[(st.fitted if len(st.fitted) else st.valid)[middle]]
    row = 0 if axis == "h" else 1
    across, along = (cl.width_mm, cl.height_mm) if axis == "h" else (cl.height_mm, cl.width_mm)
    line = _faces_line(cl, core, row)
    if line is None:
        reason = (
            f"{name}: section not measured: {len(core)} of the {len(middle)} stations in the "
            "middle of its arc usable, too few to place its faces across the bending plane"
        )
        return _not_measured(out, {"": reason}, SECTION_KEYS)
    half_along = float(np.median(st.half_sizes_mm[core, 1 - row]))
    a = half_along - cl.edge_radius_mm  # the ends of the straight faces
    c0, c1 = line
    gaps: dict[str, str] = {}
    if np.median(st.sides_seen[core, row]) < 2:  # one of the faces across the bending plane
        c0, c1, gaps = _one_sided(cl, core, row, line, (across, a), (arc_in_mm, arc_out_mm), name)
    inner, outer = 2.0 * (c0 + c1 * a), 2.0 * (c0 - c1 * a)
    out |= {
        "inner_width_mm": float(inner),
        "outer_width_mm": float(outer),
        "section_height_mm": 2.0 * half_along,
        "keystone_ratio": float(inner / outer),
        "inner_width_ratio": float(inner / across),
        "outer_width_ratio": float(outer / across),
        "section_height_ratio": 2.0 * half_along / along,
    }
    return _not_measured(out, gaps, ())


def _faces_line(cl: WireCenterline, core: np.ndarray, row: int) -> tuple[float, float] | None:
    """The half width across the bending plane as a line over the coordinate toward the
    curvature center, from the core stations' regression sums (row 0: the flanks, 1 the
    flats): (at the mid line, mm; per mm), about the stations' centers; None with fewer than 6
    points or no spread."""
    assert cl.stations is not None
    n, su, suu, sv, suv = cl.stations.flank_sums[core, row].sum(axis=0)
    det = n * suu - su * su
    if n < 6 or det <= 1e-9 * n * n:
        return None
    return float((sv * suu - su * suv) / det), float((n * suv - su * sv) / det)


def _one_sided(
    cl: WireCenterline,
    core: np.ndarray,
    row: int,
    line: tuple[float, float],
    size_mm: tuple[float, float],
    arcs_mm: tuple[float, float],
    name: str,
) -> tuple[float, float, dict[str, str]]:
    """The half width's line (c0 mm, c1 per mm) of a bend whose core stations see one of its
    faces across the bending plane, and the widths ("inner", "outer") it does not measure with
    their reasons: from the legs' plane where it is laid (a width where the seen face reaches
    MIN_REACH_SHARE of its flat on that side), else from the mirror of the edge arcs, else
    none (line: the stations' own, about their centers; size_mm: the nominal across the plane
    and the flat's half length toward the center, a; arcs_mm: the tangent points)."""
    st = cl.stations
    assert st is not None
    across_mm, a = size_mm
    face = _from_legs(cl, core, row, across_mm, a, arcs_mm)
    if face is not None:
        gaps: dict[str, str] = {}
        for side, reach, end in (
            ("inner", face.reach_in_mm, "die"),
            ("outer", face.reach_out_mm, "outside"),
        ):
            if reach < MIN_REACH_SHARE * a:
                gaps[side] = (
                    f"{name}: {side} width not measured: its one face seen across the bending "
                    f"plane is seen {reach:.2f} mm of the {a:.2f} mm of its flat toward the "
                    f"{end}, {100 * MIN_REACH_SHARE:.0f} % needed"
                )
        return face.half_mm, face.slope, gaps
    d = _mirror_offset(cl, core, row, across_mm, 2.0 * (a + cl.edge_radius_mm))
    if d is not None:
        return line[0] - d, line[1], {}
    both = int(np.sum(st.sides_seen[core, row] >= 2))
    reason = (
        f"{name}: widths not measured: {both} of its {len(core)} core stations see both faces "
        "across its bending plane, and neither its legs nor the mirror of its edge arcs place "
        "the mid-width plane"
    )
    return line[0], line[1], {"inner": reason, "outer": reason}


def _not_measured(
    out: dict[str, Any], gaps: dict[str, str], keys: tuple[str, ...]
) -> dict[str, Any]:
    """out with the quantities of each gap (side "inner" / "outer": that width and the ratios
    it enters; "": keys) None and named with its reason in ``unmeasured``."""
    named: dict[str, str] = {}
    for side, reason in gaps.items():
        for k in keys if side == "" else _NEEDS[side]:
            named.setdefault(k, reason)
    if not named:
        return out
    return {
        **out,
        **dict.fromkeys(named),
        "unmeasured": [{"quantity": k, "reason": r} for k, r in named.items()],
    }


def _mirror_offset(
    cl: WireCenterline, core: np.ndarray, row: int, across_mm: float, extent_mm: float
) -> float | None:
    """How far (mm) the mid-width plane of a bend's core stations (their across faces, row 0
    the flanks, 1 the flats, one of them seen) lies from their centers toward the seen face,
    by the mirror of the edge arcs (:mod:`geometry.mid_plane`); None where the faces in the
    bending plane are too short (MIN_FACE_MM), the plane is not placed, or it lies on the
    widening side."""
    st = cl.stations
    assert st is not None
    if across_mm - 2.0 * cl.edge_radius_mm < MIN_FACE_MM:
        return None
    rows = st.profile[np.isin(st.profile[:, 0], core)]
    toward, across = (rows[:, 2], rows[:, 1]) if row == 0 else (rows[:, 1], rows[:, 2])
    # the station ids from 0: the plane's fit bins by station
    station = np.unique(rows[:, 0], return_inverse=True)[1]
    plane = mid_plane(station, toward, across, across_mm, extent_mm, cl.edge_radius_mm)
    # a bend narrows the side across its plane on average, never widens it (the FE relation:
    # for every wire whose across side is more than 0.065 of its extent): a plane found on the
    # widening side is the mirror's error (down to -0.03 mm on the independent scan generators)
    return None if plane is None or plane.d_mm < 0.0 else plane.d_mm


def _from_legs(
    cl: WireCenterline,
    core: np.ndarray,
    row: int,
    across_mm: float,
    flat_end_mm: float,
    arcs_mm: tuple[float, float],
) -> SeenFace | None:
    """The seen face across the bending plane of a bend's core stations measured from the
    plane of its legs (:mod:`geometry.leg_plane`), or None where that plane is not laid."""
    st = cl.stations
    assert st is not None
    at = np.clip(np.searchsorted(cl.arc_mm, st.arc_mm), 0, len(cl.arc_mm) - 1)
    plane = leg_plane(st, np.linalg.norm(cl.curvature[at], axis=1), *arcs_mm)
    if plane is None:
        return None
    return seen_face(st, core, row, plane, 0.5 * across_mm, flat_end_mm - 0.1)

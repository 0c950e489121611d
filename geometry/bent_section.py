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

import numpy as np

from geometry.centerline import WireCenterline
from geometry.mid_plane import mid_plane

#: the figures of a bend's section as bent (all but ``section_coverage``)
WIDTH_KEYS = (
    "inner_width_mm",
    "outer_width_mm",
    "section_height_mm",
    "keystone_ratio",
    "inner_width_ratio",
    "outer_width_ratio",
    "section_height_ratio",
)
#: the middle share of a bend's arc whose stations measure its section
CORE_SHARE = 0.6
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
    cl: WireCenterline, arc_in_mm: float, arc_out_mm: float, axis: str
) -> dict[str, float]:
    """The measured section of the bend between the tangent points at arc_in_mm and arc_out_mm
    along cl, bent in direction axis ("h" or "w"): the keys of the module doc (only
    ``section_coverage`` where its stations give no measure of the widths)."""
    st = cl.stations
    assert st is not None
    coverage = st.coverage[bend_stations(cl, arc_in_mm, arc_out_mm, 1.0)]
    core = bend_stations(cl, arc_in_mm, arc_out_mm, CORE_SHARE)
    core = core[st.valid[core]]
    if len(coverage) == 0:  # no station in its arc (a bend the spline bridged): nothing measured
        return {}
    out = {"section_coverage": float(np.median(coverage))}
    row = 0 if axis == "h" else 1
    across, along = (cl.width_mm, cl.height_mm) if axis == "h" else (cl.height_mm, cl.width_mm)
    if len(core) == 0:
        return out
    n, su, suu, sv, suv = st.flank_sums[core, row].sum(axis=0)
    det = n * suu - su * su
    if n < 6 or det <= 1e-9 * n * n:
        return out
    half_along = float(np.median(st.half_sizes_mm[core, 1 - row]))
    c0 = (sv * suu - su * suv) / det  # half width at the mid line
    c1 = (n * suv - su * sv) / det  # its change per mm toward the center
    a = half_along - cl.edge_radius_mm  # the ends of the straight faces
    c0 -= _one_sided_offset(cl, core, row, across, 2.0 * half_along)
    inner, outer = 2.0 * (c0 + c1 * a), 2.0 * (c0 - c1 * a)
    return {
        **out,
        "inner_width_mm": float(inner),
        "outer_width_mm": float(outer),
        "section_height_mm": 2.0 * half_along,
        "keystone_ratio": float(inner / outer),
        "inner_width_ratio": float(inner / across),
        "outer_width_ratio": float(outer / across),
        "section_height_ratio": 2.0 * half_along / along,
    }


def _one_sided_offset(
    cl: WireCenterline, core: np.ndarray, row: int, across_mm: float, extent_mm: float
) -> float:
    """How far (mm) the mid-width plane of a bend's core stations (their across faces, row 0
    the flanks, 1 the flats) lies from their centers toward the seen face across the bending
    plane, where the stations see one of those faces only: 0 where they see both, or the
    plane is not placed (see the module doc), or lies on the widening side."""
    st = cl.stations
    assert st is not None
    if (
        np.median(st.sides_seen[core, row]) >= 2
        or across_mm - 2.0 * cl.edge_radius_mm < MIN_FACE_MM
    ):
        return 0.0
    rows = st.profile[np.isin(st.profile[:, 0], core)]
    toward, across = (rows[:, 2], rows[:, 1]) if row == 0 else (rows[:, 1], rows[:, 2])
    # the station ids from 0: the plane's fit bins by station
    station = np.unique(rows[:, 0], return_inverse=True)[1]
    plane = mid_plane(station, toward, across, across_mm, extent_mm, cl.edge_radius_mm)
    # a bend narrows the side across its plane on average, never widens it (the FE relation:
    # for every wire whose across side is more than 0.065 of its extent): a plane found on the
    # widening side is the mirror's error (down to -0.03 mm on the independent scan generators)
    return 0.0 if plane is None else max(plane.d_mm, 0.0)

"""A bend's widths across its bending plane seen from one side (issue 9): measured from the
plane of its legs where the seen face shows them, None with the reason where it does not.

Truth: the design and the deformed polygon the part was swept with (geometry.deformed_wire),
the true frames of geometry.sweep.centerline; never the section model.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from geometry import accuracy, artifacts
from geometry.analyze import analyze_points
from geometry.centerline import Stations
from geometry.classify import element_table
from geometry.deformed_wire import bend_section_truth
from geometry.leg_plane import leg_plane, seen_face
from geometry.sweep import centerline
from geometry.truth import compare
from geometry.wire import scanned_wire, wire_sizes


def _bent_stations(shift_mm: float, legs_mm: float = 10.0, bend_deg: float = 60.0, seed: int = 0):
    """Stations 0.25 mm apart along two legs in the plane z = 0 and an arc of radius 5 mm
    between them, the arc's centers shifted by shift_mm along -z (a bend's centers placed with
    the nominal's size); the profile of its seen face (+z) half width 1.2 + 0.05 u mm at u mm
    toward the center, y turned by each station's own sign. -> (stations, curvature, arcs)."""
    rng = np.random.default_rng(seed)
    rho, phi = 5.0, np.radians(bend_deg)
    s = np.arange(0.0, 2 * legs_mm + rho * phi + 1e-9, 0.25)
    ang = np.clip((s - legs_mm) / rho, 0.0, phi)
    on_arc = (s > legs_mm) & (s < legs_mm + rho * phi)
    t = np.stack([np.cos(ang), np.sin(ang), 0 * s], 1)
    toward = np.stack([-np.sin(ang), np.cos(ang), 0 * s], 1)
    arc_xy = rho * np.stack([np.sin(ang), 1.0 - np.cos(ang), 0 * s], 1)
    before, beyond = np.minimum(s - legs_mm, 0.0), np.maximum(s - legs_mm - rho * phi, 0.0)
    centers = arc_xy + (before + beyond)[:, None] * t
    centers[:, 2] = np.where(on_arc, -shift_mm, 0.0) + rng.normal(0.0, 0.002, len(s))
    up = np.where(rng.random(len(s)) < 0.5, 1.0, -1.0)  # the profile's y: +z or -z
    axes = np.stack([toward, up[:, None] * np.array([0.0, 0.0, 1.0])], 1)
    rows = []
    for k in np.flatnonzero(on_arc):
        u = rng.uniform(-1.4, 1.4, 40)
        z = 1.2 + 0.05 * u + rng.normal(0.0, 0.01, 40)  # the seen face, from the plane z = 0
        rows.append(np.stack([np.full(40, k), u, up[k] * (z - centers[k, 2])], 1))
    n = len(s)
    st = Stations(
        arc_mm=s,
        valid=np.ones(n, bool),
        coverage=np.full(n, 0.6),
        sides_seen=np.ones((n, 2), int),
        half_sizes_mm=np.tile([2.35, 1.28], (n, 1)),
        flank_sums=np.zeros((n, 2, 5)),
        profile=np.concatenate(rows) if rows else np.zeros((0, 3)),
        profile_axes=axes,
        centers_mm=centers,
    )
    return st, np.where(on_arc, 1.0 / rho, 0.0), (legs_mm, legs_mm + rho * phi)


def test_seen_face_is_measured_from_the_legs_plane_not_the_stations_centers():
    st, kappa, arcs = _bent_stations(shift_mm=0.03)
    plane = leg_plane(st, kappa, *arcs)
    assert plane is not None and abs(abs(plane[1][2]) - 1.0) < 1e-3
    core = np.flatnonzero((st.arc_mm > arcs[0] + 1.0) & (st.arc_mm < arcs[1] - 1.0))
    face = seen_face(st, core, 1, plane, 1.25, 1.45)
    assert face is not None
    assert face.half_mm == pytest.approx(1.2, abs=0.004)
    assert face.slope == pytest.approx(0.05, abs=0.005)
    assert face.reach_in_mm > 1.3 and face.reach_out_mm > 1.3


@pytest.mark.parametrize("legs_mm, bend_deg", [(1.0, 60.0), (10.0, 0.5)])
def test_no_legs_plane_from_short_legs_or_one_line(legs_mm, bend_deg):
    """Legs shorter than LEG_FROM_MM + a few stations, or a bend so shallow that its legs are
    one line (any plane through it fits): no plane."""
    st, kappa, arcs = _bent_stations(0.03, legs_mm=legs_mm, bend_deg=bend_deg)
    assert leg_plane(st, kappa, *arcs) is None


def _true_bend_coords(scan, elements, wire, bend: int):
    """Every point of scan (a cloud) near the arc of bend (0-based), in that bend's true frame:
    (near (m,) bool, toward the curvature center (m,) mm, across its plane (m,) mm)."""
    wire_mm = scanned_wire(wire)
    cl = centerline(elements, wire_mm, 0.05, 0.002)
    pose = scan.result.pose
    p = cl.points_mm @ pose[:3, :3].T + pose[:3, 3]
    frames = cl.frames @ pose[:3, :3].T
    rec = cl.bends[bend]
    own = np.flatnonzero(cl.element_index == rec["element_index"])
    dist, j = cKDTree(p[own]).query(scan.result.points, distance_upper_bound=3.0)
    near = np.isfinite(dist)
    k = own[np.where(near, j, 0)]
    rel = scan.result.points - p[k]
    h_bend = elements[rec["element_index"]]["axis"] == "h"
    toward_row, across_row = (2, 1) if h_bend else (1, 2)
    sign = np.sign(np.asarray(rec["d"]) @ cl.frames[own[0], toward_row])
    toward = sign * np.einsum("ij,ij->i", rel, frames[k, toward_row])
    return near, toward, np.einsum("ij,ij->i", rel, frames[k, across_row])


def test_a_width_whose_side_is_not_seen_is_none_with_its_reason():
    """The 3-D part's R 2 mm bend (across its narrow side) seen from above, the seen face
    across its bending plane cut away beyond 0.6 mm toward the die (of its 1.56 mm flat): its
    inner width (and the keystone, the inner ratio) None, named with the figure; its outer
    width and every other bend's widths within the bound."""
    els, wire = accuracy.CASES["spatial_4bend"]
    scan = artifacts.make_scan(
        els, wire, artifacts.ARTIFACTS["combined"], seed=4, point_cloud=True, n_points=200_000
    )
    near, toward, across = _true_bend_coords(scan, els, wire, bend=1)
    half_across = 0.5 * wire_sizes(scanned_wire(wire))[1]
    cut = near & (toward > 0.6) & (np.abs(across) > 0.5 * half_across)
    a = analyze_points(scan.result.points[~cut], wire=wire)
    assert compare(a, els, wire, scan.result.pose)["direction"] == "forward"  # bends in order
    truth = bend_section_truth(els, scanned_wire(wire), scan.deformation)
    bend = a.bends[1]
    assert bend["inner_width_mm"] is None and bend["keystone_ratio"] is None
    gaps = {u["quantity"]: u["reason"] for u in bend.get("unmeasured", [])}
    assert set(gaps) == {"inner_width_mm", "inner_width_ratio", "keystone_ratio"}
    assert "bend 2: inner width not measured" in gaps["inner_width_mm"]
    assert "toward the die, 50 % needed" in gaps["inner_width_mm"]
    assert bend["outer_width_mm"] == pytest.approx(truth[1]["outer_width_mm"], abs=0.05)
    for k in (0, 2, 3):
        for key in ("inner_width_mm", "outer_width_mm"):
            assert a.bends[k][key] == pytest.approx(truth[k][key], abs=0.05)
    table = element_table(a.to_dict())
    assert "not measured: bend 2: inner width not measured" in table
    assert table.splitlines()[2 + 3].split()[-3] == "-"  # bend 2's row: its inner width

"""A bend's inner radius read off its seen faces (geometry.face_radius), on a bend swept by the
synthetic generator (geometry.sweep with geometry.deformed_wire: a thinned, keystoned section),
its surface sampled with noise, a registration seam where asked by geometry.views' rigid
motion of a view; the fit starts from a fillet center and radius 0.3 mm off, as a
centerline placed from one face leaves them. Truth: the design's inner radius (the centerline
radius minus half the straights' extent) and the generator's faces."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from geometry.deformed_wire import BendSection, Deformation
from geometry.face_radius import (
    FaceRadius,
    bend_frame,
    combined,
    face_radius,
    near,
    systematics,
    tangent_points,
)
from geometry.sweep import centerline, sweep_mesh
from geometry.views import apply_registration
from tests.geometry.geomkit import WIRE_MM

R_MM, ANGLE_DEG, EXTENT_FACTOR = 3.0, 30.0, 0.99
BEND = [
    {"kind": "S", "length_mm": 20.0},
    {"kind": "B", "angle_deg": ANGLE_DEG, "radius_mm": R_MM, "axis": "w", "rotation_deg": 0.0},
    {"kind": "S", "length_mm": 20.0},
]
EXTENT = WIRE_MM["width_mm"]  # a w bend: the width lies in its plane
HALF_THINNING = 0.5 * (1.0 - EXTENT_FACTOR) * EXTENT


def _surface(seed: int = 0) -> tuple[np.ndarray, dict, np.ndarray]:
    """Noisy surface samples (n, 3) mm of the bent wire, its bend record and the samples' true
    surface normals (n, 3)."""
    deformation = Deformation((BendSection(0.03, 1.0, EXTENT_FACTOR),))
    mesh = sweep_mesh(BEND, WIRE_MM, step_mm=0.1, section_map=deformation)
    pts, face = trimesh.sample.sample_surface(mesh, 200_000, seed=seed)
    rng = np.random.default_rng(seed)
    noisy = pts + rng.normal(0.0, 0.01, pts.shape)
    return noisy, centerline(BEND, WIRE_MM).bends[0], mesh.face_normals[face]


def _read(points: np.ndarray, bend: dict, seams: bool = True) -> FaceRadius | None:
    """face_radius from a fillet 0.3 mm too large, its center moved to match (case 2's kind of
    error), the legs' directions right."""
    d, b = np.asarray(bend["d"]), np.asarray(bend["b"])
    t1 = np.cross(d, b)  # the first leg's direction
    half = math.radians(0.5 * ANGLE_DEG)
    bisector = math.cos(half) * d - math.sin(half) * t1  # from the legs' corner to the center
    rho = float(bend["rho_mm"]) + 0.3
    center = np.asarray(bend["center_mm"]) + 0.3 / math.cos(half) * bisector
    t_in = center - rho * d
    frame = bend_frame(center, t1, t_in)
    across = 0.5 * WIRE_MM["height_mm"]
    theta = math.radians(ANGLE_DEG)
    return face_radius(points, center, frame, theta, rho, EXTENT, across, 0.8, seams)


def _half(points: np.ndarray, bend: dict, outer: bool) -> np.ndarray:
    """(n,) bool: the points of one half of the wire, outside or inside the bend's centerline
    radius."""
    rel = points - np.asarray(bend["center_mm"])
    b = np.asarray(bend["b"])
    r = np.linalg.norm(rel - np.outer(rel @ b, b), axis=1)
    return (r > bend["rho_mm"]) == outer


def _side(points: np.ndarray, bend: dict, outer: bool) -> np.ndarray:
    """The points of one half of the wire (:func:`_half`)."""
    return points[_half(points, bend, outer)]


@pytest.fixture(scope="module")
def sampled():
    return _surface()


@pytest.fixture(scope="module")
def surface(sampled):
    return sampled[:2]


@pytest.mark.parametrize("outer", [True, False])
def test_one_face_reads_the_radius_with_its_half_thinning(surface, outer):
    """One face of the pair seen: the radius within 0.01 mm of the design's, off by the half
    thinning (0.024 mm here) toward a smaller radius from the outer face, a larger from the
    inner; the fit's own standard error below 0.05 mm."""
    points, bend = surface
    read = _read(_side(points, bend, outer), bend)
    assert read is not None and read.faces == ("outer" if outer else "inner")
    expected = R_MM + (-HALF_THINNING if outer else HALF_THINNING)
    assert abs(read.radius_mm - expected) < 0.01, (read, expected)
    assert read.se_mm < 0.05


def test_both_faces_cancel_the_thinning(surface):
    points, bend = surface
    read = _read(points, bend)
    assert read is not None and read.faces == "both"
    assert abs(read.radius_mm - R_MM) < 0.01, read


def test_a_scan_at_full_density_reads_as_its_bends_share(surface):
    """The face fit takes a whole scan at any density (float32 too): what lies beyond its bend's
    reach changes nothing, and near() keeps exactly the points within a radius, in order."""
    points, bend = surface
    far = points + np.array([0.0, 0.0, 200.0])  # the rest of a part, far from this bend
    whole = np.concatenate([points, far]).astype(np.float32)
    assert _read(whole, bend) == _read(points.astype(np.float32).astype(float), bend)
    c = np.asarray(bend["center_mm"])
    got = near(whole, c, 5.0)
    inside = np.linalg.norm(whole.astype(float) - c, axis=1) < 5.0
    assert got.dtype == np.float64 and np.array_equal(got, whole[inside].astype(float))


def _seamed(points: np.ndarray, bend: dict, at_deg: float, shift_mm: float) -> np.ndarray:
    """The points with those beyond at_deg of the arc from a second view: a registration error
    (geometry.views) that moves them rigidly by shift_mm along the arc's radius there."""
    c, d, b = (np.asarray(bend[k]) for k in ("center_mm", "d", "b"))
    t1 = np.cross(d, b)  # along the first leg; -d points from the center to the entry
    rel = points - c
    phi = np.degrees(np.arctan2(rel @ t1, rel @ -d))
    mid = math.radians(0.5 * (at_deg + ANGLE_DEG))
    radial = -math.cos(mid) * d + math.sin(mid) * t1
    view = ((phi > at_deg) & (phi < ANGLE_DEG + 30.0)).astype(int)
    return apply_registration(
        points, view, [(np.eye(3), np.zeros(3)), (np.eye(3), shift_mm * radial)]
    )


@pytest.mark.parametrize("outer", [True, False])
def test_a_registration_seam_along_the_arc_is_taken_out(surface, outer):
    """One face seen by two views that meet at 21 of the arc's 30 deg, the second registered
    0.012 mm off along the radius (as on the 3-D part's seeds 418 and 424 of the realistic
    profile): the step, which a fit without it turns into 0.2 mm of radius, found and taken
    out: the radius within 0.05 mm of the seamless face's, within three of its standard
    errors of the design's."""
    points, bend = surface
    side = _side(points, bend, outer)
    seamless = _read(side, bend)
    read = _read(_seamed(side, bend, 21.0, 0.012), bend)
    assert read is not None and seamless is not None
    assert abs(read.radius_mm - seamless.radius_mm) < 0.05, (read, seamless)
    expected = R_MM + (-HALF_THINNING if outer else HALF_THINNING)
    assert abs(read.radius_mm - expected) < 3.0 * read.se_mm, (read, expected)


def test_a_seam_that_halves_the_arc_leaves_the_radius(surface):
    """Views that meet at the arc's middle: a step there is no sagitta, the radius stays."""
    points, bend = surface
    side = _side(points, bend, True)
    read = _read(_seamed(side, bend, 15.0, 0.012), bend)
    assert read is not None
    assert abs(read.radius_mm - (R_MM - HALF_THINNING)) < 0.02, read


def _at_boundary(
    points: np.ndarray,
    normals: np.ndarray,
    bend: dict,
    at_deg: float,
    tilt_deg: float,
    radial_mm: float,
) -> np.ndarray:
    """The points seen by a second view where two views' incidence ranks swap (n . w > 0, n the
    surface's normal): w along the arc at at_deg turned by tilt_deg toward the bend's axis (the
    flat parts there, the edge arcs elsewhere); the second view registered radial_mm off along
    the radius of the rest of the arc and 0.006 mm along the axis (geometry.views' rigid motion)."""
    c, d, b = (np.asarray(bend[k]) for k in ("center_mm", "d", "b"))
    t1 = np.cross(d, b)
    a, tilt = math.radians(at_deg), math.radians(tilt_deg)
    w = math.cos(tilt) * (math.sin(a) * d + math.cos(a) * t1) + math.sin(tilt) * b
    mid = math.radians(0.5 * (at_deg + ANGLE_DEG))
    shift = radial_mm * (-math.cos(mid) * d + math.sin(mid) * t1) + 0.006 * b
    view = (normals @ w > 0.0).astype(int)
    return apply_registration(points, view, [(np.eye(3), np.zeros(3)), (np.eye(3), shift)])


@pytest.mark.parametrize(
    ("outer", "at_deg", "tilt_deg", "radial_mm"),
    [(True, 22.0, -50.0, 0.012), (False, 24.0, 35.0, -0.010)],
)
def test_a_registration_seam_at_a_view_boundary_is_taken_out(
    sampled, outer, at_deg, tilt_deg, radial_mm
):
    """One face seen by two views that part where their incidence ranks swap, a boundary that
    crosses the flat at at_deg of the arc and its edge arcs elsewhere: the step found and taken
    out, the radius within 0.05 mm of the seamless face's and within three of its standard
    errors of the design's (an along-arc step read them 0.064 and 0.108 mm off the seamless)."""
    points, bend, normals = sampled
    half = _half(points, bend, outer)
    seamless = _read(points[half], bend)
    seamed = _at_boundary(points[half], normals[half], bend, at_deg, tilt_deg, radial_mm)
    read = _read(seamed, bend)
    assert read is not None and seamless is not None
    assert abs(read.radius_mm - seamless.radius_mm) < 0.05, (read, seamless)
    expected = R_MM + (-HALF_THINNING if outer else HALF_THINNING)
    assert abs(read.radius_mm - expected) < 3.0 * read.se_mm, (read, expected)


@pytest.mark.parametrize("outer", [True, False])
def test_a_seamless_face_takes_no_step(surface, outer):
    """One face seen whole by one view: no boundary's step brings STEP_GAIN, so the reading is
    the one without the search."""
    points, bend = surface
    side = _side(points, bend, outer)
    assert _read(side, bend) == _read(side, bend, seams=False)


def test_no_face_seen_reads_nothing(surface):
    """Only the straights: no face of the arc to read."""
    points, bend = surface
    rel = points - np.asarray(bend["center_mm"])
    far = np.linalg.norm(rel, axis=1) > bend["rho_mm"] + EXTENT + 3.0
    assert _read(points[far], bend) is None


def test_combined_weighs_the_two_readings_by_their_errors():
    """A fillet 0.8 mm off with its standard error 0.26 mm (a bend whose stations were dropped)
    is pulled to within 0.1 mm of a face reading with 0.05 mm; a well pinned fillet stays; with
    no face the fillet's error is its fit's (its centerline placed from both faces)."""
    face = FaceRadius(3.0, 0.05, "inner", 200)
    theta = math.radians(60.0)
    radius, se, source = combined(3.8, 0.26, face, theta, False)
    assert abs(radius - 3.0) < 0.1 and se < 0.06 and source == "centerline+face"
    radius, _, _ = combined(3.01, 0.005, face, theta, False)
    assert abs(radius - 3.01) < 0.005
    assert combined(3.8, 0.26, None, theta, False) == (3.8, 0.26, "centerline")


def test_a_shallow_bends_one_sided_fillet_weighs_little_and_the_faces_error_grows():
    """At 30 deg a fillet placed from one face carries 1 / (1 / cos 15 deg - 1) = 28 times the
    offset its fit does not see: its reading 0.5 mm off with its fit's 0.1 mm moves the face's
    by less than 0.1 mm; the errors grow as the angle falls (the faces' as 1 / theta^4)."""
    face = FaceRadius(3.0, 0.05, "outer", 200)
    shallow = math.radians(30.0)
    radius, se, _ = combined(3.5, 0.1, face, shallow, True)
    assert abs(radius - 3.0) < 0.1 and se > 0.05
    line_30, face_30 = systematics(shallow, True)
    line_60, face_60 = systematics(2.0 * shallow, True)
    assert line_30 > 3.0 * line_60 and face_30 == pytest.approx(16.0 * face_60)
    assert systematics(shallow, False)[0] == 0.0


def test_the_tangent_points_move_with_the_radius_along_the_lines():
    """The fillet of a radius 0.5 mm larger between the same two lines touches them
    0.5 tan(theta / 2) mm farther from their corner, on each line."""
    theta = math.radians(75.0)
    d1, d2 = np.array([1.0, 0.0, 0.0]), np.array([math.cos(theta), math.sin(theta), 0.0])
    rho = 4.0
    tan_len = rho * math.tan(0.5 * theta)  # the corner at the origin
    bi = {"rho": rho, "theta": theta, "d1": d1, "d2": d2, "t_in": -tan_len * d1}
    bi["t_out"] = tan_len * d2
    t_in, t_out = tangent_points(bi, rho + 0.5)
    far = (rho + 0.5) * math.tan(0.5 * theta)
    assert np.allclose(t_in, -far * d1) and np.allclose(t_out, far * d2)

"""A straight's direction off its flat faces (issue 9): every surface point of the straight, each
face's offset and seams free, the tilt shared (geometry.surface_line).

Truth: a prism of known axis built here (numpy, no code of the fit), and the design the
realistic profile (plant_fmu.scanning: sweep of the FE keystone section, ray-cast views, seams,
spikes, noise) swept the part from; never the section fit.
"""

from __future__ import annotations

import math

import numpy as np

from geometry import accuracy, scanner
from geometry.analyze import analyze_file
from geometry.elements import bends, reverse_elements
from geometry.surface_line import FaceTilt, face_tilt
from plant_fmu import scanning

HALF = (2.5, 1.0)  # half width, half height of the prism, mm
EDGE = 0.5  # its edge radius, mm


def _prism(tilt: np.ndarray, step_mm: float, rng: np.random.Generator) -> np.ndarray:
    """Points (n, 3) mm on the flat faces of a 20 mm prism along x tilted by tilt (2,) rad toward
    (y, z), noise 0.01 mm, the top face (z = +HALF[1]) stepped by step_mm past x = 6 mm (a seam)."""
    pts = []
    for axis, sign in ((1, -1.0), (1, 1.0), (2, -1.0), (2, 1.0)):
        n = 20000
        x = rng.uniform(-10.0, 10.0, n)
        other = 3 - axis
        across = rng.uniform(-1.0, 1.0, n) * (HALF[other - 1] - EDGE)
        p = np.zeros((n, 3))
        p[:, 0] = x
        p[:, axis] = sign * HALF[axis - 1] + rng.normal(0.0, 0.01, n)
        p[:, other] = across
        if axis == 2 and sign > 0:
            p[:, 2] += step_mm * (x > 6.0)
        pts.append(p)
    p = np.concatenate(pts)
    # tilt the prism's axis: x -> x (1, tilt_y, tilt_z) to first order, a rotation exactly
    d = np.array([1.0, tilt[0], tilt[1]])
    d /= np.linalg.norm(d)
    e_y = np.array([0.0, 1.0, 0.0]) - d[1] * d
    e_y /= np.linalg.norm(e_y)
    e_z = np.cross(d, e_y)
    return p[:, :1] * d + p[:, 1:2] * e_y + p[:, 2:] * e_z


def _tilt(pts: np.ndarray) -> FaceTilt:
    """face_tilt of the prism's points (n, 3) mm off the x axis, its width axis y, on
    -9.5..9.5 mm."""
    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    return face_tilt(pts, np.zeros(3), x, y, HALF, EDGE, (-9.5, 9.5))


def test_the_faces_give_a_prisms_tilt_through_a_seams_step():
    """A prism tilted by 0.02 and -0.03 deg off the line given: its faces read the tilt within
    0.002 deg (and within three of its standard errors), the top face's 0.02 mm step past 6 mm
    taken out (it would tilt that axis by 0.04 deg)."""
    rng = np.random.default_rng(3)
    true = np.radians([0.02, -0.03])
    pts = _prism(true, 0.02, rng)
    got = _tilt(pts)
    assert list(got.faces) == [2, 2]
    err = np.degrees(np.abs(got.tilt - true))
    se = np.degrees(np.sqrt(got.var))
    assert np.all(err < 0.002), (err, se)
    assert np.all(err < 3.0 * se), (err, se)
    assert np.all(se < 0.001), se


def test_a_prism_seen_on_one_side_gives_no_tilt_there():
    """Only the top and bottom faces seen: the tilt toward the height axis is read, the one
    toward the width axis is not (variance infinite), no face made up for it."""
    rng = np.random.default_rng(4)
    pts = _prism(np.radians([0.0, 0.01]), 0.0, rng)
    pts = pts[np.abs(pts[:, 2]) > 0.9]
    got = _tilt(pts)
    assert list(got.faces) == [0, 2]
    assert math.isinf(got.var[0]) and got.tilt[0] == 0.0
    assert abs(math.degrees(got.tilt[1]) - 0.01) < 0.002


def test_a_3d_parts_cloud_reads_its_angles_within_7_thousandths_off_its_faces(tmp_path):
    """The 3-D part on the 5.00 x 2.00 wire, the realistic profile's cloud at seed 401: its
    20 mm straights' station lines read bend 2 (75 deg, R 2) 0.011 deg off and bend 4 0.0076;
    with the straights' faces every bend is within 0.007 deg (0.0017, 0.0023, 0.0002, 0.0063)
    and within three of its angle_se_deg."""
    wire = {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1}
    design, _ = accuracy.CASES["spatial_4bend"]
    result, _ = scanning.scan_result(design, wire, seed=401, name="realistic", point_cloud=True)
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.ply"), wire=wire)
    got = bends(a.elements)
    truth = bends(design)
    if abs(got[0]["angle_deg"] - truth[0]["angle_deg"]) > 1.0:  # read from the other end
        truth = bends(reverse_elements(design))
    for m, t in zip(got, truth):
        err = abs(m["angle_deg"] - t["angle_deg"])
        se = m["angle_se_deg"]
        assert se is not None and err < 0.007 and err < 3.0 * se, (m, err)

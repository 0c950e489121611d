"""The CalculiX bend model end to end: mesh, deck, a real ccx run, parse, checked against physics
it was not built from (closed-form elastic beam, section geometry) and, where the two physics
agree, the beam FMU."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from models.fe import ccx
from models.fe.bend import MeshSpec, Wire, pure_bend
from models.fe.errors import FeError
from models.fe.mesh import extrude, section_mesh

needs_ccx = pytest.mark.skipif(
    shutil.which("ccx") is None, reason="CalculiX ccx missing: bash .ci/system-deps installs it"
)


def rounded_rectangle(across_mm: float, extent_mm: float, r_mm: float) -> tuple[float, float]:
    """Closed form: area and second moment about the x axis (bending about x) of the section."""
    hy = 0.5 * extent_mm
    corner_area = r_mm**2 * (1 - math.pi / 4)
    square_i = r_mm * (hy**3 - (hy - r_mm) ** 3) / 3
    c = hy - r_mm
    quarter_i = math.pi * r_mm**2 / 4 * c**2 + 2 * c * r_mm**3 / 3 + math.pi * r_mm**4 / 16
    area = across_mm * extent_mm - 4 * corner_area
    inertia = across_mm * extent_mm**3 / 12 - 4 * (square_i - quarter_i)
    return area, inertia


def quad8_area_inertia(nodes: np.ndarray, quads: np.ndarray) -> tuple[float, float]:
    """Area and I_x of the half-section mesh by 3x3 Gauss over the quadratic quads, doubled."""
    g, w = np.polynomial.legendre.leggauss(3)
    area = inertia = 0.0
    for q in quads:
        p = nodes[q]
        for xi, wi in zip(g, w):
            for eta, wj in zip(g, w):
                dn = _quad8_derivatives(xi, eta)
                jac = dn @ p
                n = _quad8_shape(xi, eta)
                y = n @ p[:, 1]
                da = np.linalg.det(jac) * wi * wj
                area += 2 * da
                inertia += 2 * da * y * y
    return area, inertia


def _quad8_shape(xi: float, eta: float) -> np.ndarray:
    c = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    n = [0.25 * (1 + a * xi) * (1 + b * eta) * (a * xi + b * eta - 1) for a, b in c]
    n += [0.5 * (1 - xi * xi) * (1 - eta), 0.5 * (1 + xi) * (1 - eta * eta)]
    n += [0.5 * (1 - xi * xi) * (1 + eta), 0.5 * (1 - xi) * (1 - eta * eta)]
    return np.array(n)


def _quad8_derivatives(xi: float, eta: float, h: float = 1e-6) -> np.ndarray:
    d_xi = (_quad8_shape(xi + h, eta) - _quad8_shape(xi - h, eta)) / (2 * h)
    d_eta = (_quad8_shape(xi, eta + h) - _quad8_shape(xi, eta - h)) / (2 * h)
    return np.vstack([d_xi, d_eta])


@pytest.mark.parametrize("across, extent, r", [(4.5, 2.36, 0.7), (2.36, 4.5, 0.7), (2.0, 2.0, 0.3)])
def test_section_mesh_is_the_rounded_rectangle(across, extent, r):
    sec = section_mesh(across, extent, r, 0.3)
    area, inertia = quad8_area_inertia(sec.nodes, sec.quads)
    want_area, want_i = rounded_rectangle(across, extent, r)
    assert area == pytest.approx(want_area, rel=1e-4)
    assert inertia == pytest.approx(want_i, rel=5e-4)  # quadratic arcs: 45 deg per element
    assert sec.nodes[:, 0].min() == 0.0  # half section, cut on the symmetry plane
    assert sec.nodes[sec.points["inner_side"]] == pytest.approx([across / 2, -(extent / 2 - r)])


def test_extruded_hexes_have_positive_volume_and_midside_nodes_in_place():
    bar = extrude(section_mesh(4.5, 2.36, 0.7, 0.4), np.array([0.0, 0.2, 0.5]))
    p = bar.nodes[bar.hexes]
    # vertical edges 16..19 sit halfway between corner k and k + 4
    assert np.allclose(p[:, 16:20], 0.5 * (p[:, 0:4] + p[:, 4:8]))
    # signed volume of the corner hexahedron (positive = ccx's node order)
    d1, d2, d3 = p[:, 1] - p[:, 0], p[:, 3] - p[:, 0], p[:, 4] - p[:, 0]
    assert np.all(np.einsum("ij,ij->i", np.cross(d1, d2), d3) > 0)
    assert len(bar.layer_nodes) == 3


def test_bad_section_and_inputs_are_one_line_errors():
    with pytest.raises(FeError, match="edge radius"):
        section_mesh(2.0, 1.0, 0.6, 0.3)
    with pytest.raises(FeError, match="bend axis"):
        pure_bend(Wire(), 4.0, 60.0, axis="x")
    with pytest.raises(FeError, match="load_to"):
        pure_bend(Wire(), 4.0, 60.0, load_to="tight")


@needs_ccx
def test_elastic_bend_springs_back_fully_with_the_closed_form_moment(tmp_path):
    # R = 3000 mm: outer strain 3.9e-4, below the yield strain K eps0^n / E = 6.4e-4
    wire = Wire()
    res = pure_bend(wire, 3000.0, 30.0, "h", MeshSpec(size_mm=0.4), work_dir=tmp_path)
    _, inertia = rounded_rectangle(wire.width_mm, wire.height_mm, wire.edge_radius_mm)
    rho = 3000.0 + wire.coating_mm + wire.height_mm / 2
    moment_nm = 1000 * wire.youngs_modulus_gpa * inertia / rho * 1e-3
    assert res["moment_nm"] == pytest.approx(moment_nm, rel=2e-3)
    assert res["springback_deg"] == pytest.approx(30.0, rel=2e-3)  # elastic: nothing stays bent
    assert (tmp_path / "bend.dat").is_file()


@needs_ccx
def test_plastic_bend_matches_beam_theory_where_it_holds_and_shows_the_keystone(fmu_path):
    from plant_fmu.driver import Bender

    # R 8 mm in height direction: rho / t = 3.6, where plane sections and a thin-beam strain
    # hold well; FE and FMU are independent solutions of the same bend
    res = pure_bend(Wire(), 8.0, 60.0, "h", MeshSpec(size_mm=0.4))
    with Bender(fmu_path) as bender:
        bender.set_machine(True, free_length_mm=0.0)
        fmu = bender.bend_part([{"bend_deg": 60.0, "die_radius_mm": 8.0, "axis": "h"}])[0]
    assert res["springback_deg"] == pytest.approx(fmu["springback_deg"], rel=0.03)
    assert res["moment_nm"] == pytest.approx(fmu["moment_nm"], rel=0.03)
    # the compressed inner side widens, the stretched outer side narrows
    assert res["inner_width_mm"] > 4.5 > res["outer_width_mm"]
    assert 1.0 < res["keystone_ratio"] < 1.1
    assert res["loaded_radius_mm"] == pytest.approx(res["rho_mm"], rel=3e-3)
    assert abs(res["axial_force_n"]) < 1e-2  # pure moment


@needs_ccx
def test_a_solver_error_surfaces_as_one_line(tmp_path):
    with pytest.raises(FeError, match=r"ccx failed .*\*ERROR"):
        ccx.run("*NODE\n1, 0, 0, 0\n*STEP\n*STATIC\n*CLOAD\n99, 1, 1.\n*END STEP\n", tmp_path)


def test_keystone_relation_is_the_fit_of_the_stored_fe_points():
    import csv
    from pathlib import Path

    from models.fe import keystone

    path = Path(keystone.__file__).parent / "data" / "fe_vs_fmu.csv"
    rows = list(csv.DictReader(path.open()))
    assert len(rows) >= 20 and {r["axis"] for r in rows} == {"h", "w"}
    fitted = keystone.fit(rows)
    assert fitted["keystone_exponent"] == pytest.approx(keystone.KEYSTONE_EXPONENT, abs=1e-3)
    assert fitted["mean_width"] == pytest.approx(keystone.MEAN_WIDTH, abs=1e-3)
    assert fitted["extent_change"] == pytest.approx(keystone.EXTENT_CHANGE, abs=1e-3)
    assert max(fitted["max_error"].values()) < 0.01
    # the shipped relation reproduces the FE section of the reference bend
    ref = next(r for r in rows if r["id"] == "check-h-R4")
    sec = keystone.section_after_bend(4.5, 2.36, 0.7, 4.0)
    assert sec["keystone_ratio"] == pytest.approx(float(ref["keystone_ratio"]), rel=0.01)
    assert sec["inner_width_mm"] == pytest.approx(float(ref["inner_width_mm"]), rel=0.01)
    # a gentle bend keeps the rectangle
    flat = keystone.section_after_bend(4.5, 2.36, 0.7, 1e4)
    assert flat["keystone_ratio"] == pytest.approx(1.0, abs=1e-3)
    assert flat["extent_mm"] == pytest.approx(2.36, rel=1e-5)


def test_a_2d_draw_of_bad_input_is_a_one_line_error():
    from models.fe.draw2d import rotary_draw_2d

    with pytest.raises(FeError, match="bend axis"):
        rotary_draw_2d(Wire(), 4.0, 20.0, axis="x")
    with pytest.raises(FeError, match="2-D element must be one of"):
        rotary_draw_2d(Wire(), 4.0, 20.0, element="S4")
    with pytest.raises(FeError, match="bend angle"):
        rotary_draw_2d(Wire(), 4.0, 0.0)


@needs_ccx
def test_a_coarse_draw_is_converged_in_its_load_increment_and_within_the_fmus_ends(fmu_path):
    """The 2-D rotary draw with die contact (0.9 mm elements, 10 deg at R 4 mm) twice, in load
    increments of at most 0.5 and 0.25 deg of die: halving the increment moves the springback
    by less than 3 % (surface-to-surface contact lost 18 to 50 % per halving); the guide holds
    the tail at the die's angle under load; and the springback, checked against the beam FMU it
    was not built from, lies between the FMU's arc alone (free length 0: the ends add to it)
    and the FMU with 2 mm of free length."""
    from models.fe.draw2d import rotary_draw_2d
    from plant_fmu.driver import Bender

    coarse, fine = (
        rotary_draw_2d(Wire(), 4.0, 10.0, "h", element_mm=0.9, max_step_deg=step)
        for step in (0.5, 0.25)
    )
    assert fine["increment_deg_max"] <= 0.25 + 1e-6 < coarse["increment_deg_max"]
    assert fine["springback_deg"] == pytest.approx(coarse["springback_deg"], rel=0.03)
    assert fine["loaded_angle_deg"] == pytest.approx(10.0, abs=0.01)
    assert fine["final_angle_deg"] < fine["loaded_angle_deg"]  # unloading opens the bend
    with Bender(fmu_path) as bender:
        fmu = []
        for free_mm in (0.0, 2.0):
            bender.set_machine(True, free_length_mm=free_mm)
            op = {"bend_deg": 10.0, "die_radius_mm": 4.0, "axis": "h"}
            fmu.append(bender.bend_part([op])[0]["springback_deg"])
    assert fmu[0] < fine["springback_deg"] < fmu[1]


def test_a_2d_draw_caps_its_load_increments_in_degrees_of_die():
    """max_step_deg bounds the die's turn per increment (the long draws need it); by default the
    increment is 5 % of the load whatever the angle."""
    from models.fe.draw2d import draw2d_deck, draw_geometry

    def most(bend_deg, step):
        geo = draw_geometry(Wire(), 4.0, bend_deg, "h")
        text, _ = draw2d_deck(
            Wire(), geo, bend_deg, "C3D8I", clamp_mm=3.0, element_mm=0.45,
            across_elements=8, gap_mm=0.02, max_step_deg=step,
        )  # fmt: skip
        static = text.splitlines()[text.splitlines().index("*STATIC") + 1]
        return float(static.split(",")[3])

    assert most(60.0, None) == pytest.approx(0.05)
    assert most(60.0, 0.5) == pytest.approx(0.5 / 60.0)
    assert most(5.0, 0.5) == pytest.approx(0.05)  # a short draw keeps its 5 %

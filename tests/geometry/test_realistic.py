"""The geometry model on scans as a shop floor delivers them (issue 9): bent sections, views
from one half-space, stripped ends, spikes, registration seams, adaptive density, CAD
tessellations; the coverage contract. A small case of each; benchmarks/geometry.py runs them all.

Truth: the design and the deformed polygon the part was swept with (geometry.deformed_wire,
another shape than the fit's keystone), never the section model; visibility is ray-cast.
"""

from __future__ import annotations

import numpy as np
import pytest

from geometry import accuracy, artifacts, scanner, sweep
from geometry.analyze import analyze_file, analyze_mesh
from geometry.deformed_wire import bend_section_truth
from geometry.errors import ScanError
from geometry.truth import compare
from geometry.wire import scanned_wire


def _score(tmp_path, case, artifact, cloud, seed, nominal=True):
    els, wire = accuracy.CASES[case]
    s = artifacts.make_scan(
        els, wire, artifacts.ARTIFACTS[artifact], seed=seed, point_cloud=cloud, n_points=200_000
    )
    path = scanner.write_scan(s.result, tmp_path / ("scan.ply" if cloud else "scan.stl"))
    a = analyze_file(path, wire=wire if nominal else None)
    truth = bend_section_truth(els, scanned_wire(wire), s.deformation)
    return a, compare(a, els, wire, s.result.pose, truth)


@pytest.mark.parametrize(
    "case, cloud, seed",
    [("paper_3x60", False, 1), ("paper_3x60", True, 2), ("spatial_4bend", False, 3),
     ("spatial_4bend", True, 4)],
)  # fmt: skip
def test_combined_artifacts_within_bounds(tmp_path, case, cloud, seed):
    """Keystone nu 0.5 + one-sided (three views from above) + stripped ends + noise + holes."""
    a, err = _score(tmp_path, case, "combined", cloud, seed)
    assert accuracy.within_bounds(err) == [], err
    assert err["widths_unmeasured"] == 0  # every side of these bends shows enough of itself
    assert a.to_dict()["wire_from_nominal"]  # the face on the table was never seen


@pytest.mark.parametrize(
    "artifact, case, cloud",
    [("keystone", "spatial_4bend", False), ("one-sided", "paper_3x60", True),
     ("stripped", "spatial_4bend", True), ("spikes", "paper_3x60", False),
     ("seams", "spatial_4bend", False), ("adaptive", "spatial_4bend", False)],
)  # fmt: skip
def test_each_artifact_alone_within_bounds(tmp_path, artifact, case, cloud):
    _, err = _score(tmp_path, case, artifact, cloud, seed=5)
    assert accuracy.within_bounds(err) == [], err


def test_bend_sections_are_measured(tmp_path):
    """A keystone of nu 0.5 reads as the deformed polygon has it: inner and outer width within
    0.05 mm, the ratio above 1 (wider toward the die), the straights' section unchanged."""
    a, err = _score(tmp_path, "paper_3x60", "keystone", False, seed=6)
    assert err["width_mm"] < 0.05 and err["keystone_err"] < 0.015
    d = a.to_dict()
    for b in (e for e in d["elements"] if e["kind"] == "B"):
        assert b["keystone_ratio"] > 1.05 and b["inner_width_mm"] > b["outer_width_mm"]
        assert b["inner_width_ratio"] > 1.0 > b["outer_width_ratio"]
        assert b["section_coverage"] > 0.9
    assert d["wire"]["width_mm"] == pytest.approx(4.7, abs=0.01)


@pytest.mark.parametrize(
    "case, bend_seg, fillet_seg", [("paper_3x60", 8, 4), ("spatial_4bend", 8, 4)]
)
def test_cad_stl_reads_as_its_design(tmp_path, case, bend_seg, fillet_seg):
    """A CAD export of a thousand or so faces (long slivers along the straights) is sampled by
    area and read to its design: within 0.01 deg and 0.02 mm."""
    els, wire = accuracy.CASES[case]
    mesh = sweep.cad_mesh(els, scanned_wire(wire), bend_seg, fillet_seg)
    assert len(mesh.faces) < 3500
    res = scanner.ScanResult(mesh, None, None, np.eye(4), 0)
    a = analyze_file(scanner.write_scan(res, tmp_path / "cad.stl"))
    err = compare(a, els, wire, None)
    assert err["kinds_ok"] and err["axes_ok"]
    assert err["angle_deg"] < 0.01 and err["radius_mm"] < 0.02 and err["length_mm"] < 0.02


def test_one_sided_scan_needs_the_nominal_wire(tmp_path):
    with pytest.raises(ScanError, match="never seen whole.*nominal"):
        _score(tmp_path, "paper_3x60", "one-sided", False, seed=7, nominal=False)


def test_a_bend_seen_too_little_for_its_radius_reads_its_angle_and_says_why_the_rest_is_null():
    """Coverage contract: the second bend's faces all cut away but the bottom flat's, over its
    arc and 6 mm around, is seen at 3 % of its section: its angle (its straights') within 0.05
    deg, its radius, section and its straights' lengths None with the one reason and figure
    (with the contract off they read 7.9 mm and 4.6 mm off)."""
    els, wire = accuracy.CASES["paper_3x60"]
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=80_000)
    c = mesh.triangles_center
    # the second bend's arc lies around x = 77.6, y = 27 (the design's own frame)
    in_bend = np.linalg.norm(c[:, :2] - [77.6, 27.0], axis=1) < 6.0
    keep = ~in_bend | (mesh.face_normals @ np.array([0.0, 0.0, -1.0]) > 0.9)
    mesh.update_faces(keep)
    a = analyze_mesh(mesh, wire=wire)
    assert [b["angle_deg"] for b in a.bends] == pytest.approx([60.0] * 3, abs=0.05)
    assert [b["radius_mm"] is None for b in a.bends] == [False, True, False]
    reason = (
        "bend 2: 3 % of its section seen, 30 % needed for its radius, its section and the "
        "lengths of its straights"
    )
    assert {u["reason"] for e in a.elements for u in e.get("unmeasured", ())} == {reason}
    assert [e["length_mm"] is None for e in a.elements if e["kind"] == "S"] == [
        False,
        True,
        True,
        False,
    ]


def test_a_straight_seen_too_little_for_its_bends_angles_is_rejected_with_the_figure():
    """Coverage contract, the angle's other half: the paper part's third straight cut down to
    its bottom flat but for 2 mm in its middle has 2 measured sections for its line (fitted on
    the spline's samples, its bends read 0.22 deg off) -> 'straight 3: 2 of its sections
    measured, 3 needed for the angles of its bends'; with 6 mm left (17 sections) it reads."""
    from scipy.spatial import cKDTree

    els, wire = accuracy.CASES["paper_3x60"]
    wire_mm = scanned_wire(wire)
    line = sweep.centerline(els, wire_mm, 0.05)

    def cut(seen_mm: float):
        mesh = sweep.sweep_mesh(els, wire_mm, target_triangles=80_000)
        _, near = cKDTree(line.points_mm).query(mesh.triangles_center)
        arc = line.arc_mm[near]
        mid = np.median(line.arc_mm[line.element_index == 4])
        away = (line.element_index[near] == 4) & (np.abs(arc - mid) > seen_mm / 2)
        mesh.update_faces(~away | (mesh.face_normals @ np.array([0.0, 0.0, -1.0]) > 0.9))
        return mesh

    with pytest.raises(ScanError) as err:
        analyze_mesh(cut(2.0), wire=wire)
    assert str(err.value) == (
        "mesh: straight 3: 2 of its sections measured, 3 needed for the angles of its bends"
    )
    a = analyze_mesh(cut(6.0), wire=wire)
    assert [b["angle_deg"] for b in a.bends] == pytest.approx([60.0] * 3, abs=0.05)


def test_a_bend_whose_fillet_nothing_pins_and_face_too_little_is_not_measured_nor_its_straights(
    tmp_path,
):
    """The 3-D part on the 4.50 x 2.36 wire, plant_fmu.scanning's realistic scan at seed 401:
    bend 4 (30 deg, R 3, across the narrow side) has no measured centerline sample on its arc,
    so its fillet fits a range of radii equally (it read 1.33 mm off with an infinite
    standard error); its inner face, 33 area samples on its narrow flat (40 needed) but 380 of
    the mesh's vertices in its bands, reads 3.06 mm with a standard error of 0.15 mm, 0.16 with
    what its fit does not see: above MAX_RADIUS_SE_MM. Its radius and the lengths of its two
    straights are None, named with that reason; its angle and every other figure are
    measured."""
    from plant_fmu import scanning

    els = accuracy.CASES["spatial_4bend"][0]
    wire = {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7, "coating_mm": 0.1}
    result, _ = scanning.scan_result(els, wire, seed=401, name="realistic")
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=wire)
    got = a.elements  # the longer end leg (50 mm) first, as the design
    assert [e["kind"] for e in got] == [e["kind"] for e in els]
    unpinned = [i for i, e in enumerate(got) if e.get("unmeasured")]
    assert unpinned == [6, 7, 8]  # bend 4 and the straights beside it
    reason = {u["reason"] for i in unpinned for u in got[i]["unmeasured"]}
    assert len(reason) == 1 and "bend 4: its radius' standard error is 0.16 mm" in reason.pop()
    assert got[7]["radius_mm"] is None and got[7]["radius_se_mm"] is None
    assert got[7]["inner_width_mm"] is not None  # its section is still measured
    _within_bounds_or_unmeasured(got, els)


@pytest.mark.parametrize(
    "wire_name, seed",
    [("4.50x2.36", 422), ("5.00x2.00", 404), ("5.00x2.00", 414), ("4.50x2.36", 404)],
)
def test_the_3d_parts_shallow_bend_and_its_straights_are_within_bounds_or_not_measured(
    tmp_path, wire_name, seed
):
    """The 3-D part, plant_fmu.scanning's realistic scans where bend 4 (30 deg, R 3, across the
    narrow side, one face of its plane seen) read worst: at 4.50 x 2.36 seed 422 its fillet is
    unpinned and its one face read 2.40 mm over a short arc (0.60 off); at 5.00 x 2.00 seed 404
    its fillet read 3.93 mm and its straights, ending at that fillet's tangent points, 0.25 mm
    short; at 5.00 x 2.00 seed 414 and 4.50 x 2.36 seed 404 its face, read off the budget's
    area samples (blends of the mesh's noisy corners), 0.19 and 0.14 mm off (0.07 and 0.06 off
    the mesh's vertices). Every figure within issue 9's bounds (angle 0.05 deg, radius 0.1 mm,
    length 0.15 mm) or not measured, and only bend 4 and its straights may be unmeasured."""
    from plant_fmu import scanning

    els = accuracy.CASES["spatial_4bend"][0]
    wire = {
        "4.50x2.36": {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7},
        "5.00x2.00": {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6},
    }[wire_name] | {"coating_mm": 0.1}
    result, _ = scanning.scan_result(els, wire, seed=seed, name="realistic")
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=wire)
    got = a.elements  # the longer end leg (50 mm) first, as the design
    assert [e["kind"] for e in got] == [e["kind"] for e in els]
    assert {i for i, e in enumerate(got) if e.get("unmeasured")} <= {6, 7, 8}
    _within_bounds_or_unmeasured(got, els)


def _within_bounds_or_unmeasured(got: list, els: list) -> None:
    """Every measured figure of got within issue 9's bounds of the design els (angle 0.05 deg,
    radius 0.1 mm, length 0.15 mm); a None is not measured."""
    for m, d in zip(got, els):
        if d["kind"] == "B":
            assert abs(m["angle_deg"] - d["angle_deg"]) < 0.05, (m, d)
            assert m["radius_mm"] is None or abs(m["radius_mm"] - d["radius_mm"]) < 0.1, (m, d)
        else:
            assert m["length_mm"] is None or abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)

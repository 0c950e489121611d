"""Accuracy of the scan analysis on synthetic scans (noise 0.01 mm, holes, partial end faces,
fragments, random pose), as mesh files and as point-cloud files, against the issue's bounds.

Truth: geometry.truth.true_features of the design the scan was swept from (not the analysis).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from geometry import accuracy, scanner, sweep, truth
from geometry.analyze import analyze_file
from geometry.elements import reverse_elements, wrap_deg
from geometry.wire import scanned_wire

TRIANGLES = 120_000
_MESHES: dict[str, object] = {}


def _mesh(name: str):
    if name not in _MESHES:
        els, wire = accuracy.CASES[name]
        _MESHES[name] = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=TRIANGLES)
    return _MESHES[name]


def _scan_file(tmp_path, name: str, kind: str, seed: int):
    result = scanner.scan(
        _mesh(name),
        seed=seed,
        sigma_mm=0.01,
        holes=6,
        random_pose=True,
        point_cloud=kind != "stl",
        n_points=150_000,
        fragments=2,
    )
    path = scanner.write_scan(result, tmp_path / f"{name}.{kind}")
    return path, result


@pytest.mark.parametrize("name", list(accuracy.CASES))
@pytest.mark.parametrize("kind", ["stl", "ply"])
def test_accuracy_within_bounds(tmp_path, name, kind):
    els, wire = accuracy.CASES[name]
    path, result = _scan_file(tmp_path, name, kind, seed=11)
    a = analyze_file(path)
    err = truth.compare(a, els, wire, result.pose)
    assert accuracy.within_bounds(err) == [], err
    # the wire as scanned (conductor + 2 x 0.1 coating)
    assert err["wire_err_mm"] < 0.01
    assert err["edge_radius_err_mm"] < 0.03
    # the curvature integral is only a consistency check, but must agree roughly
    for e in a.bends:
        assert abs(e["bend_angle_integral_deg"] - e["angle_deg"]) < 1.0


def test_reverse_gives_reversed_list(tmp_path):
    path, _ = _scan_file(tmp_path, "spatial_4bend", "stl", seed=5)
    fwd = analyze_file(path)
    rev = analyze_file(path, reverse=True)
    expect = reverse_elements(fwd.elements)
    assert [e["kind"] for e in rev.elements] == [e["kind"] for e in expect]
    for m, t in zip(rev.elements, expect):
        assert m.get("axis") == t.get("axis")
        for key in ("length_mm", "angle_deg", "radius_mm", "twist_deg"):
            if key in t:
                assert m[key] == pytest.approx(t[key], abs=0.01), key
        if "rotation_deg" in t:
            assert abs(wrap_deg(m["rotation_deg"] - t["rotation_deg"])) < 0.05
    assert np.allclose(rev.centerline_mm[0], fwd.centerline_mm[-1], atol=0.01)
    assert np.allclose(rev.centerline_mm[-1], fwd.centerline_mm[0], atol=0.01)


@pytest.mark.parametrize("kind", ["pcd", "xyz", "obj", "ply_mesh", "stl_ascii"])
def test_other_formats(tmp_path, kind):
    els, wire = accuracy.CASES["paper_3x60"]
    mesh_kind = kind in ("obj", "ply_mesh", "stl_ascii")
    result = scanner.scan(
        _mesh("paper_3x60"),
        seed=2,
        sigma_mm=0.01,
        holes=4,
        random_pose=True,
        point_cloud=not mesh_kind,
        n_points=80_000,
    )
    suffix = {"ply_mesh": "ply", "stl_ascii": "stl"}.get(kind, kind)
    path = scanner.write_scan(result, tmp_path / f"part.{suffix}", ascii=kind == "stl_ascii")
    err = truth.compare(analyze_file(path), els, wire, result.pose)
    assert accuracy.within_bounds(err) == [], err


def test_to_dict_shape(tmp_path):
    path, _ = _scan_file(tmp_path, "torsion_90", "stl", seed=3)
    d = analyze_file(path).to_dict()
    assert set(d) >= {"file", "seconds", "wire", "centerline_mm", "elements"}
    assert set(d["wire"]) == {"width_mm", "height_mm", "edge_radius_mm"}
    cl = np.asarray(d["centerline_mm"])
    assert cl.ndim == 2 and cl.shape[1] == 3 and len(cl) > 100
    assert len(d["curvature_per_mm"]) == len(cl)
    # mirror-free section axes: the first bend curves toward +a_h (h) or +a_w (w)
    first = next(e for e in d["elements"] if e["kind"] == "B")
    comp = np.asarray(d[f"curvature_{first['axis']}_per_mm"])
    assert comp.max() > 0.1 and comp.max() > -comp.min()
    kinds = [e["kind"] for e in d["elements"]]
    assert kinds[0] == "S" and kinds[-1] == "S" and "T" in kinds
    for e in d["elements"]:
        need = {
            "S": {"length_mm"},
            "B": {"angle_deg", "radius_mm", "centerline_radius_mm", "axis", "rotation_deg"},
            "T": {"twist_deg", "length_mm"},
        }[e["kind"]]
        assert need <= set(e)


@pytest.mark.parametrize("name", ["spatial_4bend", "torsion_90"])
def test_clean_cad_mesh_is_nearly_exact(name):
    """The CAD reference (an ideal closed sweep, no noise) is analyzed the same way."""
    from geometry.analyze import analyze_mesh

    els, wire = accuracy.CASES[name]
    err = truth.compare(analyze_mesh(_mesh(name)), els, wire, None)
    assert err["kinds_ok"] and err["axes_ok"]
    assert err["angle_deg"] < 0.002 and err["radius_mm"] < 0.01 and err["length_mm"] < 0.05
    assert err["centerline_rms_mm"] < 0.002 and err["rotation_deg"] < 0.01


def test_straight_wire_is_one_straight(tmp_path):
    els = [{"kind": "S", "length_mm": 80.0}]
    wire = accuracy.PAPER_WIRE
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=60_000)
    result = scanner.scan(mesh, seed=4, sigma_mm=0.01, holes=3)
    a = analyze_file(scanner.write_scan(result, tmp_path / "straight.stl"))
    assert [e["kind"] for e in a.elements] == ["S"]
    assert a.elements[0]["length_mm"] == pytest.approx(80.0, abs=0.1)


def test_a_bend_seen_too_little_for_its_radius_keeps_its_angle_and_says_why_the_rest_is_null():
    """Below the radius' coverage a bend keeps its angle (its straights give it) and its radius,
    section and the lengths of the straights that end at its tangent points are None, each named
    with the figure rounded down (29.7 % is "29 % of its section seen", never "30 %"); at the line
    everything is measured; the input is not changed."""
    from geometry.analyze import MIN_RADIUS_COVERAGE, RADIUS_KEYS, SECTION_KEYS, _covered

    bend = {"kind": "B", "angle_deg": 60.0, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0}
    bend |= {"centerline_radius_mm": 5.2, "inner_width_mm": 4.6, "keystone_ratio": 1.02}
    elems = [
        {"kind": "S", "length_mm": 10.0},
        {**bend, "section_coverage": MIN_RADIUS_COVERAGE - 0.003},
        {"kind": "S", "length_mm": 20.0},
        {**bend, "section_coverage": MIN_RADIUS_COVERAGE},
        {"kind": "S", "length_mm": 30.0},
    ]
    before = [dict(e) for e in elems]
    out = _covered(elems)
    assert elems == before
    seen = out[1]
    reason = (
        "bend 1: 29 % of its section seen, 30 % needed for its radius, its section and the "
        "lengths of its straights"
    )
    assert seen["angle_deg"] == 60.0 and seen["axis"] == "h"
    assert all(seen[q] is None for q in RADIUS_KEYS + SECTION_KEYS)
    assert seen["unmeasured"] == [
        {"quantity": q, "reason": reason} for q in RADIUS_KEYS + SECTION_KEYS
    ]
    assert out[0]["length_mm"] is None and out[2]["length_mm"] is None
    assert out[2]["unmeasured"] == [{"quantity": "length_mm", "reason": reason}]
    assert out[3:] == elems[3:]  # at the line: measured


def test_a_bend_seen_enough_whose_radius_nothing_pins_has_no_radius_nor_lengths_beside_it():
    """A bend seen enough whose radius has an infinite standard error (its fillet flat in the
    radius, no face read) keeps its angle and section; its radius and the lengths of its
    straights are None, named with why; a finite one is measured."""
    from geometry.analyze import RADIUS_KEYS, UNPINNED, _covered

    bend = {"kind": "B", "angle_deg": 30.0, "radius_mm": 1.67, "axis": "w", "rotation_deg": 0.0}
    bend |= {"centerline_radius_mm": 4.0, "arc_length_mm": 2.1, "inner_width_mm": 2.4}
    bend |= {"section_coverage": 0.47, "radius_from": "centerline"}
    elems = [
        {"kind": "S", "length_mm": 10.0},
        {**bend, "radius_se_mm": 0.01},
        {"kind": "S", "length_mm": 20.0},
        {**bend, "radius_se_mm": math.inf},
        {"kind": "S", "length_mm": 30.0},
    ]
    out = _covered(elems)
    reason = f"bend 2: {UNPINNED}: its radius and the lengths of its straights not measured"
    assert out[:2] == elems[:2]
    assert all(out[3][q] is None for q in RADIUS_KEYS)
    assert out[3]["angle_deg"] == 30.0 and out[3]["inner_width_mm"] == 2.4
    assert out[3]["unmeasured"] == [{"quantity": q, "reason": reason} for q in RADIUS_KEYS]
    assert out[2]["length_mm"] is None and out[4]["length_mm"] is None
    assert out[4]["unmeasured"] == [{"quantity": "length_mm", "reason": reason}]


def test_a_bend_whose_radius_is_too_uncertain_has_no_radius_nor_lengths_beside_it():
    """A radius whose standard error is above MAX_RADIUS_SE_MM (its fillet unpinned, its one
    face's read from a short arc) is None with the figure, and so are the lengths beside it;
    one at the limit is measured."""
    from geometry.analyze import RADIUS_KEYS, _covered
    from geometry.face_radius import MAX_RADIUS_SE_MM

    bend = {"kind": "B", "angle_deg": 30.0, "radius_mm": 2.93, "axis": "w", "rotation_deg": 0.0}
    bend |= {"centerline_radius_mm": 5.3, "arc_length_mm": 2.8, "section_coverage": 0.34}
    elems = [
        {"kind": "S", "length_mm": 20.0},
        {**bend, "radius_se_mm": MAX_RADIUS_SE_MM},
        {"kind": "S", "length_mm": 40.0},
        {**bend, "radius_se_mm": 0.19},
        {"kind": "S", "length_mm": 30.0},
    ]
    out = _covered(elems)
    assert out[:2] == elems[:2]  # at the limit: measured
    reason = (
        f"bend 2: its radius' standard error is 0.19 mm, {MAX_RADIUS_SE_MM:.2f} mm at most: its "
        "radius and the lengths of its straights not measured"
    )
    assert all(out[3][q] is None for q in RADIUS_KEYS) and out[3]["angle_deg"] == 30.0
    assert out[3]["unmeasured"] == [{"quantity": q, "reason": reason} for q in RADIUS_KEYS]
    assert out[2]["length_mm"] is None and out[4]["length_mm"] is None

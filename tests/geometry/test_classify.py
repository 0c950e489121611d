"""The paper's element classes (its Fig. 3) for hand-picked elements, and the element table."""

from __future__ import annotations

import pytest

from geometry.classify import angle_class, classify, element_table

WIRE_MM = {"width_mm": 4.7, "height_mm": 2.56, "edge_radius_mm": 0.8}


def _bend(angle, radius, axis="h", rotation=0.0):
    return {
        "kind": "B",
        "angle_deg": angle,
        "radius_mm": radius,
        "axis": axis,
        "rotation_deg": rotation,
    }


@pytest.mark.parametrize(
    "angle, expect",
    [
        (30.0, "acute"),
        (89.4, "acute"),
        (89.6, "right"),
        (90.5, "right"),
        (91.0, "obtuse"),
        (179.6, "U"),
    ],
)
def test_angle_classes(angle, expect):
    assert angle_class(angle) == expect


def test_classes_of_straights_torsions_and_bends():
    assert classify({"kind": "S", "length_mm": 10.0}, WIRE_MM) == "S"
    assert classify({"kind": "T", "twist_deg": 90.0, "length_mm": 12.0}, WIRE_MM) == "T"
    # small below 2 x the extent in the bending plane: the height (2.56) for h, the width (4.7) for w
    assert classify(_bend(60.0, 5.0), WIRE_MM) == "B_h small R, acute"
    assert classify(_bend(90.0, 5.2), WIRE_MM) == "B_h large R, right"
    assert classify(_bend(120.0, 9.0, "w"), WIRE_MM) == "B_w small R, obtuse"
    assert classify(_bend(180.0, 9.5, "w"), WIRE_MM) == "B_w large R, U"
    assert classify(_bend(45.0, 3.0, rotation=-178.0), WIRE_MM) == "B_h small R, acute, R"
    assert classify(_bend(45.0, 3.0, rotation=170.0), WIRE_MM) == "B_h small R, acute"


def test_element_table_has_a_row_per_element():
    d = {
        "file": "part.stl",
        "seconds": 0.5,
        "wire": WIRE_MM,
        "elements": [
            {"kind": "S", "length_mm": 60.0},
            _bend(60.0, 4.0),
            {"kind": "T", "twist_deg": 90.0, "length_mm": 12.0},
        ],
    }
    lines = element_table(d).splitlines()
    assert lines[0].startswith("part.stl: wire 4.700 x 2.560 mm, edge radius 0.800 mm")
    assert "3 elements" in lines[0] and len(lines) == 2 + 3
    assert "B_h small R, acute" in lines[3] and "60.000" in lines[3] and "4.000" in lines[3]
    assert lines[4].split()[1] == "T" and "90.000" in lines[4]


def test_element_table_marks_what_the_scan_did_not_measure_and_says_why_once():
    reason = "bend 1: 28 % of its section seen, 30 % needed for its radius, ..."
    gap = [{"quantity": "length_mm", "reason": reason}]
    bend = _bend(60.0, None) | {
        "inner_width_mm": None,
        "unmeasured": [{"quantity": "radius_mm", "reason": reason}],
    }
    d = {
        "file": "part.stl",
        "seconds": 0.5,
        "wire": WIRE_MM,
        "elements": [
            {"kind": "S", "length_mm": None, "unmeasured": gap},
            bend,
            {"kind": "S", "length_mm": None, "unmeasured": gap},
        ],
    }
    lines = element_table(d).splitlines()
    assert len(lines) == 2 + 3 + 1 and lines[-1] == f"not measured: {reason}"
    assert lines[2].split() == ["0", "S", "-"]
    assert "B_h R not measured, acute" in lines[3] and "60.000" in lines[3]
    assert lines[3].split()[-4:] == ["60.000", "-", "0.00", "-"]  # angle, radius, rotation, inner

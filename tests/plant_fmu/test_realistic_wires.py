"""The realistic scanner's scans of the near-square 3.20 x 2.80 wire read with their elements and
axes right (issue 9): seen from above, such a section fits turned by a quarter as well as not,
and `make demo` once rejected a good part for it ("another part: BOP 3 axis w (design h)").

Truth: the bent elements the plant's realistic scanner (plant_fmu.scanning: sweep of the FE
keystone section, ray-cast views, seams, spikes) swept the part from; never the section fit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from geometry import accuracy, scanner, sweep
from geometry.analyze import Analysis, analyze_file
from geometry.elements import reverse_elements
from geometry.truth import centerline_rms_mm, polyline_distance_mm
from geometry.wire import scanned_wire
from plant_fmu import cell, scanning

#: the paper's second wire (demo: 3.20x2.80 r0.7), with its coating
WIRE = {"width_mm": 3.2, "height_mm": 2.8, "edge_radius_mm": 0.7, "coating_mm": 0.1}


def _bend(angle_deg: float, radius_mm: float, axis: str, rotation_deg: float) -> dict:
    return {
        "kind": "B",
        "angle_deg": angle_deg,
        "radius_mm": radius_mm,
        "axis": axis,
        "rotation_deg": rotation_deg,
    }


#: the paper's part as the demo's first runs bend it (springback left ~0.13 deg)
PAPER = [
    {"kind": "S", "length_mm": 60.0},
    _bend(59.87, 4.1, "h", 0.0),
    {"kind": "S", "length_mm": 25.0},
    _bend(59.87, 4.1, "h", 0.0),
    {"kind": "S", "length_mm": 25.0},
    _bend(59.87, 4.1, "h", 0.0),
    {"kind": "S", "length_mm": 60.0},
]
#: `make demo`'s run 1, part 4 on this wire as the plant bent it (virtual-cell.jsonl: the batch's
#: true wire 3.22 x 2.785, the FMU's final angles and radius) and scanned it (its scan seed);
#: within 3e-5 mm rms of the scan the demo once rejected, not the same to the bit (that run's
#: program came from the daemon's run-0 readings of the code then)
DEMO_WIRE = {"width_mm": 3.22, "height_mm": 2.785, "edge_radius_mm": 0.7, "coating_mm": 0.1}
DEMO_PART = [
    {"kind": "S", "length_mm": 60.0},
    _bend(59.87077155193533, 4.113412404070265, "h", 0.0),
    {"kind": "S", "length_mm": 25.0},
    _bend(59.86722029965133, 4.113412404070265, "h", 0.0),
    {"kind": "S", "length_mm": 25.0},
    _bend(59.86097386049082, 4.113412404070264, "h", 0.0),
    {"kind": "S", "length_mm": 60.0},
]
DEMO_SEED = 1985537898  # plant_fmu.cell.scan_seed(1, 1, 4): the second wire's cell, run 1, part 4
#: a 3-D part: bends in height and width direction, radii 2 to 8 mm
SPATIAL = [
    {"kind": "S", "length_mm": 50.0},
    _bend(59.87, 4.0, "h", 0.0),
    {"kind": "S", "length_mm": 20.0},
    _bend(74.87, 2.0, "w", 90.0),
    {"kind": "S", "length_mm": 25.0},
    _bend(44.87, 8.0, "h", -90.0),
    {"kind": "S", "length_mm": 20.0},
    _bend(29.87, 3.0, "w", 90.0),
    {"kind": "S", "length_mm": 40.0},
]


def _pattern(elements: list[dict]) -> list[str]:
    return [e["kind"] + e.get("axis", "") for e in elements]


@pytest.mark.parametrize(
    "part, wire, seed",
    [(DEMO_PART, DEMO_WIRE, DEMO_SEED), (PAPER, WIRE, 4), (SPATIAL, WIRE, 1), (SPATIAL, WIRE, 2)],
    ids=["paper-demo-run1-part4", "paper-4", "spatial-1", "spatial-2"],
)
def test_a_near_square_wire_reads_its_elements_and_axes(tmp_path, part, wire, seed):
    """Mesh scans of the realistic profile, analyzed with the nominal wire as the daemon does:
    the design's elements and bend axes (either direction of traversal), each bend within
    issue 9's 0.05 deg. The code before the course-based section angles misread the 3-D part's
    axes at both of these seeds."""
    a = _reads_its_angles(tmp_path, part, wire, WIRE, seed)
    assert a.to_dict()["wire_from_nominal"]  # seen from above: the table's side never seen


def _reads_its_angles(tmp_path, part: list[dict], wire: dict, nominal: dict, seed: int):
    """The realistic profile's mesh scan of part (bent elements; wire: the true one) analyzed
    with the nominal wire: the part's elements and bend axes (either direction of traversal),
    each bend within issue 9's 0.05 deg. Returns the analysis."""
    result, _ = scanning.scan_result(part, wire, seed=seed, name="realistic")
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=nominal)
    got = a.elements if _pattern(a.elements) == _pattern(part) else a.elements[::-1]
    assert _pattern(got) == _pattern(part), _pattern(a.elements)
    for m, d in zip(got, part):
        if d["kind"] == "B":
            assert abs(m["angle_deg"] - d["angle_deg"]) < 0.05, (m, d)
    return a


#: the paper's part on the 5.00 x 2.00 wire as `make demo` bent it in run 6, part 5 (the truth
#: record in virtual-cell.jsonl: the batch's true wire, the FMU's final angles and centerline
#: radius, the scan seed); its realistic scan sees the straights from above and aside, one flat
#: and one flank (an L), and was rejected ("bend 4: 16 % of its section seen, 30 % needed") or
#: read with a false bend: the first pass's boxes lay along the L's hypotenuse
WIDE_NOMINAL = {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1}
WIDE_WIRE = {"width_mm": 4.985, "height_mm": 2.018, "edge_radius_mm": 0.6, "coating_mm": 0.1}
WIDE_ANGLES_DEG = (60.161113629207634, 60.15738180753351, 60.15131751632155)
WIDE_RADIUS_MM = 5.215333938483181  # centerline
WIDE_SEED = 3987056843


def test_a_wide_wire_seen_from_one_side_reads_its_three_bends(tmp_path):
    """The demo's scan rebuilt bit for bit from its record (plant_fmu.cell: the bent elements,
    then the realistic scanner), analyzed with the design's wire as the daemon does: three
    B_h, each within issue 9's 0.05 deg and 0.1 mm of inner radius, the straights within 0.15 mm."""
    results = [{"final_angle_deg": a, "final_radius_mm": WIDE_RADIUS_MM} for a in WIDE_ANGLES_DEG]
    part = cell.bent_elements(PAPER, results, WIDE_WIRE)  # its angles and radii replaced
    data = cell.scan_bytes(part, WIDE_WIRE, seed=WIDE_SEED, profile="realistic")
    (tmp_path / "part.stl").write_bytes(data)
    a = analyze_file(tmp_path / "part.stl", wire=WIDE_NOMINAL)
    assert _pattern(a.elements) == _pattern(part), _pattern(a.elements)
    for m, d in zip(a.elements, part):  # the part is symmetric: either direction
        if d["kind"] == "B":
            assert abs(m["angle_deg"] - d["angle_deg"]) < 0.05, (m, d)
            assert abs(m["radius_mm"] - d["radius_mm"]) < 0.1, (m, d)
        else:
            assert abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)


#: loop scans of the realistic world read with a false bend (branch ctl3's loops, seed 0;
#: the truth records in virtual-cell.jsonl: the batch's true wire, the FMU's final angles and
#: centerline radii, the scan seed): the 5.00 x 2.00 paper part's bend 2 split into 5.9 and
#: 60.0 deg with a straight of -0.8 mm between them, a 3-D part with a 1.8 deg "bend" of
#: inner radius -0.43 mm in its first 20 mm straight (which read bend 2 2 deg off), and one
#: whose bend 1 read as 7.1 and 53.1 deg with 3.2 mm between them
LOOP_PAPER_WIRE = {"width_mm": 4.985, "height_mm": 2.018, "edge_radius_mm": 0.6, "coating_mm": 0.1}
LOOP_SPATIAL_WIRE = {"width_mm": 4.52, "height_mm": 2.345, "edge_radius_mm": 0.7, "coating_mm": 0.1}
SPATIAL_DESIGN, SPATIAL_NOMINAL = accuracy.CASES["spatial_4bend"]  # the 3-D part
PAPER_DESIGN, PAPER_NOMINAL = accuracy.CASES["paper_3x60"]  # the paper's part, 4.50 x 2.36
LOOP_SPLIT = (  # its true wire, final angles and centerline radii
    {"width_mm": 4.485, "height_mm": 2.378, "edge_radius_mm": 0.7, "coating_mm": 0.1},
    (60.18528556497522, 75.25158447307702, 45.199665342575734, 30.17702913928618),
    (5.39003986146344, 4.389902489228664, 9.550321212175168, 5.409611215181418),
)
LOOP_SCANS = {
    "spatial-identify-run6-part4": (SPATIAL_DESIGN, SPATIAL_NOMINAL, *LOOP_SPLIT, 2825519065),
    "paper-5.00x2.00-run6-part4": (
        PAPER,
        WIDE_NOMINAL,
        LOOP_PAPER_WIRE,
        (60.15511700608535, 60.15083356610533, 60.1453223890599),
        (5.216130438513032,) * 3,
        3874178897,
    ),
    "spatial-run2-part3": (
        SPATIAL_DESIGN,
        SPATIAL_NOMINAL,
        LOOP_SPATIAL_WIRE,
        (59.9968433247657, 75.01208884707451, 44.99144587780125, 30.017028817484206),
        (5.3863508016207575, 4.413241674750827, 9.5678617746916, 5.435292350799088),
        1907602044,
    ),
}


@pytest.mark.parametrize("name", sorted(LOOP_SCANS))
def test_a_loop_scan_once_read_with_a_false_bend_reads_its_design(tmp_path, name):
    """The loop's scan rebuilt bit for bit from its record, analyzed with the design's wire as
    the daemon does: the design's elements and axes, each bend within issue 9's 0.05 deg, the
    straights within 0.15 mm."""
    _reads_its_design(tmp_path, *LOOP_SCANS[name])


#: loop scans of the realistic world rejected by the coverage contract (branch ctl3's loops,
#: seeds 10 and 20; the truth records as above): the box passes took cuts that see one face's
#: strip for boxes, whose centers sit on that face, and laid the course 1.5 to 1.7 mm off
#: through the bend ("bend 3: 5 % of its section seen", "bend 2: 3 % of its section seen");
#: both from one batch's wire (its height as the record has it: the bytes differ with 2.345)
LOOP_STRIP_WIRE = {**LOOP_SPATIAL_WIRE, "height_mm": 2.3449999999999998}
LOOP_STRIP_SCANS = {
    "paper-4.50x2.36-run4-part4": (
        PAPER_DESIGN,
        PAPER_NOMINAL,
        LOOP_STRIP_WIRE,
        (60.01695353012427, 60.01142260107025, 60.007162075503324),
        (5.384797462798885, 5.384797462798885, 5.384797462798884),
        3381259175,
    ),
    "spatial-run4-part4": (
        SPATIAL_DESIGN,
        SPATIAL_NOMINAL,
        LOOP_STRIP_WIRE,
        (59.9785011220402, 74.97435375375156, 44.98082384850802, 29.976827331848842),
        (5.386670987447514, 4.413390516778714, 9.568697881700983, 5.435503083826296),
        3823957254,
    ),
}


@pytest.mark.parametrize("name", sorted(LOOP_STRIP_SCANS))
def test_a_loop_scan_once_rejected_for_a_strip_reads_its_design(tmp_path, name):
    """The same for loop scans whose bend lost its sections to a face's strip in the box
    passes: the design's elements and axes, the angles and straights within issue 9's bounds."""
    _reads_its_design(tmp_path, *LOOP_STRIP_SCANS[name])


#: loop scans of the realistic world rejected by the coverage contract (branch ctl3's loops,
#: seed 10: "bend 2: 22 % of its section seen", "bend 1: 25 %"): where traced (the 3-D part),
#: a section pass left a tight bend's 9 mm gap of invalid cuts on the box passes' course, 0.7
#: to 0.9 mm off the wire, and no later pass found it
LOOP_GAP_SCANS = {
    "spatial-run5-part3": (
        SPATIAL_DESIGN,
        SPATIAL_NOMINAL,
        LOOP_STRIP_WIRE,
        (60.02803615301186, 75.01602789867708, 45.01827436968865, 30.007074735885304),
        (5.383587753773078, 4.411957035380678, 9.560647844488749, 5.433473593786717),
        1504900000,
    ),
    "paper-5.00x2.00-run2-part4": (
        PAPER_DESIGN,
        WIDE_NOMINAL,
        {**LOOP_PAPER_WIRE, "width_mm": 5.02, "height_mm": 1.985},
        (60.03071312326106, 60.02660153396569, 60.02093835904284),
        (5.209844336204094, 5.209844336204094, 5.209844336204093),
        206067936,
    ),
}


@pytest.mark.parametrize("name", sorted(LOOP_GAP_SCANS))
def test_a_loop_scan_once_rejected_for_a_long_gap_reads_its_design(tmp_path, name):
    """The same for loop scans whose bend's gap of invalid cuts kept a course off the wire:
    the design's elements and axes, the angles and straights within issue 9's bounds."""
    _reads_its_design(tmp_path, *LOOP_GAP_SCANS[name])


def _reads_its_design(tmp_path, design, nominal, wire, angles, radii, seed) -> None:
    """The part bent with these final angles and centerline radii on this true wire, scanned
    by the realistic scanner with this seed and analyzed with the nominal wire, reads the
    design's elements and axes (either direction), bends within 0.05 deg, straights 0.15 mm."""
    results = [{"final_angle_deg": a, "final_radius_mm": r} for a, r in zip(angles, radii)]
    part = cell.bent_elements(design, results, wire)
    (tmp_path / "part.stl").write_bytes(cell.scan_bytes(part, wire, seed=seed, profile="realistic"))
    a = analyze_file(tmp_path / "part.stl", wire=nominal)
    got = a.elements if _pattern(a.elements) == _pattern(part) else a.elements[::-1]
    assert _pattern(got) == _pattern(part), _pattern(a.elements)
    for m, d in zip(got, part):
        if d["kind"] == "B":
            assert abs(m["angle_deg"] - d["angle_deg"]) < 0.05, (m, d)
        else:
            assert abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)


#: good loop scans the coverage contract rejected whole for one bend seen too little for its
#: radius (benchmarks/data/loop_rejects: the design, the virtual cell's truth record and the
#: daemon's reason) and still seen so: a 3-D part's bend 4 at 28 %, twice. (Two more, a 3-D
#: part's bend 2 at 25 % and the demo's 5.00 x 2.00 paper part's bend 2 at 28 %, read whole since
#: the spikes are dropped before the box passes: the sweep over the records says so.)
REJECTS = Path(__file__).resolve().parents[2] / "benchmarks" / "data" / "loop_rejects"
RADIUS_REJECTS = [
    "ctl3-loop-seed0-dewma-identify-spatial-p_run-7_4",
    "ctl3-loop-seed0-spatial-p_run-7_4",
]


@pytest.mark.parametrize("name", RADIUS_REJECTS)
def test_a_loop_scan_once_rejected_for_a_bend_s_radius_reads_its_angles_and_nulls_its_radius(
    tmp_path, name
):
    """The scan rebuilt bit for bit from its record, analyzed with the design's wire as the
    daemon does: every angle within issue 9's 0.05 deg; the bend the contract once rejected it
    for has its radius and section None, named with the reason it was rejected for ("bend 2:
    28 % of its section seen, 30 % needed" + " for its radius, its section and the lengths of
    its straights"), and so have the lengths of its two straights; every other bend's radius
    and straight is a number."""
    design = json.loads((REJECTS / f"{name}.design.json").read_text())
    record = json.loads((REJECTS / f"{name}.truth.json").read_text())[0]
    old = json.loads((REJECTS / f"{name}.error.json").read_text())["reason"].split(": ", 1)[1]
    results = [
        {"final_angle_deg": a, "final_radius_mm": r}
        for a, r in zip(record["final_angle_deg"], record["final_radius_mm"])
    ]
    part = cell.bent_elements(design["elements"], results, record["wire"])
    scan = cell.scan_bytes(part, record["wire"], seed=int(record["scan_seed"]), profile="realistic")
    (tmp_path / "part.stl").write_bytes(scan)
    a = analyze_file(tmp_path / "part.stl", wire=design["wire"])
    forward = _pattern(a.elements) == _pattern(part)
    got = a.elements if forward else reverse_elements(a.elements)
    assert _pattern(got) == _pattern(part), _pattern(a.elements)
    for m, d in zip(got, part):
        if d["kind"] == "B":
            assert abs(m["angle_deg"] - d["angle_deg"]) < 0.05, (m, d)
    unmeasured = [b for b in a.bends if b["radius_mm"] is None]
    assert len(unmeasured) == 1
    (bend,) = unmeasured
    reasons = {u["reason"] for u in bend["unmeasured"]}
    assert reasons == {f"{old} for its radius, its section and the lengths of its straights"}
    assert bend["inner_width_mm"] is None and bend["centerline_radius_mm"] is None
    i = a.elements.index(bend)
    assert a.elements[i - 1]["length_mm"] is None and a.elements[i + 1]["length_mm"] is None
    others = [e for j, e in enumerate(a.elements) if abs(j - i) > 1]
    assert all(e.get("radius_mm", e.get("length_mm")) is not None for e in others)


#: the demo's good 3.20 x 2.80 paper part once read S-B-S-B-S-B-S-T-S (benchmarks/data/
#: loop_rejects): in its last leg two consecutive stations of the final pass fitted the
#: near-square section a quarter turn off each way, and the angles unwrapped mod 180 deg read
#: that as a half turn of torsion over 3.5 mm (see geometry.bend_axes.continuous_angles)
QUARTER_REJECTS = ["demo-3.20x2.80-paper-3x60_run-3_4"]


@pytest.mark.parametrize("name", QUARTER_REJECTS)
def test_a_near_square_scan_once_read_with_a_false_torsion_reads_its_design(tmp_path, name):
    """The scan rebuilt bit for bit from its record, analyzed with the design's wire as the
    daemon does: the design's elements and axes, bends within 0.05 deg, straights 0.15 mm."""
    design = json.loads((REJECTS / f"{name}.design.json").read_text())
    record = json.loads((REJECTS / f"{name}.truth.json").read_text())[0]
    _reads_its_design(
        tmp_path,
        design["elements"],
        design["wire"],
        record["wire"],
        record["final_angle_deg"],
        record["final_radius_mm"],
        int(record["scan_seed"]),
    )


#: the 3-D part on the 5.00 x 2.00 wire, realistic scan seed 412 (benchmarks/geometry_sweep.py's
#: worst 3-D angle in 30 seeds): the top flat of the 20 mm straight after bend 3 passes from
#: one view to another 5 mm along it, its centers step 0.019 mm at the registration seam, and
#: bend 3 read 0.073 deg off
SEAM_WIRE = {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1}


def test_a_registration_seam_along_a_straight_does_not_tilt_its_bends(tmp_path):
    """The realistic scan, analyzed with the nominal wire: the design's elements and axes, each
    bend within issue 9's 0.05 deg."""
    _reads_its_angles(tmp_path, SPATIAL_DESIGN, SEAM_WIRE, SEAM_WIRE, 412)


#: the torsion part's wires (conductor sizes, edge radius, coating), mm
TORSION_WIRES = {
    "4.50x2.36": accuracy.PAPER_WIRE,
    "3.20x2.80": WIRE,
    "5.00x2.00": {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1},
    "3.00x2.80": {"width_mm": 3.0, "height_mm": 2.8, "edge_radius_mm": 0.7, "coating_mm": 0.1},
}


def _torsion_scan(tmp_path, wire_name: str, seed: int) -> tuple[Analysis, np.ndarray]:
    """The torsion part (a 90 deg torsion between two bends) on the wire, realistic scan seed,
    analyzed with the nominal wire: the analysis and the scan's pose (4, 4)."""
    design, _ = accuracy.CASES["torsion_90"]
    wire = TORSION_WIRES[wire_name]
    result, _ = scanning.scan_result(design, wire, seed=seed, name="realistic")
    return analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=wire), result.pose


def _torsion_part(tmp_path, wire_name: str, seed: int) -> tuple[list[dict], list[dict]]:
    """The torsion part's measured elements (:func:`_torsion_scan`) and the design in their
    direction, the pattern (kinds and axes) checked."""
    design, _ = accuracy.CASES["torsion_90"]
    a, _ = _torsion_scan(tmp_path, wire_name, seed)
    truth = reverse_elements(design) if _pattern(a.elements)[1] == "Bw" else design
    assert _pattern(a.elements) == _pattern(truth), _pattern(a.elements)
    return a.elements, truth


@pytest.mark.parametrize(
    "wire_name, seed",
    [
        ("4.50x2.36", 2),
        ("4.50x2.36", 4),
        ("3.20x2.80", 0),
        ("3.20x2.80", 7),
        ("3.20x2.80", 13),
        ("5.00x2.00", 1),
    ],
)
def test_a_torsion_unseen_in_part_reads_its_length_and_both_its_straights(
    tmp_path, wire_name, seed
):
    """The torsion part, realistic scans whose three views see nothing of the section over part
    of the torsion: 4.50 x 2.36 seeds 2 and 4 over 9 mm of it (seed 4: of the torsion and the
    straight after it; seed 2 once read S-B-S-T-B-S, seed 4 S-B-S-B-S), 3.20 x 2.80 seed 0 over
    its last 3 mm (its length read 3.7 mm long, the straight before it 2.8 mm short: a rate
    threshold ended the ramp in the gap), 5.00 x 2.00 seed 1 over its middle 7 mm (read 1.7 mm
    short), 3.20 x 2.80 seeds 7 and 13 over a few mm, past which the near-square section was
    fitted a quarter off (read with no torsion). Read: the design's elements and axes, the
    torsion within issue 9's 1 deg of twist, its length and the straights within issue 9's 0.15
    mm (the ramp's line through what the scan saw of it, on both sides of the gap)."""
    measured, truth = _torsion_part(tmp_path, wire_name, seed)
    for m, d in zip(measured, truth):
        if d["kind"] == "T":
            assert abs(m["twist_deg"] - d["twist_deg"]) < 1.0, (m, d)
            assert m["length_se_mm"] < 0.15, m
        if d["kind"] != "B":
            assert abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)


@pytest.mark.parametrize("seed", [6, 9])
def test_a_near_square_torsion_reads_its_length_and_its_straights(tmp_path, seed):
    """The torsion part on the 3.00 x 2.80 wire, realistic scans seeds 6 and 9 (seed 9: no view
    sees the section over the 2.5 mm before the ramp). The centerline's samples once took the
    width axis of their nearest station, half a spacing's twist (0.9 deg) ahead over one half
    of the ramp and behind over the other, and read the torsion 0.45 and 0.31 mm long, its
    straights up to 0.23 and 0.16 mm short: the axes interpolated between the stations, the
    torsion's length and its straights within issue 9's 0.15 mm, its twist within 1 deg."""
    measured, truth = _torsion_part(tmp_path, "3.00x2.80", seed)
    k = next(i for i, d in enumerate(truth) if d["kind"] == "T")
    assert abs(measured[k]["twist_deg"] - truth[k]["twist_deg"]) < 1.0, measured[k]
    for m, d in zip(measured[k - 1 : k + 2], truth[k - 1 : k + 2]):
        assert abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)


@pytest.mark.parametrize(
    "wire_name, seed", [("4.50x2.36", 0), ("5.00x2.00", 15), ("5.00x2.00", 16)]
)
def test_a_torsion_whose_end_the_scan_never_sees_has_that_length_not_measured(
    tmp_path, wire_name, seed
):
    """The torsion part, realistic scans that see little of one end of the torsion's ramp: on
    the paper's wire, seed 0, the views see 3.3 mm of the torsion's 12, then nothing until past
    its end (a 9 mm gap; the code before read the torsion 0.8 mm long); on 5.00 x 2.00 seeds 15
    and 16, 1.5 and 1 mm of it either side of a 9.5 and a 12.5 mm gap (the code before read no
    torsion: the 75 and 83 deg the section turned in the gap taken out as a quarter turn). The
    slope of what was seen pins that end to 0.4 mm or worse: the torsion's length and the
    straight's that ends there are None, named with the figure; the straight at its seen end
    within issue 9's 0.15 mm, the twist within its 1 deg."""
    measured, truth = _torsion_part(tmp_path, wire_name, seed)
    k = next(i for i, d in enumerate(truth) if d["kind"] == "T")
    assert abs(measured[k]["twist_deg"] - truth[k]["twist_deg"]) < 1.0, measured[k]
    unseen = [i for i in (k - 1, k, k + 1) if measured[i]["length_mm"] is None]
    assert k in unseen and len(unseen) == 2, measured[k - 1 : k + 2]
    for i in unseen:
        (gap,) = measured[i]["unmeasured"]
        assert gap["quantity"] == "length_mm" and "standard error" in gap["reason"], gap
    (seen,) = {k - 1, k + 1} - set(unseen)
    assert abs(measured[seen]["length_mm"] - truth[seen]["length_mm"]) < 0.15, measured[seen]


@pytest.mark.parametrize(
    "wire_name, seed",
    [("3.20x2.80", 7), ("3.20x2.80", 13), ("3.20x2.80", 17), ("3.00x2.80", 10), ("3.00x2.80", 12)],
)
def test_a_near_square_torsion_part_s_centerline_lies_on_its_mid_lines(tmp_path, wire_name, seed):
    """The torsion part on near-square wires (aspect 1.14 and, 3.00 x 2.80, 1.07), realistic
    scans in which the first section pass fitted a stretch of stations a quarter off, each
    seeing one face of the pair across its view and moving it in by the wrong half size: the
    centers there lay hw - hh (0.2 and 0.1 mm) off, and the centerline read 0.053, 0.113, 0.065
    and 0.060 mm rms (3.00 x 2.80 seed 12: rejected, a straight with one section). The pairs
    those stations see whole measure the other half size, and they start the next pass a
    quarter turned: the centerline within issue 9's 0.03 mm rms of the mid-height, mid-width
    line."""
    design, _ = accuracy.CASES["torsion_90"]
    wire = TORSION_WIRES[wire_name]
    result, _ = scanning.scan_result(design, wire, seed=seed, name="realistic")
    a = analyze_file(scanner.write_scan(result, tmp_path / "part.stl"), wire=wire)
    rms = centerline_rms_mm(a.centerline_mm, design, scanned_wire(wire), result.pose)
    assert rms < 0.03, rms


def test_a_straight_no_view_sees_for_9_mm_keeps_its_centerline_on_the_wire(tmp_path):
    """The torsion part on 5.00 x 2.00, realistic scan seed 15: no view sees the section over
    9.5 mm of the torsion (a straight centerline). The spline through the kept centers alone
    carried the noisy curvature of the gap's ends across it, 0.51 mm off the wire (centerline
    RMS 0.096 mm); bridged by a cubic tangent to the lines either side, the centerline is within
    issue 9's 0.03 mm RMS of the design's mid-height, mid-width line, nowhere 0.1 mm off it."""
    a, pose = _torsion_scan(tmp_path, "5.00x2.00", 15)
    design, _ = accuracy.CASES["torsion_90"]
    line = sweep.centerline(design, scanned_wire(TORSION_WIRES["5.00x2.00"]), step_mm=0.05)
    truth = line.points_mm @ pose[:3, :3].T + pose[:3, 3]
    off_mm = polyline_distance_mm(a.centerline_mm, truth)
    assert float(np.sqrt(np.mean(off_mm**2))) < 0.03, float(np.sqrt(np.mean(off_mm**2)))
    assert off_mm.max() < 0.1, off_mm.max()


def test_spikes_on_an_end_face_do_not_lengthen_its_leg(tmp_path):
    """The torsion part on 5.00 x 2.00, realistic scan seed 4: four spikes on the last leg's end
    face spread its samples over a fifth of the lateral cells, so the end read on a spike's
    flank, the leg 0.27 mm long. Every straight within issue 9's 0.15 mm."""
    measured, truth = _torsion_part(tmp_path, "5.00x2.00", 4)
    for m, d in zip(measured, truth):
        if d["kind"] == "S":
            assert abs(m["length_mm"] - d["length_mm"]) < 0.15, (m, d)

"""The virtual cell's pure pieces: batch changes, the bent part's elements, programs, writing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from plant_fmu.cell import (
    BatchChange,
    bent_elements,
    machine_operations,
    parse_batch_change,
    part_index,
    read_program,
    scan_seed,
    wire_for_run,
    write_progressively,
)
from plant_fmu.errors import PlantError

BASE = {
    "width_mm": 4.5,
    "height_mm": 2.36,
    "edge_radius_mm": 0.7,
    "coating_mm": 0.1,
    "youngs_modulus_gpa": 88.0,
    "swift_k_mpa": 441.0,
    "swift_eps0": 0.002,
    "swift_n": 0.33,
}


def test_batch_change_parses_and_applies_from_its_run_on():
    change = parse_batch_change("2:youngs_modulus_gpa=96,swift_k_mpa=470,width_mm=4.53")
    assert change == BatchChange(
        2, {"youngs_modulus_gpa": 96.0, "swift_k_mpa": 470.0, "width_mm": 4.53}
    )
    later = parse_batch_change("4:swift_k_mpa=400")
    assert wire_for_run(BASE, [later, change], 1) == BASE
    run2 = wire_for_run(BASE, [later, change], 2)
    assert run2["youngs_modulus_gpa"] == 96.0 and run2["width_mm"] == 4.53
    assert run2["height_mm"] == 2.36
    run5 = wire_for_run(BASE, [later, change], 5)
    assert run5["swift_k_mpa"] == 400.0 and run5["youngs_modulus_gpa"] == 96.0


@pytest.mark.parametrize(
    "text",
    ["2", "x:width_mm=4", "2:width=4", "2:width_mm=abc", "2:width_mm=-1", "-1:width_mm=4", "2:"],
)
def test_bad_batch_change_is_one_line_plant_error(text):
    with pytest.raises(PlantError) as info:
        parse_batch_change(text)
    assert "\n" not in str(info.value) and text in str(info.value)


def test_edge_radius_too_big_for_changed_section_is_refused():
    with pytest.raises(PlantError, match="edge_radius_mm"):
        wire_for_run(BASE, [parse_batch_change("1:height_mm=1.3")], 1)


def test_bent_elements_take_fmu_angle_and_scanned_inner_radius():
    elements = [
        {"kind": "S", "length_mm": 50.0},
        {"kind": "B", "angle_deg": 60.0, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
        {"kind": "T", "twist_deg": 90.0, "length_mm": 10.0},
        {"kind": "B", "angle_deg": 75.0, "radius_mm": 2.0, "axis": "w", "rotation_deg": 90.0},
        {"kind": "S", "length_mm": 40.0},
    ]
    results = [
        {"final_angle_deg": 59.2, "final_radius_mm": 5.35},
        {"final_angle_deg": 73.9, "final_radius_mm": 4.60},
    ]
    out = bent_elements(elements, results, BASE)
    # scanned extent in the bending plane: height + 2 coating (h), width + 2 coating (w)
    assert out[1]["angle_deg"] == 59.2
    assert out[1]["radius_mm"] == pytest.approx(5.35 - (2.36 + 0.2) / 2)
    assert out[3]["angle_deg"] == 73.9
    assert out[3]["radius_mm"] == pytest.approx(4.60 - (4.5 + 0.2) / 2)
    assert out[0] == elements[0] and out[2] == elements[2] and out[4] == elements[4]
    assert elements[1]["angle_deg"] == 60.0  # the design is not touched
    with pytest.raises(PlantError):
        bent_elements(elements, results[:1], BASE)


def test_seeds_and_part_indices_are_distinct_per_run_and_part():
    pairs = [(run, part) for run in range(5) for part in range(8)]
    assert len({scan_seed(0, r, p) for r, p in pairs}) == len(pairs)
    assert len({part_index(r, p) for r, p in pairs}) == len(pairs)
    assert scan_seed(0, 1, 2) == scan_seed(0, 1, 2) != scan_seed(1, 1, 2)


def test_read_program_tolerates_missing_and_partial_files(tmp_path):
    path = tmp_path / "next.json"
    assert read_program(path) is None
    doc = {
        "run": 3,
        "operations": [
            {
                "feed_mm": 60,
                "rotation_deg": 0,
                "axis": "h",
                "die_radius_mm": 4,
                "bend_deg": 61.5,
                "extra": 1,
            }
        ],
    }
    text = json.dumps(doc)
    path.write_text(text[: len(text) // 2])
    assert read_program(path) is None
    path.write_text(text)
    program = read_program(path)
    assert program["run"] == 3
    assert machine_operations(program) == [
        {"feed_mm": 60, "rotation_deg": 0, "axis": "h", "die_radius_mm": 4, "bend_deg": 61.5}
    ]
    del doc["operations"][0]["bend_deg"]
    with pytest.raises(PlantError, match="bend_deg"):
        machine_operations(doc)


def test_write_progressively_writes_all_bytes_in_chunks(tmp_path):
    data = bytes(range(256)) * 41
    path = tmp_path / "p_run-0_0.stl"
    write_progressively(path, data, chunks=5, delay_s=0.0)
    assert path.read_bytes() == data


def test_a_bad_scan_shows_one_bend_off_and_the_truth_keeps_what_was_bent():
    from plant_fmu.cell import scanned_elements
    from plant_fmu.truth import truth_record
    from plant_fmu.world import PartPlan

    elements = [
        {"kind": "S", "length_mm": 50.0},
        {"kind": "B", "angle_deg": 59.2, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
        {"kind": "S", "length_mm": 20.0},
        {"kind": "B", "angle_deg": 44.3, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
        {"kind": "S", "length_mm": 40.0},
    ]
    shown = scanned_elements(elements, (0.0, 3.0))
    assert [e.get("angle_deg") for e in shown] == [None, 59.2, None, 47.3, None]
    assert elements[3]["angle_deg"] == 44.3  # the bent part is not touched
    design = [dict(e) for e in elements]
    design[1]["angle_deg"], design[3]["angle_deg"] = 60.0, 45.0
    plan = PartPlan(3, 2, 1, dict(BASE), 20, (0.8, 0.0), (0.0, 3.0))
    results = [
        {
            "final_angle_deg": 59.2,
            "final_radius_mm": 5.3,
            "springback_deg": 1.9,
            "loaded_angle_deg": 60.3,
        },
        {
            "final_angle_deg": 44.3,
            "final_radius_mm": 5.3,
            "springback_deg": 1.5,
            "loaded_angle_deg": 45.4,
        },
    ]
    program = {"run": 3, "operations": [{"bend_deg": 61.1}, {"bend_deg": 45.8}]}
    record = truth_record(design, program, plan, results, "realistic", 99)
    assert record["deviation_deg"] == pytest.approx([-0.8, -0.7])  # as bent, not as scanned
    assert record["misload_deg"] == [0.8, 0.0] and record["scan_error_deg"] == [0.0, 3.0]
    assert (record["world"], record["batch"], record["parts_bent"]) == ("realistic", 1, 20)


def test_a_part_made_right_is_the_same_part_without_the_worlds_events(tmp_path, fmu_path):
    """make_part(clean=True): same scatter, wear and scan pose, no misload and no scan error."""
    from hairpin_watch.demo import PAPER_DESIGN
    from hairpin_watch.design import load_design
    from hairpin_watch.program import operations
    from plant_fmu.cell import VirtualCell
    from plant_fmu.world import parse_world

    world = parse_world(
        "[[event]]\nkind = 'misload'\nrun = 1\npart = 2\nbend = 1\nangle_deg = 0.8\n"
        "[[event]]\nkind = 'bad-scan'\nrun = 1\npart = 2\nbend = 0\nangle_deg = 3.0\n",
        "events.toml",
    )
    design = load_design(PAPER_DESIGN)
    program = {"run": 1, "operations": operations(design, [61.9, 61.9, 61.9])}
    cell = VirtualCell(
        tmp_path,
        design.elements,
        {**design.wire, **design.material},
        world=world,
        fmu_path=fmu_path,
    )
    with cell:
        data, made = cell.make_part(program, 2)
        right_data, right = cell.make_part(program, 2, clean=True)
    assert made["misload_deg"] == [0.0, 0.8, 0.0] and right["misload_deg"] == [0.0, 0.0, 0.0]
    assert right["scan_error_deg"] == [0.0, 0.0, 0.0] and right["scan_seed"] == made["scan_seed"]
    lost = np.array(right["final_angle_deg"]) - np.array(made["final_angle_deg"])
    assert lost[0] == lost[2] == 0.0 and 0.75 < lost[1] < 0.8  # the misload's arc, sprung back
    assert data != right_data


def test_the_cell_bends_one_more_part_for_each_scan_the_daemon_rejects(tmp_path, fmu_path):
    """A scan moved to rejected/ (the daemon's NAME.error.json beside it) is answered once with
    the next part of the run, logged with the daemon's reason; too many in one run is an error."""
    from hairpin_watch.demo import PAPER_DESIGN
    from hairpin_watch.design import load_design
    from hairpin_watch.program import operations
    from plant_fmu.cell import MAX_REPLACED, VirtualCell
    from plant_fmu.errors import PlantError
    from plant_fmu.truth import read_truth

    design = load_design(PAPER_DESIGN)
    program = {"run": 0, "operations": operations(design, [61.9, 61.9, 61.9])}
    lines: list[str] = []
    cell = VirtualCell(
        tmp_path,
        design.elements,
        {**design.wire, **design.material},
        parts_per_run=2,
        scanner_profile="ideal",
        fmu_path=fmu_path,
        chunk_delay_s=0.0,
        log=lines.append,
    )
    rejected = tmp_path / "rejected"
    with cell:
        records = cell.make_run(program)
        assert cell.replace_rejected() == 0  # nothing rejected yet
        rejected.mkdir()
        (rejected / f"{records[1]['file']}.error.json").write_text(
            json.dumps({"reason": "bend 2: 16 % of its section seen, 30 % needed"})
        )
        assert cell.replace_rejected() == 1
        assert cell.replace_rejected() == 0  # answered once
        assert [r["part"] for r in read_truth(tmp_path)] == [0, 1, 2]
        assert (tmp_path / "inbox" / cell.file_name(0, 2)).exists()
        assert "rejected part_run-0_1.stl (bend 2: 16 % of its section seen" in lines[-1]
        with pytest.raises(PlantError, match=f"more than {MAX_REPLACED} scans rejected"):
            for _ in range(MAX_REPLACED + 1):
                newest = cell.file_name(0, max(r["part"] for r in records))
                (rejected / f"{newest}.error.json").write_text("{}")
                cell.replace_rejected()


def test_a_part_sequence_replaces_each_part_types_rejected_scans(tmp_path, fmu_path):
    """Several part types on one machine: a scan of type A's run that the daemon rejects is
    answered, while A waits for its next program, with one more part of A's run (A's name and
    run, the next part number); B's run is not touched."""
    from hairpin_watch.demo import PAPER_DESIGN
    from hairpin_watch.design import load_design
    from hairpin_watch.program import operations
    from plant_fmu.cell import VirtualCell
    from plant_fmu.sequence import PartSequence
    from plant_fmu.truth import read_truth

    design = load_design(PAPER_DESIGN)
    lines: list[str] = []
    inbox, rejected = tmp_path / "inbox", tmp_path / "rejected"

    def source(name: str):
        """Run 0's program until the replacement for A's rejected part 1 is in the inbox."""

        def program():
            run = 1 if (inbox / "A_run-0_2.stl").exists() else 0
            return {"run": run, "operations": operations(design, [61.9, 61.9, 61.9])}

        return program

    cells = [
        VirtualCell(
            tmp_path,
            design.elements,
            {**design.wire, **design.material},
            parts_per_run=2,
            part_name=name,
            scanner_profile="ideal",
            fmu_path=fmu_path,
            chunk_delay_s=0.0,
            poll_s=0.01,
            log=lines.append,
            program_source=source(name),
        )
        for name in ("A", "B")
    ]
    with PartSequence(cells, [0, 0, 1], log=lines.append) as seq:
        assert seq.step(0) and seq.step(0)  # A's run 0: parts 0 and 1
        rejected.mkdir()
        (rejected / "A_run-0_1.stl.error.json").write_text(json.dumps({"reason": "no wire"}))
        assert seq.step(1)  # B's part 0: B's run is open, nothing of it rejected
        assert seq.step(0, timeout_s=60.0)  # A waits for run 1, replacing part 1 meanwhile
    made = [(r["design"], r["run"], r["part"]) for r in read_truth(tmp_path)]
    assert made == [("A", 0, 0), ("A", 0, 1), ("B", 0, 0), ("A", 0, 2), ("A", 1, 0)]
    assert any("rejected A_run-0_1.stl (no wire); part 2 bent to replace it" in s for s in lines)

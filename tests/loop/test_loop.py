"""The closed loop in the realistic world, FMU in the loop: a real daemon process and a real
virtual-cell process on a temporary cell folder, the paper's part, one wire, with the defaults a
new cell gets (the Kalman law, six parts per run).

The world is samples/worlds/realistic.toml with its batch change moved to run 5 and its random
misloads and bad scans replaced by one of each at a fixed part, so that this small case holds
each kind of event. Truth is what the FMU really bent (the cell's ``virtual-cell.jsonl``); the
bounds are issue 10's (benchmarks/loop.py prints them for 12 runs, 3 wires and the 3-D part)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from maderight import event_lines, moves

from hairpin_watch import demo
from hairpin_watch.demoreport import truth_by_run
from hairpin_watch.design import load_design
from hairpin_watch.journal import Journal
from plant_fmu.truth import read_truth
from plant_fmu.world import WORLDS_DIR

RUNS = 8
CHANGE_RUN = 5
MISLOAD = (2, 1)  # run, part
BAD_SCAN = (3, 4)
SEED = 1


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop")
    text = (WORLDS_DIR / "realistic.toml").read_text()
    edited = (
        text.replace("from_run = 6", f"from_run = {CHANGE_RUN}")
        .replace("share = 0.083", "share = 0.0")
        .replace("share = 0.04 ", "share = 0.0 ")
    )
    assert edited.count("share = 0.0 ") == 2 and f"from_run = {CHANGE_RUN}" in edited
    edited += event_lines([("misload", *MISLOAD, 1, 0.8), ("bad-scan", *BAD_SCAN, 0, 3.0)])
    world = folder / "world.toml"
    world.write_text(edited)
    design = demo.make_design(demo.PAPER_DESIGN, None, folder / "design.json")
    lines: list[str] = []
    result = demo.run_wire(
        folder,
        "4.50x2.36",
        design,
        runs=RUNS,
        parts_per_run=6,
        batch_changes=[],
        seed=SEED,
        progress=lines.append,
        run_timeout_s=200.0,
        world=str(world),
    )
    return result, lines


def _truth(result) -> np.ndarray:
    return np.array([result.truth[r].mean_deviation_deg for r in range(RUNS)])


def test_every_run_was_made_scanned_and_measured(loop):
    result, lines = loop
    records = read_truth(result.cell_dir)
    assert sorted((r["run"], r["part"]) for r in records) == [
        (run, part) for run in range(RUNS) for part in range(6)
    ]
    archived = {p.name for p in (result.cell_dir / "archive").rglob("*.stl")}
    assert {r["file"] for r in records} <= archived
    assert not list((result.cell_dir / "rejected").glob("*.stl"))
    assert len(lines) == RUNS and lines[0].startswith("4.50x2.36 run 0: mean deviation truth")
    # the world's effects are in the truth, the daemon was told none of them
    assert {r["batch"] for r in records if r["run"] < CHANGE_RUN} == {0}
    assert {r["batch"] for r in records if r["run"] >= CHANGE_RUN} == {1}
    assert [r["misload_deg"] for r in records if (r["run"], r["part"]) == MISLOAD] == [
        [0.0, 0.8, 0.0]
    ]


def test_run_1_and_the_steady_state_hold_the_bounds(loop):
    result, _ = loop
    truth = _truth(result)
    assert np.all(truth[0] < -0.8)  # run 0: the machine's and the batch's error together
    assert np.max(np.abs(truth[1])) <= 0.07  # the drift is unknowable after one run
    steady = [r for r in range(3, RUNS) if r not in (CHANGE_RUN, CHANGE_RUN + 1)]
    rms = np.sqrt(np.mean(truth[steady] ** 2))
    assert rms <= 0.02, rms  # issue 10's bound


def test_a_batch_change_is_detected_and_corrected_one_run_later(loop):
    result, _ = loop
    truth = _truth(result)
    assert np.min(np.abs(truth[CHANGE_RUN])) > 0.1  # the new batch, unannounced
    assert np.max(np.abs(truth[CHANGE_RUN + 1])) <= 0.07
    program = json.loads(demo.program_path(result.cell_dir, CHANGE_RUN + 1).read_text())
    assert all(c["change"] for c in program["control"])
    assert any("change detected" in a for a in program["alarms"])
    log = (result.cell_dir / "hairpin-watch.log").read_text()
    assert "alarm: BOP 1: change detected" in log


def test_misload_and_bad_scan_are_left_out_and_cost_no_more_than_the_bounds(loop):
    """Issue 10: a misload moves no die angle by more than 0.02 deg, a bad scan by more than
    0.01, against the same part made right; the part's other bends count (its bend left out),
    so the closing without the part moves by what they measured, not by the event."""
    result, _ = loop
    cell = result.cell_dir
    for (run, part), bound in ((MISLOAD, 0.02), (BAD_SCAN, 0.01)):
        name = f"{load_design(cell / 'design.json').name}_run-{run}_{part}.stl"
        program = json.loads(demo.program_path(cell, run + 1).read_text())
        scans = {s["name"]: s for s in program["scans"]}
        assert scans[name]["left_out"] and "from the run's median" in scans[name]["reason"]
        assert "other bends count" in scans[name]["reason"]
        without, against_right = moves(cell, cell.parent / "world.toml", SEED, run, part)
        assert against_right <= bound, (name, against_right)
        assert without <= 0.02, (name, without)


def test_parts_in_tolerance_verdicts_and_no_oscillation(loop):
    result, _ = loop
    records = read_truth(result.cell_dir)
    judged = [
        np.all(np.abs(r["deviation_deg"]) <= 0.1)
        for r in records
        if r["run"] >= 1 and r["run"] != CHANGE_RUN and not any(r["misload_deg"])
    ]
    assert np.mean(judged) >= 0.95
    assert truth_by_run(records, 0.1)[MISLOAD[0]].misloads == 1
    # the daemon's own verdicts: the misloaded part is out of tolerance on bend 1
    with Journal(result.cell_dir / "journal.sqlite", read_only=True) as journal:
        verdicts = {
            r["name"]: json.loads(r["features"])["verdict"] for r in journal.accepted_parts(2)
        }
    out = [v for v in verdicts.values() if not v["in_tolerance"]]
    assert len(out) >= 1 and any("BOP 2" in f for v in out for f in v["failures"])
    bends = np.array(
        [
            [
                op["bend_deg"]
                for op in json.loads(demo.program_path(result.cell_dir, r).read_text())[
                    "operations"
                ]
            ]
            for r in range(RUNS + 1)
        ]
    )
    du = np.diff(bends, axis=0)[1:]
    growing_alternation = (du[1:] * du[:-1] < 0) & (np.abs(du[1:]) > np.abs(du[:-1]))
    assert not np.any(growing_alternation[1:] & growing_alternation[:-1])

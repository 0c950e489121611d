"""Many part types per cell (issue 13 part 4): a journal of the code before part types migrated in
place, a scan's design by its name or by its shape (none, or two equally: rejected with the
reason), a design added to a running daemon, and the bound: a cell of three designs fed
interleaved scans of all three by the virtual cell keeps three program series, each the series a
one-design cell makes from the same scans of that design (apart from the shared batch estimate)."""

from __future__ import annotations

import json
import shutil
import signal
import sqlite3
import subprocess
from datetime import date
from pathlib import Path

import pytest
from hwkit import (
    DESIGNS,
    PAPER,
    PY,
    REPO,
    SPATIAL,
    design_dict,
    journal_rows,
    read_texts,
    rerun_verify,
    start_daemon,
    wait_for,
    with_angles,
    write_part,
)

from hairpin_watch.cellfolder import add_design, cell_status, create_cell
from hairpin_watch.daemon import Daemon
from hairpin_watch.rejects import RejectKind

PIN = DESIGNS / "pin_45_70.json"
OLD_CELL = Path(__file__).with_name("data") / "journal-v1-cell"
QUIET = {"recording": {"enabled": False}}


def _schema(cell: Path) -> tuple[str, set[str]]:
    db = sqlite3.connect(cell / "journal.sqlite")
    try:
        version = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
        return version, {r[1] for r in db.execute("PRAGMA table_info(runs)")}
    finally:
        db.close()


def test_a_journal_of_the_old_code_is_migrated_in_place_and_the_layout_stays(tmp_path):
    cell = tmp_path / "old-cell"
    shutil.copytree(OLD_CELL, cell, ignore=shutil.ignore_patterns("README.md"))
    for folder in ("inbox", "archive", "rejected", "recordings"):
        (cell / folder).mkdir()
    assert _schema(cell) == ("1", {"run", "created_at", "state", "program", "closed_at", "closing"})
    before = cell_status(cell)  # read-only, before any daemon migrated it
    assert (before["part"], before["latest_run"], before["parts_measured"]) == ("paper-3x60", 1, 1)

    part = cell / "inbox" / "paper-3x60_run-1_1.stl"
    write_part(part, (59.9, 59.8, 59.9), seed=6)
    with Daemon(cell) as d:
        assert _schema(cell)[0] == "2" and "design" in _schema(cell)[1]
        out = d.process_file(part)
    assert out is not None and out.status == "accepted" and out.program_run == 2
    assert out.part == "paper-3x60"
    params = sorted(p.name for p in (cell / "params").iterdir())
    assert params == ["next.json", "run-000000.json", "run-000001.json", "run-000002.json"]
    run2 = json.loads((cell / "params" / "run-000002.json").read_text())
    assert [s["name"] for s in run2["scans"]] == ["paper-3x60_run-1_0.stl", part.name]
    assert json.loads((cell / "params" / "next.json").read_text()) == run2
    after = cell_status(cell)
    assert after["latest_run"] == 2 and [d["part"] for d in after["designs"]] == ["paper-3x60"]
    assert after["counts"] == {"accepted": 4}


def _renamed(design: Path, name: str, root: Path) -> Path:
    doc = design_dict(design)
    doc["name"] = name
    path = root / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


def test_a_scan_goes_to_its_design_by_name_or_shape_and_none_or_two_are_rejected(tmp_path):
    twin = _renamed(PAPER, "paper-twin", tmp_path)  # the paper's shape under another part name
    cell = tmp_path / "cell"
    create_cell(cell, [PAPER, PIN, twin], parts_per_run=6, name="mixed", overrides=QUIET)
    scans = {
        "scan-a.stl": (PIN, (45.3, 70.2, 45.4)),  # no part in the name: the shape tells
        "scan-b.stl": (PAPER, (59.7, 59.8, 59.6)),  # fits paper-3x60 and paper-twin equally
        "scan-c.stl": (SPATIAL, (59.5, 74.6, 44.7, 29.8)),  # no design of the cell
        "paper-twin_7.stl": (PAPER, (59.7, 59.8, 59.6)),  # the name tells
    }
    with Daemon(cell) as d:
        outcomes = {}
        for k, (name, (design, angles)) in enumerate(scans.items()):
            write_part(cell / "inbox" / name, angles, design=design, seed=10 + k)
            outcomes[name] = d.process_file(cell / "inbox" / name)
    a, b, c, named = (outcomes[n] for n in scans)
    assert (a.status, a.part) == ("accepted", "pin-45-70")
    assert (b.status, b.kind) == ("rejected", RejectKind.AMBIGUOUS_PART)
    assert "paper-3x60" in b.reason and "paper-twin" in b.reason and "equally" in b.reason
    assert (c.status, c.kind) == ("rejected", RejectKind.ANOTHER_PART)
    assert "fits none of the designs of the cell" in c.reason and "pin-45-70" in c.reason
    assert (named.status, named.part) == ("accepted", "paper-twin")
    report = json.loads((cell / "rejected" / "scan-b.stl.error.json").read_text())
    assert report["kind"] == "ambiguous-part"
    status = cell_status(cell)
    measured = {s["part"]: s["parts_measured"] for s in status["designs"]}
    assert measured == {"paper-3x60": 0, "pin-45-70": 1, "paper-twin": 1}


def test_a_scan_from_one_side_whose_name_names_no_part_is_measured_and_matched(tmp_path):
    """The realistic scanner sees the part from above only: the geometry model needs the nominal
    wire for the dimension it never sees whole. A scan named for no part was measured without
    one and rejected ("the wire's width is never seen whole"), so in a cell of several part
    types every such scan was lost; it is measured with the cells' nominal wire now."""
    from plant_fmu.cell import scan_bytes

    cell = tmp_path / "cell"
    create_cell(cell, [PAPER, SPATIAL], parts_per_run=2, name="two", overrides=QUIET)
    wire = design_dict(PAPER)["wire"]
    scan = cell / "inbox" / "scan-0001.stl"
    part = with_angles(design_dict(PAPER)["elements"], (59.6, 59.7, 59.6))
    scan.write_bytes(scan_bytes(part, wire, seed=3, profile="realistic"))
    with Daemon(cell) as d:
        out = d.process_file(scan)
    assert (out.status, out.part) == ("accepted", "paper-3x60"), out.reason
    measured = json.loads(journal_rows(cell)[0]["features"])
    assert measured["deviation_deg"] == pytest.approx([-0.4, -0.3, -0.4], abs=0.05)


def test_a_design_added_to_a_running_daemon_gets_its_run_0_without_a_restart(tmp_path):
    cell = tmp_path / "cell"
    create_cell(cell, PAPER, parts_per_run=2, name="grows", overrides=QUIET)
    proc = start_daemon(cell, tmp_path / "watch.log")
    try:
        wait_for(lambda: (cell / "params" / "next.json").exists(), 60)
        done = subprocess.run(
            [PY, "-m", "hairpin_watch", "design", "add", str(cell), str(PIN), "--json"],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        added = json.loads(done.stdout)
        assert added["part"] == "pin-45-70" and added["params"].endswith("params/pin-45-70")
        wait_for(lambda: (cell / "params" / "pin-45-70" / "next.json").exists(), 30)
        again = subprocess.run(
            [PY, "-m", "hairpin_watch", "design", "add", str(cell), str(PIN)],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=60,
        )
        assert again.returncode == 2 and "has part pin-45-70 already" in again.stderr
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
    assert (cell / "params" / "run-000000.json").exists()  # the first design keeps params/
    assert [d["part"] for d in cell_status(cell)["designs"]] == ["paper-3x60", "pin-45-70"]
    log = (cell / "hairpin-watch.log").read_text()
    assert "design pin-45-70 added" in log and "restart the daemon" not in log


def test_each_part_type_keeps_its_own_recording_while_the_others_start(tmp_path):
    """The second part type's recorder starts while the first's segment is open (marked, no
    footer yet): it must not take that live segment for one a crash cut off. It did: rewrote it
    with a footer and deleted the file the first went on writing into, so the first part type's
    recording lost every event after its run 0."""
    cell = tmp_path / "cell"
    create_cell(cell, [PAPER, PIN], parts_per_run=2, name="two", overrides={})
    scan = cell / "inbox" / "paper-3x60_a.stl"
    with Daemon(cell, today=lambda: date(2026, 12, 25)) as d:
        write_part(scan, (59.9, 59.8, 59.9), seed=1)
        assert d.process_file(scan).status == "accepted"
    first, second = (cell / "recordings" / f"{n}-2026-12-25.rrd" for n in ("two", "two-pin-45-70"))
    assert sorted(p.name for p in first.parent.glob("*.rrd")) == sorted([first.name, second.name])
    assert rerun_verify(first) is None and rerun_verify(second) is None
    texts = read_texts([first])
    assert any(t.startswith("run 0 of paper-3x60 issued") for t in texts)
    assert any(t.startswith("accepted paper-3x60_a.stl") for t in texts)
    assert any(t.startswith("run 0 of pin-45-70 issued") for t in read_texts([second]))


def test_adding_a_design_of_a_part_the_cell_has_is_refused(tmp_path):
    cell = tmp_path / "cell"
    create_cell(cell, [PAPER, PIN], parts_per_run=2, name="two", overrides=QUIET)
    with pytest.raises(Exception, match="has part paper-3x60 already"):
        add_design(cell, PAPER)


# -- the bound: three part types interleaved ------------------------------------------------------
THREE = (PAPER, SPATIAL, PIN)
RUNS, PARTS = 2, 1
BATCH_ONLY = {"cell", "created", "batch"}


def _series(params: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(params.glob("run-*.json"))]


def _without_batch(doc: dict) -> dict:
    """A program without what the shared batch estimate changes (shown only: the targets do not
    use it with identify_batch off) and its creation time."""
    out = {k: v for k, v in doc.items() if k not in BATCH_ONLY}
    out["controller"] = {**doc["controller"]}
    out["controller"]["state"] = {
        k: v for k, v in doc["controller"]["state"].items() if k != "estimate"
    }
    out["alarms"] = [a for a in doc["alarms"] if "batch" not in a]
    return out


def _one_design_series(root: Path, design: Path, scans: list[Path]) -> list[dict]:
    """The programs a one-design cell makes from ``scans``, fed in this order."""
    cell = root / design.stem
    create_cell(cell, design, parts_per_run=PARTS, name="single", overrides=QUIET)
    with Daemon(cell) as d:
        for scan in scans:
            shutil.copy(scan, cell / "inbox" / scan.name)
            assert d.process_file(cell / "inbox" / scan.name) is not None
    return _series(cell / "params")


def test_three_designs_interleaved_keep_three_correct_program_series(tmp_path):
    cell = tmp_path / "three"
    create_cell(cell, THREE, parts_per_run=PARTS, name="three", overrides=QUIET)
    daemon = start_daemon(cell, tmp_path / "watch.log")
    try:
        made = subprocess.run(
            # --linger: a good scan the geometry model rejected is replaced, as a cell would
            [PY, "-m", "hairpin_watch", "cell", str(cell), "--runs", str(RUNS), "--timeout", "90"]
            + ["--linger", "120"],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=600,
        )
        assert made.returncode == 0, made.stderr
        names = [design_dict(d)["name"] for d in THREE]
        wait_for(
            lambda: all((cell / "params" / n / f"run-{RUNS:06d}.json").exists() for n in names)
        )
    finally:
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(60) == 0
    db = sqlite3.connect(cell / "journal.sqlite")
    rows = db.execute("SELECT name, design, status FROM scans ORDER BY id").fetchall()
    db.close()
    assert [r[1] for r in rows[:3]] == names  # interleaved: one part of each in turn
    accepted = [r for r in rows if r[2] == "accepted"]
    assert len(accepted) == len(names) * RUNS * PARTS
    series = {n: _series(cell / "params" / n) for n in names}
    for design, name in zip(THREE, names):
        assert [doc["run"] for doc in series[name]] == list(range(RUNS + 1))
        assert all(doc["part"] == name for doc in series[name])
        mine = [cell / "archive" / r[0] for r in accepted if r[1] == name]
        alone = _one_design_series(tmp_path, design, mine)
        assert [_without_batch(d) for d in series[name]] == [_without_batch(d) for d in alone]
    # the batch estimate is the cell's, shared: made once from the first run closed, the same in
    # every design's programs (one-design cells each make their own)
    estimates = {json.dumps(series[n][1]["batch"], sort_keys=True) for n in names}
    assert len(estimates) == 1 and series[names[0]][1]["batch"] is not None
    status = cell_status(cell)
    assert [(d["part"], d["latest_run"]) for d in status["designs"]] == [(n, RUNS) for n in names]


def test_a_cad_model_with_a_quantity_not_measured_is_refused_with_its_reason():
    """A design needs every number: an analysis whose bend's radius the scan did not measure
    (None, named in its unmeasured list) is no design; the one-line error says which and why."""
    from hairpin_watch.errors import UserError
    from hairpin_watch.reference import design_dict_from_analysis

    reason = "bend 1: 12 % of its section seen, 30 % needed for its radius, ..."
    bend = {"kind": "B", "angle_deg": 60.0, "radius_mm": None, "axis": "h", "rotation_deg": 0.0}
    analysis = {
        "wire": {"width_mm": 4.7, "height_mm": 2.56, "edge_radius_mm": 0.8},
        "elements": [
            {"kind": "S", "length_mm": 60.0},
            {**bend, "unmeasured": [{"quantity": "radius_mm", "reason": reason}]},
            {"kind": "S", "length_mm": 60.0},
        ],
    }
    with pytest.raises(UserError, match=rf"^CAD model: radius_mm not measured: {reason}$"):
        design_dict_from_analysis(analysis, name="part")

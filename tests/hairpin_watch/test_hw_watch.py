"""The daemon with its real watchdog observer on temporary folders (no mocks): completion
detection, bursts, bad files, the polling observer, kill -9 and SIGTERM of a daemon process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
import pytest
from hwkit import (
    Running,
    assert_same_as_uninterrupted,
    entity_columns,
    journal_rows,
    make_cell,
    programs,
    read_log_levels,
    read_series,
    read_texts,
    stage_parts,
    start_daemon,
    uninterrupted,
    wait_for,
    wait_started,
    write_part,
)

from hairpin_watch.program import validate_program

SMALL = 50_000  # triangles of the many-file scans (the geometry model needs ~50k)
DAY = date(2026, 12, 13)  # the recording's calendar day, injected (no midnight in the test)


def _accepted(cell, n):
    return lambda: (
        len([r for r in journal_rows(cell) if r["status"] != "duplicate"]) >= n
        and not any((cell / "inbox").glob("*.stl"))
    )


def test_backlog_oldest_first_then_live_scans_and_ignored_names(tmp_path):
    cell = make_cell(tmp_path)
    inbox = cell / "inbox"
    write_part(inbox / "b-old.stl", [59.3, 59.3, 59.3], seed=1)
    write_part(inbox / "a-new.stl", [59.8, 59.8, 59.8], seed=2)
    now = time.time()
    os.utime(inbox / "b-old.stl", (now - 100, now - 100))  # older although later by name
    for name in ("draft.stl.part", "c.stl.tmp", ".hidden.stl", "backup.stl~"):
        (inbox / name).write_bytes(b"not to be touched")
    with Running(cell):
        # b-old at once; a-new (written < settle_s ago, before the observer ran) once it settled
        wait_for(lambda: len(journal_rows(cell)) == 2)
        assert [r["name"] for r in journal_rows(cell)] == ["b-old.stl", "a-new.stl"]
        write_part(inbox / "c-live.stl", [60.0, 60.1, 59.9], seed=3)  # renamed in: complete
        wait_for(lambda: (cell / "params" / "run-000003.json").exists())
    rows = journal_rows(cell)
    assert [(r["name"], r["status"], r["run"]) for r in rows] == [
        ("b-old.stl", "accepted", 0),
        ("a-new.stl", "accepted", 1),
        ("c-live.stl", "accepted", 2),
    ]
    assert sorted(p.name for p in inbox.iterdir()) == [
        ".hidden.stl",
        "backup.stl~",
        "c.stl.tmp",
        "draft.stl.part",
    ]
    for doc in programs(cell).values():
        validate_program(doc)


def _write_slowly(path, data: bytes, chunks: int = 12, seconds: float = 1.2):
    with open(path, "wb") as f:  # one open file, flushed chunk by chunk, closed at the end
        for part in np.array_split(np.frombuffer(data, np.uint8), chunks):
            f.write(part.tobytes())
            f.flush()
            os.fsync(f.fileno())
            time.sleep(seconds / chunks)


def test_scan_written_slowly_is_read_once_complete(tmp_path):
    cell = make_cell(tmp_path)
    staging = tmp_path / "s"
    staging.mkdir()
    sha = write_part(staging / "slow.stl", [59.4, 59.5, 59.3], seed=4)
    with Running(cell):
        _write_slowly(cell / "inbox" / "slow.stl", (staging / "slow.stl").read_bytes())
        wait_for(_accepted(cell, 1))
        time.sleep(0.5)  # nothing more may come of it
    rows = journal_rows(cell)
    assert [(r["name"], r["sha256"], r["status"]) for r in rows] == [("slow.stl", sha, "accepted")]
    assert sorted(programs(cell)) == [0, 1]


def test_fifty_scans_at_once_all_processed_in_order(tmp_path):
    cell = make_cell(tmp_path)
    staging = tmp_path / "s"
    staging.mkdir()
    rng = np.random.default_rng(5)
    names = [f"scan-{i:03d}.stl" for i in range(50)]
    for i, name in enumerate(names):
        write_part(staging / name, 60 + rng.uniform(-0.8, 0.3, 3), seed=100 + i, triangles=SMALL)
    with Running(cell):
        for name in names:
            os.replace(staging / name, cell / "inbox" / name)
        wait_for(_accepted(cell, 50), timeout_s=420)  # a safety net (180 s once at load 14)
    rows = journal_rows(cell)
    assert [r["name"] for r in rows] == names
    assert [(r["name"], r["error"]) for r in rows if r["status"] != "accepted"] == []
    assert [r["run"] for r in rows] == list(range(50))
    assert sorted(programs(cell)) == list(range(51))


def test_bad_files_through_the_observer_and_good_ones_around_them(tmp_path):
    cell = make_cell(tmp_path)
    inbox = cell / "inbox"
    staging = tmp_path / "s"
    staging.mkdir()
    write_part(staging / "g1.stl", [59.3, 59.4, 59.5], seed=6)
    write_part(staging / "g2.stl", [59.9, 60.0, 59.9], seed=7)
    good = (staging / "g1.stl").read_bytes()
    with Running(cell):
        os.replace(staging / "g1.stl", inbox / "g1.stl")
        wait_for(_accepted(cell, 1))
        (inbox / "empty.stl").write_bytes(b"")
        (inbox / "cut.stl").write_bytes(good[: len(good) // 2])
        (inbox / "photo.jpg").write_bytes(b"\xff\xd8\xff\xe0" + bytes(100))
        os.replace(staging / "g2.stl", inbox / "g2.stl")
        wait_for(_accepted(cell, 5))
    rows = {r["name"]: r for r in journal_rows(cell)}
    assert {n: r["status"] for n, r in rows.items()} == {
        "g1.stl": "accepted",
        "empty.stl": "rejected",
        "cut.stl": "rejected",
        "photo.jpg": "rejected",
        "g2.stl": "accepted",
    }
    assert rows["empty.stl"]["error"] == "empty file"
    assert "wrong format" in rows["photo.jpg"]["error"]
    for name in ("empty.stl", "cut.stl", "photo.jpg"):
        report = json.loads((cell / "rejected" / f"{name}.error.json").read_text())
        assert report["reason"] == rows[name]["error"]
    assert sorted(programs(cell)) == [0, 1, 2]
    assert programs(cell)[2]["scans"][0]["name"] == "g2.stl"


def test_polling_observer(tmp_path):
    cell = make_cell(tmp_path, observer="polling", watch={"poll_interval_s": 0.2, "settle_s": 1.0})
    staging = tmp_path / "s"
    staging.mkdir()
    sha = write_part(staging / "p.stl", [59.5, 59.5, 59.5], seed=8)
    with Running(cell) as d:
        assert d.config.watch["observer"] == "polling"
        _write_slowly(
            cell / "inbox" / "p.stl", (staging / "p.stl").read_bytes(), chunks=8, seconds=0.8
        )
        wait_for(_accepted(cell, 1))
    rows = journal_rows(cell)
    assert [(r["name"], r["sha256"], r["status"]) for r in rows] == [("p.stl", sha, "accepted")]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_kill9_mid_scan_then_restart_loses_nothing_and_counts_nothing_twice(tmp_path):
    staging = tmp_path / "s"
    names = [f"k-{i:02d}.stl" for i in range(8)]
    stage_parts(staging, names, seed=9, triangles=SMALL)
    ref = uninterrupted(tmp_path, staging, names, parts_per_run=2)  # the truth, in-process
    cell = make_cell(tmp_path, name="killed", parts_per_run=2)
    log = cell / "hairpin-watch.log"
    proc = start_daemon(cell, tmp_path / "out1.txt", day=DAY)
    try:
        wait_started(cell)
        for name in names:
            os.link(staging / name, cell / "inbox" / name)
        wait_for(lambda: "scan k-03.stl taken" in log.read_text(), timeout_s=120, step_s=0.005)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
    finally:
        proc.kill()
    done_before = len(journal_rows(cell))
    assert done_before < len(names)
    proc = start_daemon(cell, tmp_path / "out2.txt", day=DAY)
    try:
        wait_for(_accepted(cell, len(names)), timeout_s=120)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
    finally:
        proc.kill()
    assert_same_as_uninterrupted(cell, ref, names)  # nothing lost, nothing twice
    assert sorted(programs(cell)) == [0, 1, 2, 3, 4]
    assert json.loads((cell / "params" / "next.json").read_text())["run"] == 4
    assert sorted(p.name for p in (cell / "archive").iterdir()) == names
    # the killed process's recording has no footer but reads; the restart wrote a second file
    # of the same recording id
    day = DAY.isoformat()
    rrds = sorted((cell / "recordings").glob("*.rrd"))
    assert [p.name for p in rrds] == [f"killed-{day}.1.rrd", f"killed-{day}.rrd"]
    series = read_series(rrds)
    runs_seen = sorted({r for r, _ in series["/deviation/BOP1/part"]})
    assert runs_seen == [0, 1, 2, 3]  # every accepted scan is in one of the two files


def test_sigterm_leaves_a_verified_recording_with_the_series(tmp_path):
    cell = make_cell(tmp_path, name="rec")
    staging = tmp_path / "s"
    staging.mkdir()
    write_part(staging / "r1.stl", [59.3, 59.4, 59.2], seed=10)
    write_part(staging / "r2.stl", [59.96, 60.04, 60.0], seed=11)
    proc = start_daemon(cell, tmp_path / "out.txt", day=DAY)
    try:
        wait_started(cell)
        os.replace(staging / "r1.stl", cell / "inbox" / "r1.stl")
        wait_for(_accepted(cell, 1), timeout_s=60)
        (cell / "inbox" / "bad.stl").write_bytes(b"solid x\nfacet normal 0 0\n")
        os.replace(staging / "r2.stl", cell / "inbox" / "r2.stl")
        wait_for(_accepted(cell, 3), timeout_s=60)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
    finally:
        proc.kill()
    rrds = sorted((cell / "recordings").glob("*.rrd"))
    assert [p.name for p in rrds] == [f"rec-{DAY.isoformat()}.rrd"]
    rerun_cli = Path(sys.executable).parent / "rerun"
    verify = subprocess.run(
        [str(rerun_cli), "rrd", "verify", str(rrds[0])], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0, verify.stderr
    series = read_series(rrds)
    rows = [r for r in journal_rows(cell) if r["status"] == "accepted"]
    feats = [json.loads(r["features"]) for r in rows]
    docs = programs(cell)
    for k in range(3):
        base = f"/deviation/BOP{k + 1}"  # bends are BOP 1..n in the recording
        assert series[f"{base}/part"] == [
            (r["run"], f["verdict"]["bend_error_deg"][k]) for r, f in zip(rows, feats)
        ]
        assert series[f"{base}/tol_upper"] == [(0, 0.1), (1, 0.1)]
        assert series[f"{base}/tol_lower"] == [(0, -0.1), (1, -0.1)]
        bend = [(run, docs[run]["operations"][k]["bend_deg"]) for run in sorted(docs)]
        assert series[f"/bending/BOP{k + 1}"] == bend
        # the bend's section as bent, per scan, as the journal has it
        assert series[f"/section/BOP{k + 1}/keystone_ratio"] == [
            (r["run"], f["section"][k]["keystone_ratio"]) for r, f in zip(rows, feats)
        ]
    # the verdicts: r1 (0.6 to 0.8 deg under) out of tolerance, r2 (within 0.1 deg) in
    assert series["/parts/in_tolerance"] == [(0, 0.0), (1, 1.0)]
    cols = entity_columns(rrds, "/part/**")
    # r1 is out of tolerance: its mesh is logged (r2 is not the 20th scan: cleared)
    assert {"Mesh3D:vertex_positions", "Mesh3D:triangle_indices"} <= cols["/part/measured/mesh"]
    assert "LineStrips3D:strips" in cols["/part/measured/centerline"]
    assert "LineStrips3D:strips" in cols["/part/nominal"]
    assert sorted(e for e in cols if e.startswith("/part/measured/bends/")) == [
        f"/part/measured/bends/BOP{k}" for k in (1, 2, 3)
    ]
    assert len([e for e in cols if e.startswith("/part/measured/straights/")]) == 4
    assert any("TextDocument:text" in c for c in entity_columns(rrds, "/program").values())
    levels = dict(read_log_levels(rrds))
    reject = next(t for t in levels if t.startswith("rejected bad.stl"))
    assert levels[reject] == "ERROR"
    assert levels[next(t for t in levels if t.startswith("accepted r1.stl"))] == "WARN"
    assert levels[next(t for t in levels if t.startswith("accepted r2.stl"))] == "INFO"
    texts = read_texts(rrds)
    assert any("rejected bad.stl" in t for t in texts)
    assert any("accepted r2.stl" in t for t in texts)
    assert any("stopped" in t for t in texts)


def test_sigint_during_a_scan_finishes_it_then_exits_0(tmp_path):
    cell = make_cell(tmp_path, name="intr")
    staging = tmp_path / "s"
    staging.mkdir()
    write_part(staging / "x1.stl", [59.4, 59.6, 59.5], seed=12, triangles=170_000)
    write_part(staging / "x2.stl", [59.4, 59.6, 59.5], seed=13)
    log = cell / "hairpin-watch.log"
    proc = start_daemon(cell, tmp_path / "out.txt")
    try:
        wait_started(cell)
        os.replace(staging / "x1.stl", cell / "inbox" / "x1.stl")
        wait_for(lambda: "scan x1.stl taken" in log.read_text(), timeout_s=60, step_s=0.002)
        os.replace(staging / "x2.stl", cell / "inbox" / "x2.stl")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 0
    finally:
        proc.kill()
    rows = journal_rows(cell)
    assert [(r["name"], r["status"]) for r in rows] == [("x1.stl", "accepted")]
    assert (cell / "params" / "run-000001.json").is_file()
    assert (cell / "inbox" / "x2.stl").is_file()  # not started: waits for the next start
    assert "stopped" in log.read_text().splitlines()[-1]


def test_daemon_started_while_a_scan_is_being_written(tmp_path):
    """The backlog must not take a file that is still growing."""
    import threading

    cell = make_cell(tmp_path)
    staging = tmp_path / "s"
    staging.mkdir()
    sha = write_part(staging / "mid.stl", [59.4, 59.5, 59.3], seed=14)
    data = (staging / "mid.stl").read_bytes()
    (cell / "inbox" / "mid.stl").write_bytes(data[:1000])  # begun before the daemon starts
    writer = threading.Thread(target=lambda: _write_rest(cell / "inbox" / "mid.stl", data))
    writer.start()
    with Running(cell):
        writer.join()
        wait_for(_accepted(cell, 1))
    rows = journal_rows(cell)
    assert [(r["name"], r["sha256"], r["status"]) for r in rows] == [("mid.stl", sha, "accepted")]


def _write_rest(path, data: bytes):
    with open(path, "r+b") as f:
        f.seek(1000)
        for part in np.array_split(np.frombuffer(data[1000:], np.uint8), 10):
            time.sleep(0.15)
            f.write(part.tobytes())
            f.flush()

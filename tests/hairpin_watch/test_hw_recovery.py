"""Recovery at start (issue 13, parts 2 and 3), on real folders with real processes: recording
segments cut off by kill -9 are repaired before a new one starts (every segment passes
`rerun rrd verify` after 10 kills at random moments, nothing lost or counted twice); a damaged
journal is one line from `watch` and `status` and comes back with `journal recover`."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hwkit import (
    PY,
    REPO,
    assert_same_as_uninterrupted,
    catches,
    comparable,
    journal_rows,
    log_lines,
    logged,
    make_cell,
    programs,
    read_texts,
    rerun_verify,
    stage_parts,
    start_daemon,
    uninterrupted,
    wait_for,
    write_part,
)

from hairpin_watch import segments
from hairpin_watch.daemon import Daemon
from hairpin_watch.recording import Recorder

SMALL = 50_000


def _killed_recording(folder: Path, n_events: int) -> Path:
    """A Recorder in another process logs ``n_events`` events, flushes, and is killed (-9)."""
    code = textwrap.dedent(
        f"""
        import os, signal
        from hairpin_watch.recording import Recorder
        r = Recorder({str(folder)!r}, "c")
        for i in range({n_events}):
            r.event(f"event {{i}}")
        r.flush()
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    done = subprocess.run([PY, "-c", code], cwd=str(REPO), capture_output=True, timeout=60)
    assert done.returncode == -signal.SIGKILL, done.stderr
    (segment,) = segments.open_segments(folder)
    return segment


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_cut_off_segment_is_repaired_before_the_next_starts(tmp_path):
    folder = tmp_path / "recordings"
    cut = _killed_recording(folder, 5)
    assert "Missing RRD footer" in (rerun_verify(cut) or "")
    garbage = folder / "c-2000-01-01.rrd"  # no recording at all, and marked open
    garbage.write_bytes(os.urandom(5000))
    segments.mark_open(garbage)
    with logged_to(tmp_path) as log:
        r = Recorder(folder, "c")
        r.event("after the restart")
        r.close()
    assert rerun_verify(cut) is None  # rewritten with a footer, before the new segment
    assert sorted(p.name for p in folder.glob("*.rrd")) == sorted([cut.name, r.path.name])
    assert rerun_verify(r.path) is None
    assert [f"event {i}" for i in range(5)] == read_texts([cut])  # nothing of it lost
    assert segments.open_segments(folder) == [] and not segments.backup_of(cut).exists()
    assert (folder / "damaged" / garbage.name).is_file()  # set aside, never deleted
    text = log.read_text()
    assert f"recording segment {cut.name} had no footer" in text
    assert f"recording segment {garbage.name} cannot be repaired" in text


def test_an_interrupted_repair_starts_again_from_the_backup(tmp_path):
    folder = tmp_path / "recordings"
    cut = _killed_recording(folder, 3)
    original = cut.read_bytes()
    os.replace(cut, segments.backup_of(cut))  # as `rerun rrd migrate` leaves it when killed
    cut.write_bytes(original[: len(original) // 3])
    assert [r.outcome for r in segments.repair_open_segments(folder)] == ["repaired"]
    assert rerun_verify(cut) is None and read_texts([cut]) == ["event 0", "event 1", "event 2"]
    assert not segments.backup_of(cut).exists()


class logged_to:
    """The hairpin_watch log lines of a block, in ``folder/log.txt``."""

    def __init__(self, folder: Path):
        import logging

        self.path = folder / "log.txt"
        self.handler = logging.FileHandler(self.path)
        self.logger = logging.getLogger("hairpin_watch")

    def __enter__(self) -> Path:
        import logging

        self.level = self.logger.level
        self.logger.setLevel(logging.INFO)
        self.logger.addHandler(self.handler)
        return self.path

    def __exit__(self, *exc):
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)
        self.handler.close()


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_ten_kills_at_random_moments_leave_every_segment_verified(tmp_path):
    staging = tmp_path / "s"
    names = [f"k-{i:02d}.stl" for i in range(10)]
    stage_parts(staging, names, seed=13)
    ref = uninterrupted(tmp_path, staging, names, parts_per_run=2)  # the truth, in-process
    rng = np.random.default_rng(13)
    cell = make_cell(tmp_path, name="killed", parts_per_run=2)
    fed = 0

    def n_segments() -> int:
        return sum(".backup." not in p.name for p in (cell / "recordings").glob("*.rrd"))

    for k in range(10):
        before = n_segments()
        proc = start_daemon(cell, tmp_path / f"out{k}.txt")
        try:
            for name in names[fed : fed + 1]:  # one more scan arrives at each start
                os.link(staging / name, cell / "inbox" / name)
            fed += 1
            # every third kill lands once recording has begun, however slow the start is
            if k % 3 == 2:
                wait_for(lambda n=before: n_segments() > n, timeout_s=60)
            time.sleep(float(rng.uniform(0.3, 2.0)))  # at start-up, mid-scan, idle, ...
            proc.send_signal(signal.SIGKILL)
            assert proc.wait(30) == -signal.SIGKILL
        finally:
            proc.kill()
    proc = start_daemon(cell, tmp_path / "out-last.txt")
    try:
        for name in names[fed:]:
            os.link(staging / name, cell / "inbox" / name)
        wait_for(lambda: len(journal_rows(cell)) == len(names), timeout_s=120)
        wait_for(lambda: not any((cell / "inbox").iterdir()), timeout_s=30)
        # the last start may find nothing left to do: its SIGTERM can come while it starts
        wait_for(lambda: catches(proc.pid, signal.SIGTERM), timeout_s=30, step_s=0.005)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(60)
    finally:
        proc.kill()
    assert code == 0
    assert_same_as_uninterrupted(cell, ref, names)
    assert sorted(p.name for p in (cell / "archive").iterdir()) == names
    rrds = sorted((cell / "recordings").glob("*.rrd"))  # a start killed early makes none
    repaired = log_lines(cell, "had no footer")
    assert len(rrds) >= 3 and len(repaired) >= 2, (rrds, repaired)
    assert {p.name: rerun_verify(p) for p in rrds} == {p.name: None for p in rrds}
    assert segments.open_segments(cell / "recordings") == []
    assert not (cell / "recordings" / "damaged").exists()


def _sigterm_at_first_catch(cell: Path, out: Path) -> tuple[int, bool]:
    """Start ``watch CELL``, send SIGTERM the moment the process catches it; return the exit
    status and whether that was before the daemon's modules were loaded (no _sqlite3 yet)."""
    proc = start_daemon(cell, out)
    try:
        wait_for(lambda: catches(proc.pid, signal.SIGTERM), timeout_s=30, step_s=0.001)
        early = "_sqlite3" not in Path(f"/proc/{proc.pid}/maps").read_text()
        proc.send_signal(signal.SIGTERM)
        return proc.wait(120), early
    finally:
        proc.kill()


def test_a_sigterm_while_the_daemon_starts_is_a_clean_stop(tmp_path):
    """systemd may stop a service it has just started: a SIGTERM while the daemon imports and
    starts is the documented stop (exit 0, nothing lost), not death by the signal (exit -15,
    which a SIGTERM in the first 0.14 s had been: the handler came with Daemon.run)."""
    stage_parts(tmp_path / "s", ["t-0.stl"], seed=15)
    for attempt in range(5):  # the poll may miss the import window on a loaded machine
        cell = make_cell(tmp_path, name=f"quick-{attempt}", parts_per_run=2)
        os.link(tmp_path / "s" / "t-0.stl", cell / "inbox" / "t-0.stl")
        code, early = _sigterm_at_first_catch(cell, tmp_path / f"out-{attempt}.txt")
        assert code == 0, (tmp_path / f"out-{attempt}.txt").read_text()
        if early:
            break
    assert early, "SIGTERM is caught only once the daemon's modules are loaded"
    assert log_lines(cell, "stopped: journal and recording flushed")
    rows, left = journal_rows(cell), sorted(p.name for p in (cell / "inbox").iterdir())
    archived = sorted(p.name for p in (cell / "archive").iterdir())
    assert (len(rows), archived, left) in ((0, [], ["t-0.stl"]), (1, ["t-0.stl"], []))


def test_a_sigterm_while_the_virtual_cell_starts_is_a_clean_stop(tmp_path):
    """The same for ``cell`` (a test or a demo stopping the virtual cell it has just started):
    its handler had come after its imports, about 1 s after exec, numpy already loaded."""
    cell = make_cell(tmp_path, parts_per_run=2)
    out = tmp_path / "cell.txt"
    with open(out, "wb") as log:
        proc = subprocess.Popen(
            [PY, "-m", "hairpin_watch", "cell", str(cell)], stdout=log, stderr=subprocess.STDOUT
        )
    try:
        wait_for(lambda: catches(proc.pid, signal.SIGTERM), timeout_s=30, step_s=0.001)
        numpy_loaded = "_multiarray_umath" in Path(f"/proc/{proc.pid}/maps").read_text()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(120)
    finally:
        proc.kill()
    assert not numpy_loaded, "SIGTERM is caught only once the cell's modules are loaded"
    assert code == 0, out.read_text()
    assert out.read_text().rstrip().endswith("cell: made 0 run(s) (stopped)"), out.read_text()


def _hw(*args, cell: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", "hairpin_watch", *args, str(cell)],
        capture_output=True,
        text=True,
        cwd=str(REPO),
        timeout=120,
    )


def test_a_damaged_journal_is_one_line_and_comes_back(tmp_path):
    staging = tmp_path / "s"
    names = [f"j-{i}.stl" for i in range(6)]
    stage_parts(staging, names, seed=14)
    (staging / "bad.stl").write_bytes(b"solid x\nfacet normal 0 0\n")
    sections = {"journal": {"backup_every_min": 600.0}}  # the backup is the one at start
    ref = make_cell(tmp_path, name="ref", parts_per_run=2, **sections)
    cell = make_cell(tmp_path, name="cell", parts_per_run=2, **sections)
    for c in (ref, cell):
        with Daemon(c) as d:  # runs 0, 1 closed; one part of run 2 taken; one reject
            for name in names[:5] + ["bad.stl"]:
                shutil.copy(staging / name, c / "inbox" / name)
                d.process_file(c / "inbox" / name)
    (cell / "journal.sqlite").write_bytes(b"\0" * 100 + os.urandom(8000))  # a bad disk block

    for command in ("watch", "status"):  # one line each, exit 2, no traceback
        done = _hw(command, cell=cell)
        assert done.returncode == 2, (command, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert (
            "journal.sqlite is damaged: file is not a database; the previous copy is " in lines[0]
        )
        assert "journal-backups/journal-" in lines[0] and "journal recover" in lines[0]

    done = _hw("journal", "recover", "--json", cell=cell)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["runs_added"] == [1, 2] and report["scans_added"] == 4
    assert report["rejects_added"] == 1 and report["retaken"] == ["j-4.stl"]
    assert Path(report["damaged_moved_to"]).is_file()  # kept, not deleted
    assert _hw("status", cell=cell).returncode == 0

    for c in (ref, cell):  # the next part closes run 2 in both
        shutil.copy(staging / names[5], c / "inbox" / names[5])
        with logged(c), Daemon(c) as d:
            d.process_backlog()
    rows = journal_rows(cell)
    assert sorted(r["name"] for r in rows) == sorted(names + ["bad.stl"])
    got, want = programs(cell), programs(ref)
    assert sorted(got) == sorted(want) == [0, 1, 2, 3]
    for run in (0, 1, 2):  # the files recovery read back are untouched
        assert comparable(got[run]) | {"cell": ""} == comparable(want[run]) | {"cell": ""}
    np.testing.assert_allclose(  # made from the state read back from run 2's file (1e-6 deg)
        [op["bend_deg"] for op in got[3]["operations"]],
        [op["bend_deg"] for op in want[3]["operations"]],
        atol=1e-5,
    )
    assert [s["name"] for s in got[3]["scans"]] == ["j-4.stl", "j-5.stl"]


def test_backups_roll_and_a_damaged_page_is_found_at_start(tmp_path):
    from hairpin_watch import backups
    from hairpin_watch.journal import JournalDamaged

    cell = make_cell(tmp_path, journal={"backups": 2, "backup_every_min": 0.0})
    with Daemon(cell) as d:  # a backup at start and after each program: 4 made, 2 kept
        for i in range(3):
            write_part(cell / "inbox" / f"b-{i}.stl", [59.5, 59.6, 59.4], seed=600 + i)
            d.process_file(cell / "inbox" / f"b-{i}.stl")
    kept = backups.backups(cell / "journal.sqlite")
    assert len(kept) == 2 and all(backups.is_good(p) for p in kept)
    assert sorted(p.name for p in kept[0].parent.iterdir()) == sorted(p.name for p in kept)
    import sqlite3

    db = sqlite3.connect(f"file:{kept[0]}?mode=ro&immutable=1", uri=True)
    assert [r[0] for r in db.execute("SELECT run FROM runs ORDER BY run")] == [0, 1, 2, 3]
    db.close()
    with open(cell / "journal.sqlite", "r+b") as f:  # the header stays, a page goes bad
        f.seek(4096)
        f.write(os.urandom(4096))
    with pytest.raises(JournalDamaged, match=f"previous copy is journal-backups/{kept[0].name}"):
        Daemon(cell).start()

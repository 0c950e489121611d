"""The inbox as a boundary (issue 13, part 1), on real folders with a real daemon process: an entry
that is no regular file of the cell's user, or too large, is rejected unread with its kind and moved
out as it is; the daemon goes on, reads nothing outside the cell, never blocks, stays under 1 GB;
no reject reason quotes a file's content (checked against what the real parsers say)."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import threading
import time
from pathlib import Path

import pytest
from hwkit import journal_rows, logged, make_cell, write_part
from shopkit import CANARY, feed_bad_entries

from hairpin_watch.daemon import Daemon
from hairpin_watch.rejects import RejectKind

MEMORY_BOUND_MB = 1024.0


def test_bad_entries_are_rejected_unread_and_the_daemon_goes_on(tmp_path):
    run = feed_bad_entries(tmp_path)  # a real daemon process; each entry decided within 20 s
    cell, peaks = run.cell, run.peaks_mb
    inbox = cell / "inbox"
    print("peak RSS per bad input (MB):", {k: round(v) for k, v in peaks.items()})
    assert max(peaks.values()) < MEMORY_BOUND_MB, peaks

    rows = {r["name"]: r for r in journal_rows(cell)}
    for name, kind in run.kinds.items():
        row = rows[name]
        assert (row["status"], json.loads(row["features"])["kind"]) == ("rejected", kind), name
        assert row["sha256"].startswith("unread:")  # nothing of it was read
        report = json.loads((cell / "rejected" / f"{name}.error.json").read_text())
        assert (report["kind"], report["sha256"], report["moved_to"]) == (
            kind,
            None,
            f"rejected/{name}",
        )
    assert rows["good.stl"]["status"] == "accepted"
    # moved out as they are: a link as a link (its target untouched), a FIFO as a FIFO, ...
    rejected = cell / "rejected"
    assert os.readlink(rejected / "passwd.stl") == "/etc/passwd"
    assert os.readlink(rejected / "zero.stl") == "/dev/zero"
    assert stat.S_ISFIFO(os.lstat(rejected / "x.stl").st_mode)
    assert stat.S_ISDIR(os.lstat(rejected / "y.stl").st_mode)
    assert stat.S_ISSOCK(os.lstat(rejected / "sock.stl").st_mode)
    assert os.lstat(rejected / "big.stl").st_size == 1_500_000_000
    assert os.lstat(rejected / "theirs.stl").st_uid == 4242
    assert sorted(p.name for p in inbox.iterdir()) == []
    assert list((cell / ".intake").iterdir()) == []
    # nothing outside the cell was read: the canary was never opened, /etc/passwd is not in
    # the journal, no record quotes either
    assert [p for p in run.opened_outside if p.endswith("secret.stl")] == []
    passwd_sha = hashlib.sha256(Path("/etc/passwd").read_bytes()).hexdigest()
    assert passwd_sha not in {r["sha256"] for r in rows.values()}
    records = json.dumps(list(rows.values())) + (cell / "hairpin-watch.log").read_text()
    records += "".join(p.read_text() for p in rejected.glob("*.error.json"))
    assert CANARY not in records and "root:x:0:0" not in records


MARKED = {  # a bad file per format, each with a marker where parsers like to quote from
    "cloud.xyz": "MARK-xyz 1.0 2.0\n3 4 5\n",
    "mesh.ply": "ply\nformat ascii 1.0\nelement vertex MARK-ply\nproperty float x\nend_header\n",
    "mesh.obj": "v 1 2 3\nv 1 2 MARK-obj\nf 1 2 x\n",
    "ascii.stl": "solid MARK-stl\nfacet normal 0 0 1\nouter loop\nvertex MARK-stl2 0 0\n",
    "cloud.pcd": (  # a complete header: Open3D reads a header without WIDTH/POINTS with
        # uninitialised counts (seen: 88 points, or std::bad_alloc)
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\nMARK-pcd 1 2\n3 4 5\n"
    ),
    "bin.stl": "MARK-bin" + " " * 72,  # an 80-byte header, then a bogus count follows
}


def test_no_reject_reason_quotes_the_file(tmp_path):
    from geometry.analyze import analyze_file
    from geometry.errors import ScanError

    cell = make_cell(tmp_path)
    inbox = cell / "inbox"
    raw = {}
    for name, text in MARKED.items():
        data = text.encode() + (b"\xff\xff\x00\x10" + b"MARK-tail" if name == "bin.stl" else b"")
        (tmp_path / name).write_bytes(data)
        try:
            analyze_file(tmp_path / name)
        except ScanError as exc:
            raw[name] = str(exc)
    # the readers quote nothing of the file (issue 9); the daemon's filter stays for the rest
    assert raw and not any("MARK" in message.split(":", 1)[1] for message in raw.values()), raw
    with logged(cell), Daemon(cell) as d:
        for name in MARKED:
            (inbox / name).write_bytes((tmp_path / name).read_bytes())
            out = d.process_file(inbox / name)
            assert out.status == "rejected", (name, out)
            assert "MARK" not in out.reason.replace(name, ""), (name, out.reason)
    records = json.dumps(journal_rows(cell)) + (cell / "hairpin-watch.log").read_text()
    records += "".join(p.read_text() for p in (cell / "rejected").glob("*.error.json"))
    for name in MARKED:
        records = records.replace(name, "")
    assert "MARK" not in records


def test_a_reason_keeps_its_own_apostrophes_and_loses_what_is_quoted():
    """An apostrophe in a word is not a quote: the geometry model's "the wire's width is never
    seen whole ..." was cut to "the wire'…'" in the log, the journal and the error.json."""
    from hairpin_watch.rejects import content_free

    own = (
        "x.stl: the wire's width is never seen whole (a scan from one side?); the nominal wire "
        "is needed to measure it"
    )
    assert content_free(own) == own
    assert content_free("bad value 'MARK-1' at line 2") == "bad value '…' at line 2"
    assert content_free("token \"MARK-2\" and b'MARK-3'") == "token '…' and '…'"
    assert content_free("can't read (ValueError: MARK-4)") == "can't read (ValueError)"


def test_a_fifo_swapped_in_after_the_check_does_not_block(tmp_path):
    """open() uses O_NOFOLLOW | O_NONBLOCK and fstat re-checks: an entry that is a regular file
    when looked at and a FIFO or a symlink when opened is refused, and opening never waits."""
    from hairpin_watch import intake

    inbox = tmp_path / "inbox"
    inbox.mkdir()
    owners = intake.cell_owners(tmp_path)
    real = inbox / "a.stl"
    stop = threading.Event()

    def swapper():  # replace the entry by a FIFO and back, as fast as it goes
        while not stop.is_set():
            tmp = inbox / ".fifo"
            os.mkfifo(tmp)
            os.replace(tmp, real)
            (inbox / ".f").write_bytes(b"solid x\n")
            os.replace(inbox / ".f", real)

    real.write_bytes(b"solid x\n")
    thread = threading.Thread(target=swapper, daemon=True)
    thread.start()
    kinds = set()
    longest_s = 0.0
    try:
        # until a swap was caught mid-open (a loaded machine needs more tries), at least 300
        for tries in range(5000):
            if tries >= 300 and RejectKind.NOT_A_FILE in kinds:
                break
            t0 = time.monotonic()
            try:
                with intake.open_scan(
                    real, owners=owners, max_bytes=10**6, intake_dir=tmp_path / ".intake"
                ) as scan:
                    assert stat.S_ISREG(scan.stat.st_mode)
                    kinds.add("read")
            except intake.Refused as refused:
                kinds.add(refused.kind)
            except FileNotFoundError:
                pass
            longest_s = max(longest_s, time.monotonic() - t0)
    finally:
        stop.set()
        thread.join()
    assert longest_s < 5  # never waited for a writer on a FIFO (that would be forever)
    assert kinds <= {"read", RejectKind.NOT_A_FILE} and RejectKind.NOT_A_FILE in kinds


@pytest.mark.parametrize("limit_mb", [0.001])
def test_the_size_limit_is_checked_before_reading(tmp_path, limit_mb):
    cell = make_cell(tmp_path, watch={"max_scan_mb": limit_mb})
    write_part(cell / "inbox" / "a.stl", [59.5, 59.5, 59.5], seed=3, triangles=20_000)
    with Daemon(cell) as d:
        out = d.process_file(cell / "inbox" / "a.stl")
    assert (out.status, out.kind) == ("rejected", RejectKind.TOO_LARGE)
    assert "limit is 0.001 MB" in out.reason and out.sha256.startswith("unread:")

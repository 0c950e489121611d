"""The watcher daemon: scans in, bending programs out, everything journaled and recorded.

Library use (no observer)::

    with Daemon(cell_dir) as d:          # start(): recover, issue run 0 if the cell is new
        outcome = d.process_file(path)   # one scan -> Outcome(status, run, reason, program_run)

Service use: ``Daemon(cell_dir).run()`` watches ``inbox/`` with watchdog (native observer, or the
polling observer when cell.toml says ``observer = "polling"``) until :meth:`Daemon.stop` or
SIGTERM/SIGINT, then finishes the scan in hand, flushes the recording and returns. The daemon logs
through :mod:`logging`; where the lines go is set up by its process (:mod:`hairpin_watch.logs`).

Public API: ``Daemon(cell_dir, *, metamodel=None, measure=measure_file, today=date.today)``;
``.start()``, ``.process_file(path) -> Outcome | None``, ``.process_backlog()``, ``.run()``,
``.stop()``, ``.catch_up()``, ``.check_config()``, ``.close()``; attributes ``config``, ``parts``
(the part types), ``design`` and ``processor`` (the first's), ``journal``, ``recorder``,
``effects``, ``outlet`` (OPC UA, or None). The parts: :class:`~hairpin_watch.service.InboxService`
(observer, queue, loop), :mod:`~hairpin_watch.intake` (safe open), :class:`~hairpin_watch.parts.
Parts` (a scan to its design's :class:`~hairpin_watch.processor.ScanProcessor`: measure, match,
decide, plan), :class:`~hairpin_watch.effects.Effects` (commit, file steps, what faults leave
owed), :class:`~hairpin_watch.outlet.Outlet`, :class:`~hairpin_watch.locking.CellLock`.

Faults (a folder or the journal that takes no writes, :mod:`hairpin_watch.faults`) never stop the
daemon: what could not be done is owed, said once, and caught up with back-off; new scans wait in
the inbox, in their order, while a program or the journal is owed.

Exactly-once: a scan's journal row and the program it completes are committed in one SQLite
transaction *before* any file is moved or written; the file effects are idempotent and replayed
from the journal at start (program files rewritten from their stored documents; a known file still
in the inbox is moved where its row says). So a kill at any point loses nothing and counts nothing
twice; the same content under any name has one effect (later copies are 'duplicate').
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any

from hairpin_watch import filing, intake, notices
from hairpin_watch.config import CONFIG_NAME, FOLDERS, CellConfig, load_config
from hairpin_watch.design import Design
from hairpin_watch.effects import Effects
from hairpin_watch.errors import UserError
from hairpin_watch.faults import FolderFault
from hairpin_watch.inbox import inbox_files, young
from hairpin_watch.journal import Journal, describe_counts, row_json
from hairpin_watch.locking import CellLock
from hairpin_watch.measure import Measurement, measure_file
from hairpin_watch.outlet import Outlet
from hairpin_watch.parts import Parts, config_stamp
from hairpin_watch.processor import Decision, NextProgram, ScanProcessor
from hairpin_watch.recorders import Recorders
from hairpin_watch.rejects import GEOMETRY_READ, BadScan, RejectKind, content_free

log = logging.getLogger(__name__)

LEVELS = {"INFO": logging.INFO, "WARN": logging.WARNING, "ERROR": logging.ERROR}


@dataclass
class Outcome:
    """What became of one scan file."""

    name: str
    sha256: str
    status: str  # accepted | rejected | duplicate
    run: int | None = None  # the run the scan was counted for
    reason: str | None = None  # why rejected / duplicate of what
    kind: RejectKind | None = None  # why a scan was rejected
    program_run: int | None = None  # the program this scan completed (None: none issued)
    recovered: bool = False  # decided earlier (a restart, a fault); only its filing was finished
    pending: str | None = None  # a step still owed (a fault) or why the entry is held in inbox/
    part: str | None = None  # the design (part type) an accepted scan was counted for


class Daemon:
    """One cell's daemon. Use from one thread (the observer only feeds a queue)."""

    def __init__(
        self,
        cell_dir: str | Path,
        *,
        metamodel: Any = None,
        measure: Callable[[Path], Measurement] = measure_file,
        today: Callable[[], date] = date.today,
        stop: threading.Event | None = None,
    ):
        self.cell_dir = Path(cell_dir)
        self.config: CellConfig = load_config(self.cell_dir)
        for folder in FOLDERS:
            if not self.config.folder(folder).is_dir():
                raise UserError(f"{self.cell_dir}: folder {folder}/ is missing (run init again)")
        self.inbox = self.config.folder("inbox")
        self.owners = intake.cell_owners(self.cell_dir)
        self.journal = Journal(self.config.journal_path)  # JournalDamaged: one line
        self.parts = Parts(self.config, self.journal, measure=measure, metamodel=metamodel)
        self.processor: ScanProcessor = next(iter(self.parts.processors.values()))
        self.design: Design = self.processor.design  # the first design (a one-design cell's)
        self.effects = Effects(self.config, self.journal, self.event, self.parts.params_dirs)
        self.recorder = Recorders(self.config, self.parts.processors, self.parts.params_dirs, today)
        self.outlet = Outlet.of(self.config)  # the OPC UA hand-off, with [opcua]
        if self.outlet is not None:
            self.effects.on_written = self.outlet.offer
        self._config_stamp = config_stamp(self.cell_dir)
        self.lock = CellLock(self.cell_dir)
        self._stop = stop if stop is not None else threading.Event()  # set: stop at the next scan
        self.started = False

    def event(
        self,
        level: str,
        text: str,
        run: int | None = None,
        scan_id: int | None = None,
        part: str | None = None,
    ) -> None:
        """One event: to the log and the part type's recording's text log (level INFO; WARN for
        a part left out, out of tolerance, an alarm; ERROR for a reject), at its scan if any."""
        log.log(LEVELS[level], text)
        self._record(self.recorder.event, text, level=level, run=run, scan_id=scan_id, part=part)

    def _record(self, what: Callable[..., None], *args: Any, **kwargs: Any) -> None:
        """A recorder call that must never stop the daemon (a failure is logged)."""
        try:
            what(*args, **kwargs)
        except Exception:
            log.exception("recording failed")

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> Daemon:
        """Lock the cell, check the journal, replay file effects, issue run 0 on a new cell, and
        make a backup of the journal."""
        if self.started:
            return self
        self.lock.acquire()
        self.journal.check()  # JournalDamaged: one line naming the previous copy
        intake.clear_intake(self.cell_dir / intake.INTAKE_DIR)
        if self.outlet is not None:  # OpcuaSetupError: a set-up mistake, one line, exit 2
            self.outlet.start([])
        self.effects.learn(self.processor)  # runs a kill kept, before any program is planned
        resumed = []
        for processor in self.parts.processors.values():
            runs = self.journal.runs(processor.part)
            if runs:
                resumed.append(self._resume(processor, [json.loads(r["program"]) for r in runs]))
            else:
                self._new_part(processor)
        if self.outlet is not None:  # idempotent: a crash between writing and offering
            for processor in self.parts.processors.values():
                self.outlet.offer(self.parts.newest(processor.part))
        self.started = True
        self.effects.owed_filing = True  # rows a kill left unfiled: filed when catching up
        latest = {p: self.parts.newest(p)["run"] for p in self.parts.processors}
        self.event(
            "INFO",
            f"started on {self.cell_dir} (part {', '.join(latest)}, latest run "
            f"{', '.join(map(str, latest.values()))}, journal "
            f"{describe_counts(self.journal.counts(), 'empty')})",
            run=max(latest.values()),
        )
        held = self.journal.held_entries()
        if held:
            names = ", ".join(r["name"] for r in held[:5])
            self.event("WARN", f"{len(held)} entr(y/ies) held in inbox/ (cannot leave): {names}")
        for document in resumed:  # a restart: show the programs in force in this recording too
            self.recorder.program(document, at_scan=self.journal.last_scan_id())
        self.recorder.flush()
        self.effects.backup()
        return self

    def _new_part(self, processor: ScanProcessor) -> None:
        """Issue a design's run 0 (a new cell, or a design added)."""
        folder = self.effects.params_dir(processor.part)
        self.parts.check_not_replaced(processor.part)
        stray = filing.stray_programs(folder) if folder.is_dir() else []
        if stray:
            raise UserError(
                f"{folder} holds programs the journal does not know "
                f"({', '.join(stray[:3])}); move them away or restore "
                f"{self.config.journal_path.name}"
            )
        first = processor.first_program()
        with self.effects.commit():
            self.journal.add_run(
                0, state=first.state, program=first.document, created_at=first.created
            )
        self.effects.deliver([first.document])
        self._say(notices.first_program(first.document, len(self.parts.processors) > 1), first)
        self.recorder.program(first.document)

    def _resume(self, processor: ScanProcessor, documents: list[dict[str, Any]]) -> dict:
        last, design = documents[-1], processor.design
        if last["part"] != design.name or len(last["operations"]) != len(design.bends):
            raise UserError(
                f"the design of part {design.name} is no longer the one the journal's programs "
                f"were made for (part {last['part']}, {len(last['operations'])} bends); start a "
                "new cell folder"
            )
        change = processor.die_change(self.journal.latest_run(processor.part))
        if change is not None:  # the design's die changed since: a new run, see die_change
            documents.append(self.effects.issue_after(last["run"], *change))
        self.effects.deliver(documents)  # only missing or partial files; owed on a fault
        return last

    def check_config(self) -> None:
        """Take in a design added to ``cell.toml`` while running (its run 0 is issued); any
        other change is said to need a restart. Called by the watch loop each turn."""
        stamp = config_stamp(self.cell_dir)
        if stamp == self._config_stamp:
            return
        self._config_stamp, part = stamp, None
        try:
            added, others = self.parts.reload()
            for processor in added:
                part = processor.part
                self.effects.params_dirs[part] = self.parts.types[part].params_dir
                self._new_part(processor)
                self.event("INFO", f"design {part} added from {CONFIG_NAME}")
        except (UserError, FolderFault) as exc:
            if part is not None:  # its run 0 could not be issued: tried again next turn
                self.parts.forget(part)
                self._config_stamp = None
            self.event("WARN", f"{CONFIG_NAME} changed, not taken in: {exc}")
            return
        if others:
            self.event("WARN", f"{CONFIG_NAME} changed ({others}): restart the daemon to apply it")

    def close(self) -> None:
        """Stop the OPC UA hand-off, close the recording and the journal, release the cell."""
        try:
            if self.outlet is not None:
                self.outlet.close()
            self.recorder.close()
        finally:
            self.journal.close()
            self.lock.release()

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # one scan ------------------------------------------------------------------------------
    def process_file(self, path: str | Path) -> Outcome | None:
        """Take one inbox entry: check and open it safely, journal it, maybe issue the next
        program, move it to archive/ or rejected/, record it. None when the entry is gone or
        held. FolderFault when the journal or an owed program takes no writes (the entry stays
        in the inbox, undecided); a later step's fault leaves the Outcome ``pending``."""
        if not self.started:
            self.start()
        path = Path(path)
        try:
            entry = os.lstat(path)
        except FileNotFoundError:
            return None
        if self.journal.is_held(path.name, entry):
            return None
        fault = self.effects.deliver()  # an owed program first: the next scan may belong to it
        if fault is not None:
            raise fault
        try:
            scan = intake.open_scan(
                path,
                owners=self.owners,
                max_bytes=self.config.max_scan_bytes,
                intake_dir=self.cell_dir / intake.INTAKE_DIR,
            )
        except FileNotFoundError:
            return None
        except intake.Refused as refused:
            return self._take_refused(path, refused)
        with scan:
            return self._take(scan)

    def _take(self, scan: intake.ScanFile) -> Outcome:
        path, sha, name = scan.path, scan.sha256, scan.path.name
        known = self.journal.unfiled(name, sha)
        if known is not None:
            return self._finish_known(path, known)
        first = self.journal.first_by_sha(sha)
        if first is not None:
            return self._duplicate(path, sha, first)
        self.event("INFO", f"scan {name} taken (sha256 {sha[:12]})")
        try:
            decision = self.parts.decide(scan.read_path, name, sha)
        except BadScan as bad:
            shown = scan.read_path if bad.kind in GEOMETRY_READ else None
            return self._reject(path, sha, bad.kind, content_free(bad.reason), shown)
        except Exception as exc:  # a defect must not stop the cell: reject, traceback logged
            log.exception("internal error on %s:", name)
            reason = content_free(f"internal error: {type(exc).__name__}: {exc}")
            return self._reject(path, sha, RejectKind.INTERNAL_ERROR, reason)
        return self._accept(scan, decision)

    def _take_refused(self, path: Path, refused: intake.Refused) -> Outcome | None:
        """An entry rejected unread (not a file, another user's, too large): journalled once."""
        known = self.journal.known(path.name, refused.key)
        if known is not None:
            return self._finish_known(path, known) if known["filed_at"] is None else None
        return self._reject(path, refused.key, refused.kind, refused.reason)

    def _duplicate(self, path: Path, sha: str, first: sqlite3.Row) -> Outcome:
        """The same content as an earlier scan: journaled, filed beside the first, no effect."""
        name = path.name
        reason = f"same content as {first['name']} ({first['status']})"
        with self.effects.commit():
            scan_id = self.journal.add_scan(
                name=name,
                sha256=sha,
                status="duplicate",
                run=first["run"],
                duplicate_of=first["id"],
                features={"kind": RejectKind.DUPLICATE, "of_status": first["status"]},
                error=reason,
                design=first["design"],
            )
        bad = first["status"] == "rejected"  # bad content stays with the rejects
        reject = (RejectKind.DUPLICATE, f"{reason}: {first['error']}") if bad else None
        _, pending = self.effects.file_away(path, key=sha, scan_id=scan_id, reject=reject)
        self.event("INFO", f"duplicate {name}: {reason}; no effect", first["run"], scan_id)
        self.recorder.flush()
        return Outcome(name, sha, "duplicate", run=first["run"], reason=reason, pending=pending)

    def _reject(
        self, path: Path, key: str, kind: RejectKind, reason: str, shown: Path | None = None
    ) -> Outcome:
        name = path.name
        with self.effects.commit():
            scan_id = self.journal.add_scan(
                name=name, sha256=key, status="rejected", error=reason, features={"kind": kind}
            )
        if shown is not None:
            self._record(self.recorder.rejected, scan_id=scan_id, path=shown, text=name)
        _, pending = self.effects.file_away(path, key=key, scan_id=scan_id, reject=(kind, reason))
        self.event(
            "ERROR", f"rejected {name} [{kind}]: {reason}; program unchanged", scan_id=scan_id
        )
        self.recorder.flush()
        return Outcome(name, key, "rejected", reason=reason, kind=kind, pending=pending)

    def _accept(self, scan: intake.ScanFile, decision: Decision) -> Outcome:
        path, sha, part = scan.path, scan.sha256, decision.part
        name, run, close = path.name, decision.run, decision.close
        note = self.parts.note(run, part) if close is None else ""
        features = decision.match.features()
        features["measure_s"] = round(decision.measurement.seconds, 4)
        features["wire_mm"] = decision.measurement.analysis.get("wire")
        features["verdict"] = decision.verdict.to_json()
        with self.effects.commit():  # the scan and the program it completes: all or nothing
            scan_id = self.journal.add_scan(
                name=name, sha256=sha, status="accepted", run=run, features=features, design=part
            )
            if close is not None:
                ids = close.part_ids + [scan_id]
                self.journal.mark_outliers([i for i, o in zip(ids, close.left_out) if o])
                self.journal.close_run(run, close.closing, design=part)
                nxt = close.program
                self.journal.add_run(
                    run + 1, state=nxt.state, program=nxt.document, created_at=nxt.created
                )
        # file effects after the commit (owed on a fault, replayed at start after a kill)
        owed = None if close is None else self.effects.deliver([close.program.document])
        _, stays = self.effects.file_away(path, key=sha, scan_id=scan_id)
        pending = stays if owed is None else str(owed)
        dev = ", ".join(f"{d:+.3f}" for d in decision.match.deviation_deg)
        gaps = "".join(f"; not measured: {r}" for r in decision.measurement.unmeasured)
        self.event(
            "INFO" if decision.verdict.ok and not gaps else "WARN",
            f"accepted {name} for {part} run {run} ({decision.match.direction}): deviation [{dev}] "
            f"deg, {decision.verdict.text}{note}{gaps}",
            run=run,
            scan_id=scan_id,
            part=part,
        )
        self._record(
            self.recorder.scan,
            part=part,
            run=run,
            measurement=decision.measurement,
            match=decision.match,
            name=name,
            path=scan.read_path,
            scan_id=scan_id,
            verdict=features["verdict"],
        )
        if close is not None:
            self.effects.learn(self.processor)
            self._announce(run, close.program, close.closing["events"])
            self._record(self.recorder.spc, self.journal, part)
            self.effects.backup(when_older_than_s=60 * self.config.journal["backup_every_min"])
        self.recorder.flush()
        program_run = None if close is None else close.program.document["run"]
        return Outcome(
            name, sha, "accepted", run=run, program_run=program_run, pending=pending, part=part
        )

    def _announce(self, run: int, issued: NextProgram, events: list[str]) -> None:
        """Log and record a program issued from ``run``'s parts."""
        self._say(notices.program_issued(run, issued.document, events), issued)
        self.recorder.program(issued.document)

    def _say(self, lines: list[notices.Notice], issued: NextProgram) -> None:
        for level, text, run in lines:
            self.event(level, text, run=run, part=issued.document["part"])

    def _finish_known(self, path: Path, row: sqlite3.Row) -> Outcome:
        """An entry the journal decided earlier (before a restart, or a fault): file it."""
        status = row["status"]
        feats = row_json(row, "features") or {}
        reject = None
        if status == "rejected" or feats.get("of_status") == "rejected":
            reject = (feats.get("kind", "unknown"), row["error"])
        _, pending = self.effects.file_away(
            path, key=row["sha256"], scan_id=row["id"], reject=reject, resume=True
        )
        if pending is None:
            self.event("INFO", f"{row['name']} was {status} earlier; now filed")
        return Outcome(
            row["name"],
            row["sha256"],
            status,
            run=row["run"],
            reason=row["error"],
            recovered=True,
            pending=pending,
        )

    def catch_up(self) -> None:
        """Do what faults left owed: program files first, then the decided entries still in the
        inbox (an entry gone meanwhile is marked filed). Stops at the first step still failing."""
        if self.effects.deliver() is not None or not self.effects.owed_filing:
            return
        self.effects.owed_filing = False
        for row in self.journal.unfiled_rows():
            path = self.inbox / row["name"]
            if not os.path.lexists(path):
                self.effects.mark_filed(row["id"])
                continue
            try:
                self.process_file(path)
            except FolderFault:
                self.effects.owed_filing = True
            if self.effects.owed_filing:
                return

    # the inbox -----------------------------------------------------------------------------
    def process_backlog(self) -> list[Outcome]:
        """Process what is in the inbox now, oldest first; a file changed within the settle time
        may still be written, so it is taken once it has settled. Stops at a fault that makes new
        scans wait (said in the log; the rest stays in the inbox)."""
        outcomes = []
        for path in inbox_files(self.inbox, self.config.watch):
            while young(path, self.config.watch) and not self._stop.is_set():
                time.sleep(0.05)
            if self._stop.is_set():
                break
            try:
                out = self.process_file(path)
            except FolderFault:
                break
            if out is not None:
                outcomes.append(out)
        self.catch_up()  # rows whose entry is gone, steps a fault left owed
        return outcomes

    def stop(self) -> None:
        """Ask :meth:`run` to return after the scan in hand (thread- and signal-safe)."""
        self._stop.set()

    def run(
        self, *, install_signals: bool = True, on_ready: Callable[[], None] | None = None
    ) -> int:
        """Watch the inbox until :meth:`stop` or SIGTERM/SIGINT (:class:`~hairpin_watch.service.
        InboxService`). Returns 0."""
        from hairpin_watch.service import InboxService

        if install_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, lambda *_: self._stop.set())
        self.start()
        try:
            InboxService(self, self._stop).run(on_ready=on_ready)
        finally:
            self.event("INFO", "stopped: journal and recording flushed")
            self.close()
        return 0

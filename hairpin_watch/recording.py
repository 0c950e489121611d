"""The Rerun recording of a cell: one recording per cell and day, for review in the viewer.

Recording id ``<cell>-<YYYY-MM-DD>``, file ``recordings/<cell>-<YYYY-MM-DD>.rrd``. A restart on the
same day cannot append to a finished .rrd, so it writes ``<cell>-<YYYY-MM-DD>.<k>.rrd`` with the
same recording id; the viewer merges files of one recording id. Flushed after every scan; closing
(SIGTERM) flushes and writes the footer. Segments a crash left without a footer are repaired before
a new one starts (:mod:`hairpin_watch.segments`).

The recording never stops the daemon: rerun writes each segment through a pipe whose reader is
ours (:class:`~hairpin_watch.segment_writer.SegmentWriter`), so a write that fails (disk full,
read-only, no permission, I/O error) fails our copy, not rerun. The recording then stops with one
log line, events are dropped (counted), and once ``recordings/`` takes a write again (tried with
back-off) a new segment starts, after the cut-off one was repaired.

Timelines: ``scan`` (the journal id of a scan: every part a step; the review layout opens on it),
``run`` (the run a scan counts for / a program is for), ``wall_time``. What is logged, where and how
it looks: :mod:`hairpin_watch.review_layout` (the default blueprint, entity paths, styles),
:mod:`hairpin_watch.review_series` (per-bend series, the program table, SPC points) and
:mod:`hairpin_watch.scanview` (the part in 3-D). Size: the mesh (decimated by vertex clustering,
``mesh_cell_mm``) is logged only for a part out of tolerance, a part left out of its run's mean
(when the run's program says so, at the part's own scan), a reject whose geometry was read
(:meth:`Recorder.rejected`) and every ``mesh_every``-th scan; other
parts log their centerline and elements (a few KiB). A closed segment is compacted (``rerun rrd
optimize``, :func:`hairpin_watch.segments.compact`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, date, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hairpin_watch import segments, spc
from hairpin_watch.faults import FIRST_RETRY_S, MAX_RETRY_S, describe, probe_writable
from hairpin_watch.review_layout import log_styles, review_blueprint
from hairpin_watch.review_series import (
    log_left_out,
    log_program,
    log_scan_series,
    log_spc_point,
    spc_points_to_log,
)
from hairpin_watch.scanview import (
    decimate_mesh,
    eye_of,
    log_mesh,
    log_nominal,
    log_part,
    log_rejected,
    nominal_centerline,
    read_mesh,
)
from hairpin_watch.segment_writer import SegmentWriter

if TYPE_CHECKING:
    from rerun import RecordingStream

log = logging.getLogger(__name__)

APPLICATION_ID = "hairpin-watch"
FLUSH_TIMEOUT_S = 5.0  # a flush waits this long for the file writer, then the recording stops
MAX_PENDING = 64  # parts kept for their meshes until their run closes


class Recorder:
    """Writes the cell's recording. One thread (the daemon's) uses it.

    ``down`` is None while it records, else why it stopped; ``dropped`` counts the events
    dropped since. ``clock``: monotonic seconds (the retry back-off)."""

    def __init__(
        self,
        folder: str | Path,
        cell: str,
        *,
        mesh_cell_mm: float = 0.6,
        mesh_every: int = 20,
        reference_deg: Sequence[float] | np.ndarray = (),
        tolerance_deg: Sequence[float] | np.ndarray = (),
        nominal_mm: np.ndarray | None = None,
        enabled: bool = True,
        compact: bool = True,
        today: Callable[[], date] = date.today,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.today = today  # the local calendar day; a new day starts a new recording
        self.clock = clock
        self.folder = Path(folder)
        self.cell = cell
        self.mesh_cell_mm = float(mesh_cell_mm)
        self.mesh_every = int(mesh_every)
        self.reference_deg = np.asarray(reference_deg, float)
        self.tolerance_deg = np.asarray(tolerance_deg, float)
        if len(self.tolerance_deg) != len(self.reference_deg):
            raise ValueError("one tolerance per reference bend")
        self.nominal_mm = nominal_mm
        self.enabled = enabled
        self.compact = compact  # a closed segment is compacted (rerun rrd optimize)
        self._pending: dict[
            str, _Part
        ] = {}  # this run's parts, until its program says who was left out
        self._spc_logged: dict[int, bool] = {}
        self._scan_id = 0
        self._part_paths: list[str] = []  # what the last part logged under /part
        self.rec: RecordingStream | None = None
        self.writer: SegmentWriter | None = None
        self.day: date | None = None
        self.path: Path | None = None
        self.down: str | None = None
        self.dropped = 0
        self._down_since_s = 0.0
        self._retry_at_s = 0.0
        self._retry_delay_s = FIRST_RETRY_S
        self._repaired = False  # marked segments repaired since the recording (re)started

    @classmethod
    def for_cell(
        cls,
        config: Any,
        design: Any,
        tolerance_deg: np.ndarray,
        *,
        name: str | None = None,
        today: Callable[[], date] = date.today,
    ) -> Recorder:
        """The recorder of a cell (its cell.toml ``[recording]``, its design's bends, their
        tolerances (n,) deg and nominal centerline); ``name``: the recording's (default: the
        cell's)."""
        rc = config.recording
        return cls(
            config.folder("recordings"),
            name or config.name,
            mesh_cell_mm=rc["mesh_cell_mm"],
            mesh_every=rc["mesh_every"],
            reference_deg=[b.angle_deg for b in design.bends],
            tolerance_deg=tolerance_deg,
            nominal_mm=nominal_centerline(design.elements, design.wire),
            enabled=rc["enabled"],
            today=today,
        )

    # stream management ---------------------------------------------------------------------
    def blueprint(self) -> Any:
        """The review layout (:func:`hairpin_watch.review_layout.review_blueprint`)."""
        return review_blueprint(self.tolerance_deg.tolist(), eye=eye_of(self.nominal_mm))

    def recording_id(self, day: date) -> str:
        return f"{self.cell}-{day.isoformat()}"

    def _open(self, day: date) -> None:
        import rerun as rr

        self.close()
        self.folder.mkdir(parents=True, exist_ok=True)
        if not self._repaired:  # before the new segment: the ones a crash cut off
            segments.repair_open_segments(self.folder)
            self._repaired = True
        rid = self.recording_id(day)
        path = self.folder / f"{rid}.rrd"
        k = 1
        while path.exists():
            path = self.folder / f"{rid}.{k}.rrd"
            k += 1
        segments.mark_open(path)
        writer = SegmentWriter(path)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
        rec.save(writer.sink_path, default_blueprint=self.blueprint())
        rec.log("/cell", rr.TextDocument(f"cell {self.cell}, recording {rid}"), static=True)
        log_styles(rec, self.tolerance_deg.tolist())
        log_nominal(rec, self.nominal_mm)
        self.rec, self.writer, self.day, self.path = rec, writer, day, path
        segments.writing(path, True)  # not a segment a crash cut off (a part type beside it)

    def _stream(self, run: int | None) -> RecordingStream | None:
        """The stream for today (rotating at midnight, local time), with times set; None while
        the recording is off or stopped (the event is dropped)."""
        if not self.enabled:
            return None
        if (self.down is not None and not self._may_resume()) or not self._ensure_open():
            self.dropped += 1
            return None
        rec = self.rec
        assert rec is not None
        rec.set_time("wall_time", timestamp=datetime.now(UTC))
        if run is not None:
            rec.set_time("run", sequence=int(run))
        return rec

    def _stop(self, error: BaseException) -> None:
        """The recording cannot go on: say so once, drop the stream (its segment keeps its
        marker and is repaired when the recording resumes), retry with back-off."""
        if self.down is None:
            cause = None if isinstance(error, OSError) else probe_writable(self.folder)
            log.warning(
                "recording stopped: %s%s; events are dropped until %s/ takes writes again",
                describe(error),
                "" if cause is None else f" ({self.folder.name}/: {describe(cause)})",
                self.folder.name,
            )
            self._down_since_s = self.clock()
        self.down = describe(error)
        self._let_go()
        self._repaired = False
        self._retry_at_s = self.clock() + self._retry_delay_s
        self._retry_delay_s = min(MAX_RETRY_S, 2 * self._retry_delay_s)

    def _may_resume(self) -> bool:
        """A stopped recording may start again: its retry time has come and the folder takes a
        write."""
        if self.clock() < self._retry_at_s:
            return False
        if probe_writable(self.folder) is not None:
            self._retry_at_s = self.clock() + self._retry_delay_s
            self._retry_delay_s = min(MAX_RETRY_S, 2 * self._retry_delay_s)
            return False
        return True

    def _ensure_open(self) -> bool:
        """Today's segment is open (started now if needed); False when it cannot start."""
        today = self.today()
        if self.rec is None or today != self.day:
            try:
                self._open(today)
            except Exception as exc:  # a folder that takes no writes, or the CLI missing
                self._stop(exc)
                return False
            self._resumed()
        return True

    def retry(self) -> None:
        """A stopped recording whose retry time has come starts a new segment if the folder
        takes writes (the daemon calls this between scans, so it resumes without an event)."""
        if self.down is not None and self.enabled and self._may_resume() and self._ensure_open():
            self.flush()

    def _resumed(self) -> None:
        if self.down is not None:
            log.info(
                "recording resumed in %s after %.1f s (%d event(s) dropped)",
                self.path.name if self.path else "?",
                self.clock() - self._down_since_s,
                self.dropped,
            )
        self.down, self.dropped, self._retry_delay_s = None, 0, FIRST_RETRY_S

    def _let_go(self) -> None:
        """Disconnect the stream and close its segment file (the pipe is always drained, so
        this never waits on the disk)."""
        rec, writer = self.rec, self.writer
        self.rec, self.writer, self.day = None, None, None
        try:
            if rec is not None:
                rec.disconnect()
        finally:
            if writer is not None:
                writer.close()
                segments.writing(writer.path, False)

    def flush(self) -> None:
        """Hand what was logged to the file; a failure stops the recording (:meth:`_stop`)."""
        if self.rec is None or self.writer is None:
            return
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            self.writer.sync(FLUSH_TIMEOUT_S)
        except Exception as exc:  # the file's OSError, a timeout
            self._stop(exc)

    def close(self) -> None:
        """Flush and write the footer (a clean file for `rerun rrd verify`)."""
        if self.rec is None:
            return
        self.flush()
        if self.rec is None:  # the flush failed: the segment is repaired later
            return
        writer = self.writer
        self._let_go()
        if self.path is not None and writer is not None and writer.error is None:
            if segments.has_footer(self.path):
                problem = segments.compact(self.path) if self.compact else None
                if problem is not None:
                    log.warning("recording %s not compacted: %s", self.path.name, problem)
                segments.mark_closed(self.path)

    # logging -------------------------------------------------------------------------------
    def _at_scan(self, rec: RecordingStream, scan_id: int | None) -> None:
        if scan_id is not None:
            self._scan_id = int(scan_id)
        rec.set_time("scan", sequence=self._scan_id)

    def event(
        self, text: str, level: str = "INFO", run: int | None = None, scan_id: int | None = None
    ) -> None:
        """One line of the event log (INFO, WARN or ERROR) at ``scan_id`` (else the last scan)."""
        import rerun as rr

        rec = self._stream(run)
        if rec is None:
            return
        self._at_scan(rec, scan_id)
        rec.log("/log", rr.TextLog(text, level=getattr(rr.TextLogLevel, level, level)))

    def scan(
        self,
        *,
        run: int,
        measurement: Any,
        match: Any,
        name: str,
        path: str | Path | None = None,
        scan_id: int | None = None,
        verdict: dict[str, Any] | None = None,
    ) -> None:
        """One accepted scan at its journal id on the ``scan`` timeline: the per-bend points
        against the tolerance, the part in 3-D (the mesh for a part out of tolerance and every
        ``mesh_every``-th scan, else kept until the run's program says whether it was left out),
        ``path``: where the scan file is now (its triangles), else the analysis' points."""
        rec = self._stream(run)
        if rec is None:
            return
        self._at_scan(rec, scan_id)
        elements = match.elements if match is not None else measurement.elements
        bends = [e for e in elements if e.get("kind") == "B"]
        errors = (verdict or {}).get("bend_error_deg") or (
            [] if match is None else [float(d) for d in match.deviation_deg]
        )
        ok = bool((verdict or {}).get("in_tolerance", True))
        n = min(len(errors), len(self.tolerance_deg))
        if n:
            log_scan_series(
                rec,
                run=run,
                bend_error_deg=errors[:n],
                tolerance_deg=self.tolerance_deg,
                bends=bends,
                in_tolerance=ok,
            )
        part = _Part(self._scan_id, run, errors[:n], measurement, path)
        wants_mesh = not ok or (self.mesh_every > 0 and self._scan_id % self.mesh_every == 0)
        self._part_paths = log_part(
            rec,
            centerline_mm=measurement.centerline_mm,
            elements=elements,
            reversed_scan=match is not None and match.direction == "reverse",
            reference_deg=self.reference_deg if n else np.zeros(len(bends)),
            tolerance_deg=self.tolerance_deg if n else np.full(len(bends), np.inf),
            nominal_mm=self.nominal_mm,
            mesh=part.mesh(self.mesh_cell_mm) if wants_mesh else None,
        )
        if not wants_mesh:
            self._pending[name] = part
            while len(self._pending) > MAX_PENDING:
                self._pending.pop(next(iter(self._pending)))

    def rejected(self, *, scan_id: int, path: str | Path, text: str) -> None:
        """A rejected scan whose file holds triangles: its (decimated) mesh, red, instead of the
        last part, turned as scanned but centred on the nominal (``text`` labels it)."""
        rec = self._stream(None)
        if rec is None:
            return
        self._at_scan(rec, scan_id)
        soup = read_mesh(path)
        if soup is not None:
            v, f = decimate_mesh(*soup, self.mesh_cell_mm)
            if self.nominal_mm is not None:  # no fit for a reject: at least in the view
                v = v + (self.nominal_mm.mean(axis=0) - v.mean(axis=0)).astype(v.dtype)
            log_rejected(rec, (v, f), f"REJECTED {text} (as scanned)", hide=self._part_paths)

    def program(self, document: dict[str, Any], at_scan: int | None = None) -> None:
        """A program at the scan that completed its run (``at_scan``, else the last scan): the
        die angles, the batch estimate, the program table; its left-out parts marked at their
        own scans, with their meshes."""

        rec = self._stream(document["run"])
        if rec is None:
            return
        self._at_scan(rec, at_scan)
        log_program(rec, document)
        for entry in document.get("scans", []):
            part = self._pending.pop(entry["name"], None)
            if part is None or not entry.get("left_out"):
                continue
            rec.set_time("scan", sequence=part.scan_id)
            rec.set_time("run", sequence=part.run)
            log_left_out(rec, part.errors, entry.get("left_out_bops"))
            mesh = part.mesh(self.mesh_cell_mm)
            if mesh is not None:
                log_mesh(rec, mesh)
        self._at_scan(rec, None)
        rec.set_time("run", sequence=int(document["run"]))

    def spc(self, journal: Any, tolerance_deg: np.ndarray, design: str | None = None) -> None:
        """The SPC charts' new points of part type ``design`` (every part's when None;
        :func:`hairpin_watch.spc.from_journal`; each run's at its last part's scan)."""
        rec = self._stream(None)
        if rec is None:
            return
        chart = spc.from_journal(journal, tolerance_deg, design)
        for point in spc_points_to_log(chart, self._spc_logged):
            if point.scan_id is None:
                continue
            rec.set_time("scan", sequence=point.scan_id)
            rec.set_time("run", sequence=point.run)
            log_spc_point(rec, point)
        self._at_scan(rec, None)


@dataclass
class _Part:
    """A part logged without its mesh, kept until its run's program says if it was left out."""

    scan_id: int
    run: int
    errors: list[float]
    measurement: Any
    path: str | Path | None

    def mesh(self, cell_mm: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The decimated mesh to log: the scan's triangles, else None (a point cloud)."""
        v, f = self.measurement.vertices_mm, self.measurement.faces
        if f is None and self.path is not None:
            soup = read_mesh(self.path)
            if soup is not None:
                v, f = soup
        if v is None or f is None or not len(f):
            return None
        return decimate_mesh(v, f, cell_mm)

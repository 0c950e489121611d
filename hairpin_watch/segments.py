"""Recording segments on disk: the ones a crash left without a footer, and their repair.

A segment is one ``.rrd`` file of the cell's recording (:class:`hairpin_watch.recording.Recorder`).
Before a segment is started a marker ``.<segment>.open`` is made beside it, and it is removed once
the footer is written, so a marker left behind names a segment that a ``kill -9``, a power cut or a
full disk cut off (``rerun rrd verify``: "Missing RRD footer"; ``rerun rrd print`` still reads it).

:func:`repair_open_segments` runs before a new segment starts. Each marked segment that fails
``rerun rrd verify`` is rewritten with a footer by ``rerun rrd migrate``, which keeps the original
as ``<segment stem>.backup.rrd``; the backup is deleted only once the rewrite verifies. An
interrupted repair starts again from the backup. A segment that cannot be repaired is set aside in
``recordings/damaged/`` with a log line, never deleted; one that cannot be repaired for want of
space keeps its marker and is repaired later.

:func:`compact` rewrites a segment just closed with its chunks merged (``rerun rrd optimize``)
into ``.<segment>.compacting``, verifies it and renames it over the segment; the marker goes only
after that, so a kill meanwhile leaves the original, still marked (verified clean at the next
start, which also deletes the cut-off rewrite).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

log = logging.getLogger(__name__)

DAMAGED_DIR = "damaged"
MARKER_SUFFIX = ".open"
COMPACTING_SUFFIX = ".compacting"
CLI_TIMEOUT_S = 300.0
#: a repair needs room for the rewrite beside the original
SPARE_BYTES = 1 << 20
#: how an .rrd file with a footer ends (rerun 0.2x file format: magic "RRF2FOOT", version 1)
FOOTER_TRAILER = b"RRF2FOOT\x01\x00\x00\x00"

Outcome = Literal["clean", "repaired", "set-aside", "later", "gone"]

#: The segments this process is writing now (absolute paths). A cell has a recorder per part
#: type, each repairing the marked segments when it starts: the second to start must not take the
#: first's live segment (marked, no footer yet) for one a crash cut off. It did: it rewrote it and
#: deleted the file the first went on writing into.
_live: set[str] = set()


@dataclass(frozen=True)
class Repair:
    """What became of one marked segment; ``detail`` says why (verify's message)."""

    segment: Path
    outcome: Outcome
    detail: str = ""


def has_footer(segment: Path) -> bool:
    """The file ends with an RRD footer's trailer (``RRF2FOOT`` + version): a cheap look at a
    segment just closed; :func:`verify` is the real check."""
    try:
        with open(segment, "rb") as handle:
            handle.seek(-len(FOOTER_TRAILER), os.SEEK_END)
            return handle.read() == FOOTER_TRAILER
    except OSError:
        return False


def marker(segment: Path) -> Path:
    return segment.with_name(f".{segment.name}{MARKER_SUFFIX}")


def mark_open(segment: Path) -> None:
    """Say a segment is being written (before it is started)."""
    marker(segment).touch()


def mark_closed(segment: Path) -> None:
    """Say a segment is complete (after its footer is written)."""
    marker(segment).unlink(missing_ok=True)


def writing(segment: Path, live: bool) -> None:
    """Say this process writes ``segment`` now (True: a recorder's stream is on it) or no longer
    (False: its stream let go, the footer written or not); :func:`open_segments` leaves a live
    one alone."""
    key = os.path.abspath(segment)
    if live:
        _live.add(key)
    else:
        _live.discard(key)


def open_segments(folder: Path) -> list[Path]:
    """The segments whose marker is still there, by name, but for those this process is
    writing (:func:`writing`)."""
    if not folder.is_dir():
        return []
    return sorted(
        segment
        for segment in (
            folder / p.name[1 : -len(MARKER_SUFFIX)]
            for p in folder.iterdir()
            if p.name.startswith(".") and p.name.endswith(".rrd" + MARKER_SUFFIX)
        )
        if os.path.abspath(segment) not in _live
    )


def backup_of(segment: Path) -> Path:
    """Where ``rerun rrd migrate`` keeps the original: ``<stem>.backup.rrd``."""
    return segment.with_name(f"{segment.stem}.backup.rrd")


def rerun_cli() -> str:
    """The rerun command-line binary shipped in the rerun-sdk wheel (or ``rerun`` on PATH)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        binary = Path(next(iter(spec.submodule_search_locations))) / "rerun"
        if binary.is_file():
            return str(binary)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun command-line tool (pip package rerun-sdk)")
    return found


def _rrd(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [rerun_cli(), "rrd", *args],
        capture_output=True,
        text=True,
        timeout=CLI_TIMEOUT_S,
        env={**os.environ, "RUST_LOG": "error"},
    )


def verify(segment: Path) -> str | None:
    """None when ``rerun rrd verify`` passes, else its message (one line)."""
    done = _rrd("verify", str(segment))
    if done.returncode == 0:
        return None
    lines = [ln.strip() for ln in (done.stderr + done.stdout).splitlines() if ln.strip()]
    problems = [ln for ln in lines if not ln.startswith("Error: Verification failed")]
    first = (problems or lines or ["verify failed"])[0]
    return first.replace(f'"{segment}": ', "").replace(f'"{segment}"', segment.name)


def repair(segment: Path) -> Repair:
    """Verify one marked segment; rewrite it with a footer or set it aside (module docstring)."""
    backup = backup_of(segment)
    if backup.exists():  # an interrupted repair: the backup is the original
        os.replace(backup, segment)
    if not segment.exists():
        mark_closed(segment)
        return Repair(segment, "gone")
    problem = verify(segment)
    if problem is None:
        mark_closed(segment)
        return Repair(segment, "clean")
    if shutil.disk_usage(segment.parent).free < segment.stat().st_size + SPARE_BYTES:
        return Repair(segment, "later", f"{problem}; no room to rewrite it now")
    done = _rrd("migrate", str(segment))
    after = verify(segment) if done.returncode == 0 else (done.stderr.strip() or "migrate failed")
    if after is None:
        backup.unlink(missing_ok=True)
        mark_closed(segment)
        return Repair(segment, "repaired", problem)
    if backup.exists():
        os.replace(backup, segment)
    _set_aside(segment)
    return Repair(segment, "set-aside", f"{problem}; rewriting failed: {after.splitlines()[0]}")


def compact(segment: Path) -> str | None:
    """Rewrite a closed segment with its chunks compacted (``rerun rrd optimize``: ``rrd stats``
    then reports no unoptimized layout; a daemon logs many small chunks). The rewrite goes to a
    temporary file beside it, verified, then renamed over the segment, so a failure or a kill
    leaves the segment as it was. None when done, else why not (one line)."""
    if shutil.disk_usage(segment.parent).free < segment.stat().st_size + SPARE_BYTES:
        return "no room to rewrite it"
    tmp = compacting(segment)
    try:
        done = _rrd("optimize", str(segment), "-o", str(tmp))
        problem = (
            (done.stderr.strip().splitlines() or ["optimize failed"])[-1]
            if done.returncode
            else None
        )
        if problem is None:
            problem = verify(tmp)
        if problem is None:
            os.replace(tmp, segment)
        return problem
    finally:
        tmp.unlink(missing_ok=True)


def compacting(segment: Path) -> Path:
    """Where :func:`compact` writes the rewrite: a hidden name that no ``*.rrd`` matches."""
    return segment.with_name(f".{segment.name}{COMPACTING_SUFFIX}")


def _set_aside(segment: Path) -> Path:
    folder = segment.parent / DAMAGED_DIR
    folder.mkdir(exist_ok=True)
    target, k = folder / segment.name, 1
    while target.exists():
        target, k = folder / f"{segment.stem}.{k}{segment.suffix}", k + 1
    os.replace(segment, target)
    mark_closed(segment)
    return target


def repair_open_segments(folder: Path) -> list[Repair]:
    """Repair every marked segment in ``folder`` (see :func:`repair`), each with a log line
    unless it was clean."""
    results = []
    if folder.is_dir():  # a rewrite a kill cut off: the segment beside it is the original
        for stale in folder.glob(f".*.rrd{COMPACTING_SUFFIX}"):
            stale.unlink(missing_ok=True)
    for segment in open_segments(folder):
        result = repair(segment)
        results.append(result)
        name = segment.name
        if result.outcome == "repaired":
            log.info(
                "recording segment %s had no footer (%s): rewritten with one", name, result.detail
            )
        elif result.outcome == "set-aside":
            log.warning(
                "recording segment %s cannot be repaired (%s): set aside in %s/",
                name,
                result.detail,
                DAMAGED_DIR,
            )
        elif result.outcome == "later":
            log.warning("recording segment %s not repaired yet: %s", name, result.detail)
    return results

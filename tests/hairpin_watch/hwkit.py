"""Helpers for the daemon tests: cell folders, real synthetic scans, a daemon in a subprocess."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import date
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
DESIGNS = REPO / "samples" / "designs"
PAPER = DESIGNS / "paper_3x60.json"
SPATIAL = DESIGNS / "spatial_4bend.json"
PY = sys.executable


def make_cell(
    root: Path,
    design: Path = PAPER,
    *,
    parts_per_run: int = 1,
    observer: str = "native",
    name: str = "cell-t",
    **sections: dict[str, Any],
) -> Path:
    from hairpin_watch.cellfolder import create_cell

    cell = root / name
    overrides = {"recording": {"mesh_cell_mm": 1.0}}
    overrides.update(sections)
    create_cell(
        cell, design, parts_per_run=parts_per_run, name=name, observer=observer, overrides=overrides
    )
    return cell


def design_dict(design: Path = PAPER) -> dict[str, Any]:
    return json.loads(design.read_text())


def with_angles(elements: list[dict[str, Any]], angles_deg) -> list[dict[str, Any]]:
    """The design's elements with the bend angles replaced (a part as bent)."""
    out, k = [], 0
    for e in elements:
        e = dict(e)
        if e["kind"] == "B":
            e["angle_deg"] = float(angles_deg[k])
            k += 1
        out.append(e)
    return out


def write_part(
    path: Path,
    angles_deg,
    *,
    design: Path = PAPER,
    seed: int = 0,
    triangles: int | None = 50_000,
    point_cloud: bool = False,
) -> str:
    """Write a scan of the design bent to ``angles_deg`` (format by suffix); returns its
    sha256. The file appears complete (written beside it, renamed in)."""
    from geometry import scanner, sweep
    from geometry.wire import scanned_wire

    d = design_dict(design)
    elements = with_angles(d["elements"], angles_deg)
    wire_mm = scanned_wire(d["wire"])
    mesh = sweep.sweep_mesh(elements, wire_mm, target_triangles=triangles)
    result = scanner.scan(mesh, seed=seed, point_cloud=point_cloud)
    tmp = path.with_name(f".tmp-{path.name}")  # keeps the suffix: write_scan picks the format
    scanner.write_scan(result, tmp)
    os.replace(tmp, path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def wait_for(predicate, timeout_s: float = 30.0, step_s: float = 0.05):
    """Poll until predicate() is truthy; returns its value (AssertionError on timeout)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {predicate}")


def journal_rows(cell: Path) -> list[dict[str, Any]]:
    import sqlite3

    db = sqlite3.connect(f"file:{cell / 'journal.sqlite'}?mode=ro", uri=True)
    db.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in db.execute("SELECT * FROM scans ORDER BY id")]
    except sqlite3.OperationalError:
        return []
    finally:
        db.close()


def programs(cell: Path) -> dict[int, dict[str, Any]]:
    out = {}
    for p in sorted((cell / "params").glob("run-*.json")):
        doc = json.loads(p.read_text())
        out[doc["run"]] = doc
    return out


def comparable(doc: dict[str, Any]) -> dict[str, Any]:
    """A program without its creation time (for comparing runs of the daemon)."""
    return {k: v for k, v in doc.items() if k != "created"}


def start_daemon(cell: Path, log: Path, *, day: date | None = None) -> subprocess.Popen:
    """``hairpin-watch watch CELL`` as a process (SIGTERM/SIGKILL-able); with ``day`` its
    recording's calendar day is that day, whatever the clock says (watch_on_day.py)."""
    argv = [PY, "-m", "hairpin_watch", "watch", str(cell)]
    if day is not None:
        argv = [PY, str(Path(__file__).with_name("watch_on_day.py")), str(cell), day.isoformat()]
    with open(log, "wb") as out:
        return subprocess.Popen(
            argv,
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=str(REPO),
        )


def catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` now (its SigCgt mask in /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


@contextmanager
def logged(cell: Path) -> Iterator[None]:
    """The cell's log file (<cell>/hairpin-watch.log) written as a daemon process writes it."""
    from hairpin_watch.config import load_config
    from hairpin_watch.logs import cell_logging

    with cell_logging(load_config(cell), to_stderr=False):
        yield


def wait_started(cell: Path, timeout_s: float = 60.0) -> None:
    """Until the daemon's log says it watches (backlog starts after that)."""
    wait_for(
        lambda: (
            (cell / "hairpin-watch.log").exists()
            and "watching" in (cell / "hairpin-watch.log").read_text()
        ),
        timeout_s,
    )


class Running:
    """``with Running(cell) as d:`` Daemon.run() with its real observer in a thread."""

    def __init__(self, cell: Path):
        self.cell = cell
        self.error: BaseException | None = None

    def __enter__(self):
        import threading

        from hairpin_watch.daemon import Daemon

        ready = threading.Event()
        box: dict[str, Any] = {}

        def target():
            try:  # the daemon (and its SQLite connection) lives in this thread
                box["d"] = Daemon(self.cell)
                box["d"].run(install_signals=False, on_ready=ready.set)
            except BaseException as exc:  # noqa: BLE001 - reported in __exit__
                self.error = exc
                ready.set()

        self.thread = threading.Thread(target=target, daemon=True)
        self.thread.start()
        assert ready.wait(120), "daemon did not start"
        if self.error:
            raise self.error
        self.daemon = box["d"]
        return self.daemon

    def __exit__(self, *exc):
        self.daemon.stop()
        self.thread.join(60)
        assert not self.thread.is_alive(), "daemon did not stop"
        if self.error:
            raise self.error


def read_series(rrd_paths, content: str = "/**") -> dict[str, list[tuple[int, float]]]:
    """Scalar series of recordings: entity path -> [(run, value)], via rerun.chunk."""
    from rerun.chunk import RrdReader

    out: dict[str, list[tuple[int, float]]] = {}
    for path in rrd_paths:
        store = RrdReader(str(path)).stream().collect()
        for chunk in store.stream().filter(content=content).to_chunks():
            rb = chunk.to_record_batch()
            if "Scalars:scalars" not in rb.schema.names:
                continue
            runs = rb.column("run").to_pylist()
            values = rb.column("Scalars:scalars").to_pylist()
            out.setdefault(str(chunk.entity_path), []).extend(
                (int(r), float(v[0])) for r, v in zip(runs, values) if v
            )
    return {k: sorted(v) for k, v in out.items()}


def read_texts(rrd_paths, content: str = "/log") -> list[str]:
    from rerun.chunk import RrdReader

    texts: list[str] = []
    for path in rrd_paths:
        store = RrdReader(str(path)).stream().collect()
        for chunk in store.stream().filter(content=content).to_chunks():
            rb = chunk.to_record_batch()
            for name in rb.schema.names:
                if name.endswith(":text"):
                    texts.extend(
                        str(t[0]) if isinstance(t, list) else str(t)
                        for t in rb.column(name).to_pylist()
                        if t
                    )
    return texts


def read_log_levels(rrd_paths) -> list[tuple[str, str]]:
    """(text, level) of every ``/log`` line of recordings, via rerun.chunk."""
    from rerun.chunk import RrdReader

    out: list[tuple[str, str]] = []
    for path in rrd_paths:
        store = RrdReader(str(path)).stream().collect()
        for chunk in store.stream().filter(content="/log").to_chunks():
            rb = chunk.to_record_batch()
            texts = rb.column("TextLog:text").to_pylist()
            levels = rb.column("TextLog:level").to_pylist()
            out.extend((str(t[0]), str(lv[0])) for t, lv in zip(texts, levels) if t and lv)
    return out


def entity_columns(rrd_paths, content: str = "/scan/**") -> dict[str, set[str]]:
    """Entity path -> component column names logged there (via rerun.chunk)."""
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for path in rrd_paths:
        store = RrdReader(str(path)).stream().collect()
        for chunk in store.stream().filter(content=content).to_chunks():
            names = set(chunk.to_record_batch().schema.names)
            out.setdefault(str(chunk.entity_path), set()).update(names)
    return out


# --- shop-floor helpers: mounts, process memory, the rerun CLI ------------------------------
def need_root(why: str) -> None:
    """Skip the test, saying why, unless we run as root."""
    import pytest

    if os.geteuid() != 0:
        pytest.skip(f"needs root: {why}")


@contextmanager
def tmpfs(folder: Path, size: str = "48m") -> Iterator[Path]:
    """A fresh tmpfs of ``size`` mounted over ``folder`` (root only; the test is skipped with the
    reason when mounting is not permitted), unmounted afterwards."""
    import pytest

    need_root("mount -t tmpfs over a cell folder")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"mount -t tmpfs is not permitted here: {done.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def fill(folder: Path) -> Path:
    """Write zeros into ``folder/.filler`` until the file system is full; returns the filler."""
    filler = folder / ".filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    block = bytes(1 << 20)
    try:
        while True:
            os.write(fd, block)
    except OSError as exc:
        assert exc.errno == 28, exc  # ENOSPC
        try:
            while True:  # the last few KB
                os.write(fd, block[:4096])
        except OSError:
            pass
    finally:
        os.close(fd)
    return filler


def chattr(path: Path, flag: str) -> None:
    """``chattr +i`` / ``-i`` (root; root ignores permission modes, not the immutable flag)."""
    subprocess.run(["chattr", flag, str(path)], check=True, capture_output=True)


def peak_rss_mb(pid: int) -> float:
    """The process's peak resident memory (VmHWM), MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmHWM for pid {pid}")


def reset_peak_rss(pid: int) -> None:
    """Start the peak (VmHWM) afresh from the current RSS (Linux >= 4.0, own processes)."""
    Path(f"/proc/{pid}/clear_refs").write_text("5")


def rerun_verify(path: Path) -> str | None:
    """None when ``rerun rrd verify`` passes on ``path``, else its output."""
    rerun_cli = Path(sys.executable).parent / "rerun"
    done = subprocess.run(
        [str(rerun_cli), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    return None if done.returncode == 0 else (done.stderr + done.stdout).strip()


def log_lines(cell: Path, text: str) -> list[str]:
    """The cell log's lines that contain ``text``."""
    log = cell / "hairpin-watch.log"
    return [ln for ln in log.read_text().splitlines() if text in ln] if log.exists() else []


def stage_parts(staging: Path, names: list[str], *, seed: int, triangles: int = 50_000) -> None:
    """Scans of the paper's part, bent to random angles near 60 deg (reproducible from
    ``seed``), written into ``staging`` under ``names``."""
    import numpy as np

    staging.mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    for i, name in enumerate(names):
        angles = 60 + rng.uniform(-0.8, 0.3, 3)
        write_part(staging / name, angles, seed=seed * 100 + i, triangles=triangles)


def uninterrupted(root: Path, staging: Path, names: list[str], **cell_options: Any) -> Path:
    """A cell (``make_cell`` options) that took ``names`` from ``staging`` one after the other,
    in-process, with nothing in the way: the truth for a run that was interrupted."""
    import shutil

    from hairpin_watch.daemon import Daemon

    ref = make_cell(root, **{"name": "ref", **cell_options})
    with Daemon(ref) as d:
        for name in names:
            shutil.copy(staging / name, ref / "inbox" / name)
            d.process_file(ref / "inbox" / name)
    return ref


def assert_same_as_uninterrupted(cell: Path, ref: Path, names: list[str]) -> None:
    """Nothing lost, nothing counted twice, the same programs as the uninterrupted ``ref``."""
    rows = journal_rows(cell)
    assert sorted(r["name"] for r in rows) == sorted(names)
    assert all(r["status"] == "accepted" and r["filed_at"] for r in rows)
    assert len({r["sha256"] for r in rows}) == len(names)
    got, want = programs(cell), programs(ref)
    assert sorted(got) == sorted(want)
    for run in want:
        assert comparable(got[run]) | {"cell": ""} == comparable(want[run]) | {"cell": ""}

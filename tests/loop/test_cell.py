"""`hairpin-watch cell` as a process on a cell folder, with programs written by the test (no daemon):
it waits for params/next.json, bends with the FMU, delivers scans into inbox/, follows atomic
replacements of the program, switches the batch when told, and stops on SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh

from hairpin_watch import demo
from hairpin_watch.design import load_design
from plant_fmu.truth import part_index, read_truth

PARTS = 2


def _write_program(cell_dir, run, bend_deg, design):
    ops = [
        {
            "feed_mm": b.feed_mm,
            "rotation_deg": b.rotation_deg,
            "axis": b.axis,
            "die_radius_mm": b.radius_mm,
            "bend_deg": u,
        }
        for b, u in zip(design.bends, bend_deg)
    ]
    _replace(cell_dir / "params" / "next.json", json.dumps({"run": run, "operations": ops}))


def _replace(path, text):
    """Write ``text`` beside ``path`` and rename it over (atomically, as the daemon does; the
    test never opens ``path`` itself, so each open of it is the cell's)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _wait(predicate, timeout_s, what):
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout_s:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


class ProgramReads:
    """Counts the opens of params/next.json (inotify, through watchdog's native observer): each
    is one look of the cell at its program (the test itself only replaces the file)."""

    def __init__(self, params):
        from watchdog.events import FileSystemEventHandler
        from watchdog.observers import Observer

        reads = self

        class Handler(FileSystemEventHandler):
            def on_opened(self, event):
                if os.path.basename(os.fsdecode(event.src_path)) == "next.json":
                    reads.count += 1

        self.count = 0
        self.observer = Observer()
        self.observer.schedule(Handler(), str(params), recursive=False)

    def __enter__(self):
        self.observer.start()
        return self

    def __exit__(self, *exc):
        self.observer.stop()
        self.observer.join(5)

    def wait_more(self, n, timeout_s, what):
        """Until the cell has looked at its program ``n`` more times."""
        start = self.count
        _wait(lambda: self.count >= start + n, timeout_s, what)


@pytest.fixture
def cell_dir(tmp_path):
    cell_dir = tmp_path / "cell"
    demo.hairpin_cmd(
        ["init", str(cell_dir), "--design", str(demo.PAPER_DESIGN), "--parts-per-run", str(PARTS)]
    )
    return cell_dir


def test_cell_process_bends_scans_and_follows_programs(cell_dir):
    design = load_design(demo.PAPER_DESIGN)
    log = open(cell_dir / "cell.log", "wb")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hairpin_watch",
            "cell",
            str(cell_dir),
            "--runs",
            "2",
            "--seed",
            "5",
            "--world",
            "today",
            "--scanner",  # complete meshes: their thickness is checked below
            "ideal",
            "--batch-change",
            "1:youngs_modulus_gpa=82,swift_k_mpa=490,width_mm=4.53",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    log_text = lambda: (cell_dir / "cell.log").read_text()  # noqa: E731
    inbox = cell_dir / "inbox"
    try:
        with ProgramReads(cell_dir / "params") as reads:
            _wait(lambda: "waiting for" in log_text(), 90, "the cell to start waiting")
            _replace(cell_dir / "params" / "next.json", "{}")  # no program (yet)
            reads.wait_more(2, 60, "the cell to look at next.json twice")
            assert proc.poll() is None and not list(inbox.iterdir())  # it waits
            assert read_truth(cell_dir) == []
            bend0 = [61.5, 61.6, 61.7]
            _write_program(cell_dir, 0, bend0, design)
            _wait(lambda: "run 0:" in log_text(), 90, "run 0's parts")
            reads.wait_more(2, 60, "the cell to look at run 0's program again")
            assert len(read_truth(cell_dir)) == PARTS  # no run twice for the same program
            assert len(list(inbox.iterdir())) == PARTS
        _write_program(cell_dir, 1, bend0, design)  # same commands, new batch
        assert proc.wait(timeout=90) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    records = read_truth(cell_dir)
    assert [(r["run"], r["part"]) for r in records] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    names = sorted(p.name for p in (cell_dir / "inbox").iterdir())
    assert names == [f"{design.name}_run-{r}_{k}.stl" for r in (0, 1) for k in range(PARTS)]

    # the truth is the FMU's: the same part bent directly gives the same angles
    from plant_fmu.driver import Bender

    with Bender() as bender:
        bender.set_wire(**design.wire, **design.material)
        bender.set_machine(machine_ideal=False, part_scatter=0.01, seed=5)
        ops = [
            {
                "feed_mm": b.feed_mm,
                "rotation_deg": b.rotation_deg,
                "axis": b.axis,
                "die_radius_mm": b.radius_mm,
                "bend_deg": u,
            }
            for b, u in zip(design.bends, bend0)
        ]
        direct = bender.bend_part(ops, part_index=part_index(0, 1))
        bender.set_machine(machine_ideal=True)
        ideal = bender.bend_part(ops, part_index=part_index(0, 1))
    assert records[1]["final_angle_deg"] == pytest.approx([d["final_angle_deg"] for d in direct])
    assert records[1]["deviation_deg"] == pytest.approx(
        [d["final_angle_deg"] - 60.0 for d in direct]
    )
    # machine effects are on: the real machine springs back more than the ideal one
    assert all(r > i["springback_deg"] + 0.3 for r, i in zip(records[1]["springback_deg"], ideal))
    # the parts differ (scatter)
    dev0 = np.array([r["deviation_deg"] for r in records[:2]])
    assert abs(dev0[0, 0] - dev0[1, 0]) > 1e-4
    # the batch change: softer, harder wire from run 1 on springs back more with the same program
    assert (
        records[2]["wire"]["youngs_modulus_gpa"] == 82.0 and records[2]["wire"]["width_mm"] == 4.53
    )
    assert np.mean([r["deviation_deg"] for r in records[2:]]) < np.mean(dev0) - 0.1

    # each scan is a complete mesh of the physical part: conductor + coating, noise, holes
    mesh = trimesh.load(cell_dir / "inbox" / names[0], force="mesh")
    assert len(mesh.faces) > 10_000 and not mesh.is_watertight  # holes
    # the part is planar (axis h bends): its thickness normal to its plane is the scanned width
    centred = mesh.vertices - mesh.vertices.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][2]
    # the two flat faces: triangles whose normal is the plane's normal
    facing = mesh.face_normals @ normal
    offset = (mesh.triangles_center - mesh.vertices.mean(axis=0)) @ normal
    thickness = np.median(offset[facing > 0.99]) - np.median(offset[facing < -0.99])
    assert thickness == pytest.approx(4.5 + 2 * 0.1, abs=0.03)


def test_cell_process_stops_cleanly_on_sigterm_while_waiting(cell_dir):
    proc = subprocess.Popen(
        [sys.executable, "-m", "hairpin_watch", "cell", str(cell_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    first = proc.stdout.readline()  # the cell says it waits once its signal handlers are set
    assert "waiting for" in first, first
    assert first.startswith("cell: scanner realistic ("), first  # the default profile, named
    with ProgramReads(cell_dir / "params") as reads:
        _replace(cell_dir / "params" / "next.json", "{}")  # no program: it keeps waiting
        reads.wait_more(1, 60, "the cell to look for its program")  # in its waiting loop
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, first + out
    assert "made 0 run(s) (stopped)" in out


def test_cell_refuses_a_bad_batch_change_in_one_line(cell_dir):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "hairpin_watch",
            "cell",
            str(cell_dir),
            "--batch-change",
            "2:stiffness=3",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and "2:stiffness=3" in done.stderr

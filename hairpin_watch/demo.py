"""The main demo: the paper's validation (section 5) on the virtual cell.

For each wire: a cell folder made with ``hairpin-watch init``, the daemon (``hairpin-watch watch``)
and the virtual cell (``hairpin-watch cell``, playing a world: ``samples/worlds/realistic.toml``
unless told otherwise) as two separate processes, N runs. The runs are scored on the plant's truth,
the virtual cell's log of what the FMU really bent (``virtual-cell.jsonl``): mean deviation per
bend and parts in tolerance. What the daemon measured comes from its bending programs
(``params/run-<k>.json`` carries in ``control`` the mean deviation of run k-1 it was made from).

Processes run in their own session, so a Ctrl-C reaches only the demo, which then stops both
children with SIGTERM (and SIGKILL if one does not exit within its grace time).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hairpin_watch.demo_reads import control_deviation, rejected_scans, rejects_note, scan_errors
from hairpin_watch.demoreport import RunTruth, WireResult, plot_convergence, truth_by_run
from hairpin_watch.errors import UserError
from hairpin_watch.program import run_file_name
from plant_fmu.cell import rejected_reason
from plant_fmu.scanning import DEFAULT_PROFILE, profile

REPO_SAMPLES = Path(__file__).resolve().parent.parent / "samples" / "designs"
PAPER_DESIGN = REPO_SAMPLES / "paper_3x60.json"

#: The paper's three wires (conductor sizes). The paper gives no edge radius for the second and
#: third wire; we pick ones below half the height (3.20 x 2.80: 0.7 mm, 5.00 x 2.00: 0.6 mm).
PAPER_WIRES = (
    ("4.50x2.36", {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7}),
    ("3.20x2.80", {"width_mm": 3.2, "height_mm": 2.8, "edge_radius_mm": 0.7}),
    ("5.00x2.00", {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6}),
)
STOP_GRACE_S = 20.0


def program_path(cell_dir: Path, run: int, part: str | None = None) -> Path:
    """The daemon's program file of ``run`` in a cell folder (of ``part``, in a cell of
    several part types)."""
    params = Path(cell_dir) / "params"
    return (params if part is None else params / part) / run_file_name(run)


def demo_folder(folder: str | Path | None) -> Path:
    """The demo's folder: the one given, or a new temporary one."""
    if folder:
        return Path(folder)
    return Path(tempfile.mkdtemp(prefix="hairpin-watch-demo-"))


def demo_design(design: str | Path | None) -> tuple[Path, Sequence[tuple[str | None, Any]]]:
    """The design file and wires to run: the paper's part on the paper's three wires, or a
    design file of one's own on its own wire (label None, wire None)."""
    if not design:
        return PAPER_DESIGN, PAPER_WIRES
    design_path = Path(design)
    if not design_path.is_file():
        raise UserError(f"design file not found: {design_path}")
    return design_path, [(None, None)]


def wire_label(wire: dict[str, float]) -> str:
    return f"{wire['width_mm']:.2f}x{wire['height_mm']:.2f}"


# ---------------------------------------------------------------------------------------------
# child processes
@dataclass
class Child:
    """A ``hairpin-watch`` subcommand in its own session, output to a log file."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None

    def start(self) -> Child:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(self.log_path, "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hairpin_watch", *self.argv],
            stdout=handle,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
        )
        handle.close()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace")
        except FileNotFoundError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])

    def stop(self, grace_s: float = STOP_GRACE_S) -> int | None:
        """SIGTERM, wait up to ``grace_s``, then SIGKILL. Returns the exit status."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            except ProcessLookupError:
                pass
        return self.proc.returncode


def hairpin_cmd(argv: list[str], timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """Run a short ``hairpin-watch`` command to completion; UserError with its message on failure."""
    try:
        done = subprocess.run(
            [sys.executable, "-m", "hairpin_watch", *argv],
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        raise UserError(
            f"`hairpin-watch {' '.join(argv)}` did not finish within {timeout_s:g} s"
        ) from None
    if done.returncode != 0:
        last = (done.stderr.strip() or done.stdout.strip()).splitlines()[-1:] or ["no output"]
        raise UserError(f"`hairpin-watch {argv[0]}` failed (status {done.returncode}): {last[0]}")
    return done


# ---------------------------------------------------------------------------------------------
# one wire
def wait_for_program(
    cell_dir: Path,
    run: int,
    children: list[Child],
    timeout_s: float,
    part: str | None = None,
    replaces_rejected: bool = False,
) -> dict[str, Any]:
    """Wait until the daemon has written ``params/run-<run>.json`` (``params/<part>/...`` for a
    part type of a cell of several); a dead child or the timeout raise UserError naming what
    happened, and so does a rejected scan unless the cell ``replaces_rejected`` (bends one more
    part for it: the virtual cell of one part type does)."""
    path = program_path(cell_dir, run, part)
    start = time.monotonic()
    while True:
        if path.exists():
            try:
                return json.loads(path.read_text(encoding="utf-8"))
            except json.JSONDecodeError:  # never expected (atomic writes); read again
                pass
        rejected = [] if replaces_rejected else sorted(rejected_scans(cell_dir))
        if rejected:  # the cell makes exactly parts_per_run parts: this run can never complete
            raise UserError(
                f"the daemon rejected the virtual cell's scan "
                f"{rejected[0].name[: -len('.error.json')]}: {rejected_reason(rejected[0])}"
            )
        for child in children:
            code = child.proc.poll() if child.proc else None
            if code is not None and (code != 0 or child.name == "daemon"):
                raise UserError(
                    f"the {child.name} exited with status {code} before run {run}'s "
                    f"program; its log {child.log_path} ends: "
                    f"{child.tail(1) or '(empty)'}"
                )
        if time.monotonic() - start > timeout_s:
            raise UserError(
                f"no program for run {run} in {cell_dir / 'params'} after "
                f"{timeout_s:g} s (logs: {children[0].log_path.parent if children else cell_dir})"
            )
        time.sleep(0.1)


def make_design(design_path: Path, wire: dict[str, float] | None, out: Path) -> Path:
    """A copy of the design file with its wire's conductor sizes replaced (coating kept)."""
    data = json.loads(Path(design_path).read_text(encoding="utf-8"))
    if wire is not None:
        data["wire"] = {**data["wire"], **wire}
        data["name"] = f"{data.get('name', 'part')}"
        data["description"] = (
            data.get("description", "")
            + f" Wire {wire_label(data['wire'])} r{wire['edge_radius_mm']:g}."
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return out


def run_line(label: str, run: int, measured: list[float], truth: RunTruth | None) -> str:
    """The progress line of one run: the truth (when known) and what the daemon measured."""
    text = ""
    if truth is not None:
        text = (
            f"truth {' '.join(f'{d:+.3f}' for d in truth.mean_deviation_deg)} deg, "
            f"{truth.in_tolerance} of {truth.parts} in tolerance; "
        )
    return (
        f"{label} run {run}: mean deviation {text}measured "
        f"{' '.join(f'{d:+.3f}' for d in measured)} deg"
    )


def _children(
    folder: Path,
    label: str,
    cell_dir: Path,
    *,
    runs: int,
    seed: int,
    world: str,
    run_timeout_s: float,
    batch_changes: list[str],
    opcua_url: str | None = None,
) -> list[Child]:
    """The daemon and the virtual cell of one wire (not started); with ``opcua_url`` the cell
    is the machine (``cell --opcua``)."""
    logs = folder / "logs"
    daemon = Child("daemon", ["watch", str(cell_dir)], logs / f"daemon-{label}.log")
    argv = ["cell", str(cell_dir), "--runs", str(runs), "--seed", str(seed), "--world", world]
    argv += ["--timeout", str(run_timeout_s), "--linger", str(run_timeout_s)]
    argv += ["--opcua", opcua_url] if opcua_url else []
    for change in batch_changes:
        argv += ["--batch-change", change]
    return [daemon, Child("virtual cell", argv, logs / f"cell-{label}.log")]


def run_wire(
    folder: Path,
    label: str,
    design_file: Path,
    *,
    runs: int,
    parts_per_run: int,
    batch_changes: list[str],
    seed: int,
    progress: Callable[[str], None],
    run_timeout_s: float,
    world: str = "realistic",
    opcua: bool = False,
) -> WireResult:
    """Init a cell folder for one wire, run daemon + virtual cell (playing ``world``; with
    ``opcua`` the programs go over OPC UA) for ``runs`` runs, stop both; the runs scored on the
    plant's truth."""
    from hairpin_watch.config import load_config
    from hairpin_watch.demo_cells import enable_opcua
    from hairpin_watch.design import load_design
    from hairpin_watch.tolerance import tolerances
    from plant_fmu.truth import read_truth
    from plant_fmu.world import load_world

    cell_dir = folder / f"cell-{label}"
    hairpin_cmd(
        ["init", str(cell_dir), "--design", str(design_file), "--parts-per-run", str(parts_per_run)]
    )
    design = json.loads(design_file.read_text(encoding="utf-8"))
    result = WireResult(
        label,
        cell_dir,
        [e["angle_deg"] for e in design["elements"] if e["kind"] == "B"],
        part=str(design.get("name", "")),
        edge_radius_mm=design["wire"].get("edge_radius_mm"),
        world=load_world(world).name,
    )
    config = load_config(cell_dir)
    tol_deg = tolerances(load_design(config.design_path), **config.tolerance).angle_deg
    url = enable_opcua(cell_dir) if opcua else None
    children = _children(
        folder,
        label,
        cell_dir,
        runs=runs,
        seed=seed,
        world=str(world),
        run_timeout_s=run_timeout_s,
        batch_changes=batch_changes,
        opcua_url=url,
    )
    try:
        for child in children:
            child.start()
        wait_for_program(cell_dir, 0, children, run_timeout_s, replaces_rejected=True)
        t_run = time.monotonic()
        for run in range(1, runs + 1):
            program = wait_for_program(
                cell_dir, run, children, run_timeout_s, replaces_rejected=True
            )
            measured = control_deviation(program)
            if measured is None:
                raise UserError(f"program run {run} of {cell_dir} has no measured deviation")
            result.measured_deviation_deg[run - 1] = measured
            result.truth = truth_by_run(read_truth(cell_dir), tol_deg)
            line = run_line(label, run - 1, measured, result.truth.get(run - 1))
            line += rejects_note(cell_dir, run - 1)
            progress(f"{line} [{time.monotonic() - t_run:.1f} s]")
            t_run = time.monotonic()
    finally:
        codes = {child.name: child.stop() for child in reversed(children)}
    if codes.get("daemon") not in (0, None):
        progress(f"{label}: warning: the daemon exited with status {codes['daemon']} on SIGTERM")
    try:
        result.scan_error_deg = scan_errors(cell_dir)
    except Exception:  # a diagnostic only: the journal's layout is the daemon's business
        result.scan_error_deg = None
    recordings = sorted((cell_dir / "recordings").glob("*.rrd"))
    result.recording = recordings[-1] if recordings else None
    return result


def merge_recordings(recordings: Sequence[Path | None], out: Path) -> Path | None:
    """One .rrd with every wire's recording (``rerun rrd merge``; for the ``rerun rrd`` tools and
    to copy as one file: the viewer 0.46 shows only one recording of a file that holds several,
    so one opens the wires' own files); None when it cannot."""
    paths = [p for p in recordings if p is not None and p.exists()]
    if not paths:
        return None
    if len(paths) == 1:
        return paths[0]
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    try:
        done = subprocess.run(
            [rerun, "rrd", "merge", "--continue-on-error", *map(str, paths), "-o", str(out)],
            capture_output=True,
            timeout=120,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out if done.returncode == 0 and out.exists() else None


def run_demo(
    folder: Path,
    *,
    runs: int,
    parts_per_run: int,
    design_path: Path = PAPER_DESIGN,
    wires=PAPER_WIRES,
    batch_changes: list[str] | None = None,
    seed: int = 0,
    progress: Callable[[str], None] = print,
    run_timeout_s: float | None = None,
    keep_scans: bool = True,
    world: str = "realistic",
    part_types: Sequence[Path] = (),
    opcua: bool = False,
) -> dict[str, Any]:
    """The whole demo in ``world`` (a name in samples/worlds or a world file), printed first;
    returns the --json document plus ``results`` (WireResult list). Wire i's virtual cell gets
    seed ``seed + i`` (each batch scatters in its own way). keep_scans False deletes the
    archived scans at the end (about 6 MB each); programs, journal, recording, truth log and
    plot stay. ``part_types``: one cell of these designs instead of the wires
    (:func:`hairpin_watch.demo_cells.run_part_types`); ``opcua``: programs over OPC UA."""
    from hairpin_watch.demo_cells import run_part_types
    from plant_fmu.cell import parse_batch_change
    from plant_fmu.world import describe, load_world

    the_world = load_world(world)
    nominal = json.loads(Path(design_path).read_text(encoding="utf-8"))
    lines = describe(the_world, {**nominal["wire"], **nominal.get("material", {})})
    lines[0] += f"; scanner {DEFAULT_PROFILE} ({profile(DEFAULT_PROFILE).describe()})"  # cells'
    for line in lines:
        progress(line)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    timeout_s = run_timeout_s or 90.0 + 20.0 * parts_per_run
    used = sorted(p.name for p in folder.glob("cell-*"))
    if used:  # a daemon would resume the old cell's runs instead of starting at run 0
        raise UserError(f"{folder} already holds a demo ({used[0]}); give a new or empty --folder")
    common: dict[str, Any] = dict(
        runs=runs, parts_per_run=parts_per_run, progress=progress, run_timeout_s=timeout_s
    )
    common.update(world=the_world.source or world, opcua=opcua)
    results = []
    if part_types:
        progress(f"{len(part_types)} part types in one cell, {runs} runs of {parts_per_run} parts")
        results, wires = run_part_types(folder, list(part_types), seed=seed, **common), ()
    for i, (label, wire) in enumerate(wires):
        results.append(
            _run_one_wire(folder, label, wire, design_path, batch_changes, seed + i, common)
        )
    changed = sorted(
        {parse_batch_change(c).run for c in batch_changes or []}
        | {b.from_run for b in the_world.batches if 0 < b.from_run < runs}
    )
    plot = plot_convergence(results, folder / "convergence.png", batch_change_runs=changed)
    if not keep_scans:
        freed = delete_scans(results)
        progress(
            f"archived scans deleted from the temporary folder ({freed / 1e6:.0f} MB; "
            f"--folder or --keep-scans keeps them)"
        )
    recording = merge_recordings([r.recording for r in results], folder / "demo.rrd")
    return {
        "world": the_world.name,
        "wires": [wire_document(r) for r in results],
        "plot": str(plot),
        "recording": str(recording) if recording else None,
        "recordings": [str(r.recording) for r in results if r.recording is not None],
        "results": results,
    }


def _run_one_wire(
    folder: Path,
    label: str | None,
    wire: Any,
    design_path: Path,
    batch_changes: list[str] | None,
    seed: int,
    common: dict[str, Any],
) -> WireResult:
    """One wire's cell of the demo (``label`` None: the design's own wire)."""
    if label is None:
        label = wire_label(json.loads(Path(design_path).read_text(encoding="utf-8"))["wire"])
    design_file = make_design(design_path, wire, folder / "designs" / f"design-{label}.json")
    runs, parts = common["runs"], common["parts_per_run"]
    common["progress"](
        f"{label}: cell folder {folder / f'cell-{label}'}, {runs} runs of {parts} parts, "
        f"scanner {DEFAULT_PROFILE}"
    )
    return run_wire(
        folder, label, design_file, batch_changes=batch_changes or [], seed=seed, **common
    )


def delete_scans(results: list[WireResult]) -> int:
    """Delete the archived scans of the wires' cell folders; returns the bytes freed."""
    freed = 0
    for res in results:
        for scan in (res.cell_dir / "archive").glob("*"):
            if scan.is_file():
                freed += scan.stat().st_size
                scan.unlink()
    return freed


def wire_document(result: WireResult) -> dict[str, Any]:
    """One wire in the --json document: per run the measured and the true mean deviation."""
    return {
        "wire": result.wire,
        "runs": [
            {
                "run": run,
                "mean_deviation_deg": dev,
                "true_mean_deviation_deg": result.truth[run].mean_deviation_deg,
                "parts": result.truth[run].parts,
                "in_tolerance": result.truth[run].in_tolerance,
            }
            for run, dev in sorted(result.measured_deviation_deg.items())
        ],
    }

"""The virtual bending cell: the FMU bends, the scanner simulation scans, files land in ``inbox/``.

It behaves like the real cell seen from the shop-floor folder: it waits for the bending program
``params/next.json``, bends the run's parts with the ``HairpinBender`` FMU (machine effects on, the
batch's true wire, part scatter), turns each bent part into a swept mesh, scans it with the scanner
simulation of :mod:`geometry.scanner` under a scanner profile (:mod:`plant_fmu.scanning`: by
default "realistic": bent sections, three views from above, seams, spikes, noise, holes, random
pose) and writes the scan into ``inbox/``
in chunks, as a scanner does, named ``<part>_run-<N>_<k>.stl``. Then it waits for the next program.

What the machine, the wire and the scanner do is the cell's world (:mod:`plant_fmu.world`: the
machine's errors and drift, the true batches, scatter, misloads, bad scans); a batch change given
as ``RUN:key=value,...`` overrides the world's wire from that run on. The daemon is told nothing.
What the cell really did goes to ``virtual-cell.jsonl`` in the cell folder (one line per part:
program parameters, the FMU's final angles, the true wire, the world's effects on the part), so
that a test or the demo can score the loop on the truth.

This module is a library: it takes plain dicts (design elements, conductor wire, material) and
knows nothing of the application's config file; ``hairpin-watch cell`` reads the config.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from plant_fmu import variables
from plant_fmu.errors import PlantError
from plant_fmu.program import machine_operations, read_program
from plant_fmu.scanning import DEFAULT_PROFILE
from plant_fmu.truth import TRUTH_FILE, part_index, truth_record
from plant_fmu.world import PartPlan, World, load_world, machine_settings, plan_part

if TYPE_CHECKING:
    from plant_fmu.driver import Bender

#: Keys of the wire spec the FMU knows (conductor sizes, coating, material).
WIRE_KEYS = tuple(variables.WIRE_KEYS)
PROGRAM_FILE = "next.json"
REJECTED_DIR = "rejected"  # where the daemon moves a scan it cannot take (NAME.error.json beside)
MAX_REPLACED = 6  # per run: more rejected scans than that is a broken scanner, not a loop


# ---------------------------------------------------------------------------------------------
# batch changes
@dataclass(frozen=True)
class BatchChange:
    """From run ``run`` on, the true wire has the values in ``spec`` (others unchanged)."""

    run: int
    spec: dict[str, float]


def parse_batch_change(text: str) -> BatchChange:
    """``"2:youngs_modulus_gpa=96,swift_k_mpa=470,width_mm=4.53"`` -> BatchChange(2, {...})."""
    run_text, sep, rest = str(text).partition(":")
    if not sep or not rest.strip():
        raise PlantError(f"batch change {text!r}: expected RUN:key=value[,key=value...]")
    try:
        run = int(run_text)
    except ValueError:
        raise PlantError(f"batch change {text!r}: run {run_text!r} is not an integer") from None
    if run < 0:
        raise PlantError(f"batch change {text!r}: run must be >= 0")
    spec: dict[str, float] = {}
    for item in rest.split(","):
        key, eq, value = item.strip().partition("=")
        key = key.strip()
        if not eq or key not in WIRE_KEYS:
            raise PlantError(
                f"batch change {text!r}: {item.strip()!r} is not key=value with key "
                f"one of {', '.join(WIRE_KEYS)}"
            )
        try:
            number = float(value)
        except ValueError:
            raise PlantError(f"batch change {text!r}: {value!r} is not a number") from None
        if not np.isfinite(number) or number < 0 or (number == 0 and key != "edge_radius_mm"):
            raise PlantError(f"batch change {text!r}: {key} must be positive, got {value}")
        spec[key] = number
    return BatchChange(run, spec)


def wire_for_run(
    base: dict[str, float], changes: list[BatchChange] | tuple[BatchChange, ...], run: int
) -> dict[str, float]:
    """The true wire (conductor sizes, coating, material) of run ``run``: ``base`` with every
    change whose run is <= ``run`` applied in run order."""
    wire = dict(base)
    for change in sorted(changes, key=lambda c: c.run):
        if change.run <= run:
            wire.update(change.spec)
    if wire["edge_radius_mm"] >= 0.5 * min(wire["width_mm"], wire["height_mm"]):
        raise PlantError(
            f"run {run}: edge_radius_mm {wire['edge_radius_mm']:g} must be below half "
            f"the smaller side of {wire['width_mm']:g} x {wire['height_mm']:g}"
        )
    return wire


# ---------------------------------------------------------------------------------------------
# the bent part as the scanner sees it
def scanned_extent_mm(wire: dict[str, float], axis: str) -> float:
    """Extent of the scanned section (conductor + 2 x coating) in the bending plane, mm."""
    coating_mm = wire.get("coating_mm", variables.REFERENCE_WIRE["coating_mm"])
    side_mm = wire["height_mm"] if axis == "h" else wire["width_mm"]
    return float(side_mm + 2.0 * coating_mm)


def bent_elements(
    elements: list[dict[str, Any]], results: list[dict[str, float]], wire: dict[str, float]
) -> list[dict[str, Any]]:
    """The design elements of the part as bent: each bend's ``angle_deg`` becomes the FMU's
    ``final_angle_deg`` and its ``radius_mm`` the inner radius of the bent surface as a scan shows
    it, ``final_radius_mm`` (centerline) minus half the scanned extent in the bending plane.

    elements: design elements (dicts); results: one dict per bend from ``Bender.bend_part``;
    wire: the true conductor wire with ``coating_mm``.
    """
    bends = [i for i, e in enumerate(elements) if e["kind"] == "B"]
    if len(bends) != len(results):
        raise PlantError(f"the part has {len(bends)} bends but the machine made {len(results)}")
    out = [dict(e) for e in elements]
    for i, result in zip(bends, results):
        inner_mm = float(result["final_radius_mm"]) - 0.5 * scanned_extent_mm(wire, out[i]["axis"])
        if not inner_mm > 0:
            raise PlantError(f"bend {i}: inner radius {inner_mm:.3f} mm is not positive")
        out[i]["angle_deg"] = float(result["final_angle_deg"])
        out[i]["radius_mm"] = inner_mm
    return out


def scanned_elements(
    elements: list[dict[str, Any]], scan_error_deg: tuple[float, ...] | list[float]
) -> list[dict[str, Any]]:
    """The part as a bad scan shows it: bend k's angle off by ``scan_error_deg[k]`` (deg)."""
    out = [dict(e) for e in elements]
    bends = [e for e in out if e["kind"] == "B"]
    for bend, error_deg in zip(bends, scan_error_deg):
        bend["angle_deg"] = float(bend["angle_deg"]) + float(error_deg)
    return out


def scan_seed(seed: int, run: int, part: int) -> int:
    """A scanner seed distinct per (cell seed, run, part), reproducible."""
    return int(
        np.random.SeedSequence([int(seed), int(run), int(part), 0x5CA7]).generate_state(1)[0]
    )


def scan_bytes(
    elements: list[dict[str, Any]],
    wire: dict[str, float],
    *,
    seed: int,
    sigma_mm: float = 0.01,
    holes: int = 6,
    profile: str = DEFAULT_PROFILE,
) -> bytes:
    """Sweep the bent part (conductor + coating, as the scanner sees it) and scan it into binary
    STL bytes under the scanner profile (:mod:`plant_fmu.scanning`: "realistic", the default,
    or "ideal"): noise ``sigma_mm``, ``holes`` holes, random pose; deterministic for a seed."""
    from plant_fmu.scanning import scan_part

    return scan_part(elements, wire, seed=seed, name=profile, sigma_mm=sigma_mm, holes=holes)


def write_progressively(path: Path, data: bytes, *, chunks: int = 8, delay_s: float = 0.02) -> None:
    """Write ``data`` to ``path`` under its final name in ``chunks`` pieces with ``delay_s``
    between them, as a scanner streams its export (the reader must wait for the file to be
    complete); fsync at the end."""
    step = max(1, -(-len(data) // max(1, chunks)))
    with open(path, "wb") as handle:
        for start in range(0, len(data), step):
            handle.write(data[start : start + step])
            handle.flush()
            if start + step < len(data) and delay_s > 0:
                time.sleep(delay_s)
        os.fsync(handle.fileno())


# ---------------------------------------------------------------------------------------------
@dataclass
class VirtualCell:
    """A bending cell on a shop-floor folder: FMU machine + scanner simulation.

    cell_dir: the cell folder (``params/`` is read, ``inbox/`` written); elements: the design
    elements (the reference part); wire: the nominal conductor wire + ``coating_mm`` + material
    keys (see WIRE_KEYS), which the world's batches are relative to; world: what the machine,
    wire and scanner do (default: today's world); part_name: file name prefix; runs_before: the
    world's runs this machine made before the program's run 0 (a part-type change: its wear,
    warm-up and batch go on; the truth records count the world's runs). batch_changes,
    part_scatter and machine_overrides override the world's (None: the world's scatter).
    """

    cell_dir: Path
    elements: list[dict[str, Any]]
    wire: dict[str, float]
    parts_per_run: int = 6
    part_name: str = "part"
    seed: int = 0
    runs_before: int = 0  # the world's runs the machine made before this folder's run 0
    world: World = field(default_factory=lambda: load_world("today"))
    batch_changes: list[BatchChange] = field(default_factory=list)
    part_scatter: float | None = None  # relative sd of E and K part to part (FMU driver)
    machine_overrides: dict[str, float] = field(default_factory=dict)
    sigma_mm: float = 0.01
    holes: int = 6
    scanner_profile: str = DEFAULT_PROFILE  # plant_fmu.scanning: "realistic" or "ideal"
    chunks: int = 8
    chunk_delay_s: float = 0.02
    poll_s: float = 0.1
    fmu_path: Path | None = None
    log: Callable[[str], None] = print
    should_stop: Callable[[], bool] = lambda: False
    program_path: Path | None = None  # default params/next.json
    program_source: Callable[[], dict[str, Any] | None] | None = None  # e.g. the OPC UA server

    def __post_init__(self) -> None:
        self.cell_dir = Path(self.cell_dir)
        self.inbox = self.cell_dir / "inbox"
        if self.program_path is None:
            self.program_path = self.cell_dir / "params" / PROGRAM_FILE
        self.truth_path = self.cell_dir / TRUTH_FILE
        missing = [k for k in WIRE_KEYS if k not in self.wire]
        if missing:
            raise PlantError(f"virtual cell: wire lacks {', '.join(missing)}")
        if self.parts_per_run < 1:
            raise PlantError("virtual cell: parts_per_run must be at least 1")
        self._bender: Bender | None = None
        self._open_run: tuple[dict[str, Any], list[dict[str, Any]]] | None = None
        self._replaced: set[str] = set()  # scan files a replacement part was made for
        self.timings_s: dict[str, float] = {"bend": 0.0, "scan": 0.0, "write": 0.0}

    # -- the machine ----------------------------------------------------------------------
    @property
    def bender(self) -> Bender:
        if self._bender is None:
            from plant_fmu.driver import Bender

            self._bender = Bender(self.fmu_path)
        return self._bender

    def close(self) -> None:
        if self._bender is not None:
            self._bender.close()
            self._bender = None

    def __enter__(self) -> VirtualCell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def plan(self, program: dict[str, Any], part: int, *, clean: bool = False) -> PartPlan:
        """What the world does to part ``part`` of the program's run (batch changes applied);
        ``clean``: the same part without its misload and scan error (a what-if)."""
        run = int(program["run"]) + self.runs_before  # the world's clock: wear, batches go on
        plan = plan_part(
            self.world,
            {k: self.wire[k] for k in WIRE_KEYS},
            run=run,
            part=part,
            parts_per_run=self.parts_per_run,
            n_bends=len(program["operations"]),
            seed=self.seed,
        )
        wire = wire_for_run(plan.wire, self.batch_changes, run)
        events: dict[str, Any] = {}
        if clean:
            none = tuple(0.0 for _ in plan.misload_deg)
            events = {"misload_deg": none, "scan_error_deg": none}
        return PartPlan(**{**plan.__dict__, "wire": wire, **events})

    def bend(
        self, program: dict[str, Any], part: int, *, clean: bool = False
    ) -> tuple[PartPlan, list[dict]]:
        """Bend part ``part`` of the program's run; returns (the world's plan for it, with the
        true wire, and the FMU's results per bend). ``clean``: without the part's misload."""
        plan = self.plan(program, part, clean=clean)
        settings = machine_settings(self.world)
        if self.part_scatter is not None:
            settings["part_scatter"] = self.part_scatter
        settings.update(self.machine_overrides)
        bender = self.bender
        bender.set_wire(**{k: plan.wire[k] for k in WIRE_KEYS})
        bender.set_machine(seed=self.seed, **settings)
        operations = machine_operations(program)
        for op, misload_deg in zip(operations, plan.misload_deg):
            op["misload_deg"] = misload_deg
        results = bender.bend_part(
            operations, part_index=part_index(plan.run, part), parts_bent=plan.parts_bent
        )
        return plan, results

    # -- one part, one run ----------------------------------------------------------------
    def make_part(
        self, program: dict[str, Any], part: int, *, clean: bool = False
    ) -> tuple[bytes, dict[str, Any]]:
        """Bend and scan one part; returns (STL bytes, truth record). ``clean``: the same part
        (same scatter, wear, scan noise and pose) without the world's misload and scan error,
        to see what such an event did (nothing is written)."""
        t0 = time.perf_counter()
        plan, results = self.bend(program, part, clean=clean)
        t1 = time.perf_counter()
        elements = bent_elements(self.elements, results, plan.wire)
        seed = scan_seed(self.seed, plan.run, part)  # the world's run
        data = scan_bytes(
            scanned_elements(elements, plan.scan_error_deg),
            plan.wire,
            seed=seed,
            sigma_mm=self.sigma_mm,
            holes=self.holes,
            profile=self.scanner_profile,
        )
        t2 = time.perf_counter()
        self.timings_s["bend"] += t1 - t0
        self.timings_s["scan"] += t2 - t1
        record = truth_record(self.elements, program, plan, results, self.world.name, seed)
        return data, {**record, "scanner_profile": self.scanner_profile}

    def file_name(self, run: int, part: int) -> str:
        return f"{self.part_name}_run-{run}_{part}.stl"

    def make_run(self, program: dict[str, Any]) -> list[dict[str, Any]]:
        """Bend, scan and deliver the run's ``parts_per_run`` parts into ``inbox/``. While the
        cell then waits for the next program, a scan of this run the daemon rejects is replaced
        by another part (:meth:`replace_rejected`), as an operator would bend one more."""
        records = self.open_run(program)
        for part in range(self.parts_per_run):
            if self.should_stop():
                break
            records.append(self.deliver_part(program, part))
        return records

    def open_run(self, program: dict[str, Any]) -> list[dict[str, Any]]:
        """Make ``program``'s run the open one: returns its list of truth records, empty, for
        the caller to append each delivered part to; while the cell waits for a program, a scan
        of the open run that the daemon rejects is replaced (:meth:`replace_rejected`)."""
        records: list[dict[str, Any]] = []
        self._open_run = (program, records)
        return records

    def replace_rejected(self) -> int:
        """For each scan of the open run that the daemon moved to ``rejected/`` (its
        ``NAME.error.json``), bend, scan and deliver one more part of the run (the next part
        number) and log why. Returns the number delivered now; raises PlantError when a run
        has needed more than MAX_REPLACED (a broken scanner, not a loop)."""
        if self._open_run is None:
            return 0
        program, records = self._open_run
        rejected = self.cell_dir / REJECTED_DIR
        delivered = 0
        for record in list(records):
            name = record["file"]
            marker = rejected / f"{name}.error.json"
            if name in self._replaced or not marker.exists():
                continue
            self._replaced.add(name)
            if len(self._replaced & {r["file"] for r in records}) > MAX_REPLACED:
                raise PlantError(
                    f"virtual cell: run {program['run']}: more than {MAX_REPLACED} scans rejected"
                )
            part = 1 + max(int(r["part"]) for r in records)
            records.append(self.deliver_part(program, part))
            delivered += 1
            self.log(
                f"run {program['run']}: the daemon rejected {name} "
                f"({rejected_reason(marker)}); part {part} bent to replace it"
            )
        return delivered

    def deliver_part(self, program: dict[str, Any], part: int) -> dict[str, Any]:
        """Bend and scan part ``part`` of the program's run, write the scan into ``inbox/`` and
        its truth record (with ``file`` and ``design``, the part name) to the truth file."""
        run = int(program["run"])
        self.inbox.mkdir(parents=True, exist_ok=True)
        data, record = self.make_part(program, part)
        name = self.file_name(run, part)
        t0 = time.perf_counter()
        write_progressively(self.inbox / name, data, chunks=self.chunks, delay_s=self.chunk_delay_s)
        self.timings_s["write"] += time.perf_counter() - t0
        record["file"] = name
        record["design"] = self.part_name
        with open(self.truth_path, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")
        return record

    # -- the cell's loop ------------------------------------------------------------------
    def wait_program(
        self, after_run: int | None, timeout_s: float | None = None
    ) -> dict[str, Any] | None:
        """Poll ``params/next.json`` until it holds a run newer than ``after_run`` (any run when
        None). Returns None when asked to stop; raises PlantError after ``timeout_s``."""
        start = time.monotonic()
        while not self.should_stop():
            program = (
                self.program_source()
                if self.program_source
                else read_program(Path(str(self.program_path)))
            )
            if program is not None and (after_run is None or program["run"] > after_run):
                return program
            self.replace_rejected()
            if timeout_s and time.monotonic() - start > timeout_s:
                wanted = "a program" if after_run is None else f"the program after run {after_run}"
                raise PlantError(
                    f"virtual cell: no {wanted} in {self.program_path} after {timeout_s:g} s"
                )
            time.sleep(self.poll_s)
        return None

    def run(
        self, runs: int | None = None, timeout_s: float | None = None, linger_s: float = 0.0
    ) -> int:
        """Make ``runs`` runs (forever when None), each with the newest program; returns the
        number of runs made. ``linger_s``: after the last run, keep answering the scans the
        daemon rejects until it has closed the run (its next program) or for at most that long."""
        done = 0
        last_run: int | None = None
        while runs is None or done < runs:
            program = self.wait_program(last_run, timeout_s)
            if program is None:
                break
            run = int(program["run"])
            t0 = time.perf_counter()
            records = self.make_run(program)
            if len(records) < self.parts_per_run:  # stopped in the middle
                break
            dev = np.mean([r["deviation_deg"] for r in records], axis=0)
            note = self._run_note(run, records)
            self.log(
                f"run {run}: {len(records)} parts in {time.perf_counter() - t0:.1f} s, "
                f"true mean deviation [{', '.join(f'{d:+.3f}' for d in dev)}] deg{note}"
            )
            last_run = run
            done += 1
        if linger_s > 0 and last_run is not None and runs is not None and done == runs:
            self.linger(last_run, linger_s)
        return done

    def linger(self, last_run: int, linger_s: float) -> None:
        """Wait up to ``linger_s`` for the daemon to close ``last_run`` (replacing its rejected
        scans meanwhile); not closing in time is no error: the cell's runs are made."""
        try:
            self.wait_program(last_run, linger_s)
        except PlantError:
            self.log(f"the daemon did not close run {last_run} within {linger_s:g} s")

    def _run_note(self, run: int, records: list[dict[str, Any]]) -> str:
        """What the world did in this run, for the run's log line ("" when nothing)."""
        notes = []
        changed = [c for c in self.batch_changes if c.run == run]
        if changed:
            notes.append(f"batch change: {changed[0].spec}")
        batches = [b for b in self.world.batches if b.from_run == run and run > 0]
        if batches:
            notes.append(f"batch {self.world.batches.index(batches[0])} from this run")
        for r in records:
            for what, key in (("misload", "misload_deg"), ("bad scan", "scan_error_deg")):
                for k, deg in enumerate(r[key]):
                    if deg:
                        notes.append(f"{what} part {r['part']} bend {k} {deg:+g} deg")
        return f" ({'; '.join(notes)})" if notes else ""


def rejected_reason(marker: Path) -> str:
    """The daemon's one-line reason in a ``rejected/NAME.error.json`` (or where to look)."""
    try:
        reason = json.loads(marker.read_text(encoding="utf-8")).get("reason")
    except (OSError, json.JSONDecodeError, AttributeError):
        reason = None
    return str(reason) if reason else f"see {marker}"

"""The machine model's scenario, shared by tests/loop/test_machine_model.py and
benchmarks/machine_model.py: one cell, one machine, one world, three programs' first runs.

1. The cell runs design A (samples/designs/paper_3x60.json: 3 x 60 deg around R 4) for
   ``runs_a`` runs; after each closed run the daemon refreshes ``<cell>/machine-model.json``.
2. A part-type change: the cell's journal and programs go aside (on this branch a cell has one
   design), design B (samples/designs/mixed_3bend.json: 45 and 30 deg around R 4, 80 deg around
   R 6) becomes the cell's; the machine model stays. B's run 0 is planned with it. B runs
   ``runs_b`` runs.
3. A die change: B's 80 deg bend moves from the R 6 die to R 4 (a radius the cell has run), the
   design file is edited and the daemon started again: it closes the open run and plans the next
   one, the changed bend from the machine model.

The virtual cell goes on with the world's clock through all of it (wear, warm-up, batch), and
every program's first run is scored on the plant's truth (``virtual-cell.jsonl``): the mean
true deviation per bend over the run's parts, misloaded parts aside. The same runs are also
bent (not scanned) with the metamodel's program alone, without the machine model: what they
would have been without it.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DESIGN_A = REPO / "samples" / "designs" / "paper_3x60.json"
DESIGN_B = REPO / "samples" / "designs" / "mixed_3bend.json"
DIE_CHANGE = (1, 4.0)  # design B's bend 1: from R 6 to R 4
BOUND_DEG = 0.15


@dataclass
class FirstRun:
    """A program's first run: which, the bends planned by the machine model, the true mean
    deviation per bend with the machine model and without it (the metamodel alone), the
    machine model's predicted offset and sd per planned bend."""

    label: str
    world_run: int
    bends: list[int]
    with_model_deg: list[float]
    without_model_deg: list[float]
    predicted_deg: list[float]
    sd_deg: list[float]

    @property
    def worst_deg(self) -> float:
        return float(max(abs(self.with_model_deg[k]) for k in self.bends))

    @property
    def worst_without_deg(self) -> float:
        return float(max(abs(self.without_model_deg[k]) for k in self.bends))


@dataclass
class Scenario:
    first_runs: list[FirstRun] = field(default_factory=list)
    truth: list[dict[str, Any]] = field(default_factory=list)
    model: dict[str, Any] = field(default_factory=dict)


def _mean_truth(records: list[dict[str, Any]], world_run: int) -> np.ndarray:
    rows = [r for r in records if r["run"] == world_run]
    kept = [r["deviation_deg"] for r in rows if not any(r["misload_deg"])] or [
        r["deviation_deg"] for r in rows
    ]
    return np.mean(kept, axis=0)


def _without_model(cell, program: dict[str, Any], design, metamodel, parts: int) -> np.ndarray:
    """The true mean deviation (n,) of the program's run bent with the metamodel's die angles
    alone (run 0's program without the machine model), same parts, wear and batch."""
    from hairpin_watch.planning import first_program

    plan = first_program(design, metamodel)
    bare = {**program, "operations": plan.operations}
    reference = np.array([b.angle_deg for b in design.bends])
    finals = []
    for part in range(parts):
        pp, results = cell.bend(bare, part, clean=True)
        finals.append([r["final_angle_deg"] for r in results])
    return np.mean(finals, axis=0) - reference


def _run(daemon, cell, cell_dir: Path) -> dict[str, Any]:
    """One run: the virtual cell bends and scans the newest program's parts, the daemon takes
    them. The program."""
    from hairpin_watch.program import NEXT_NAME

    program = json.loads((cell_dir / "params" / NEXT_NAME).read_text())
    for record in cell.make_run(program):
        outcome = daemon.process_file(cell_dir / "inbox" / record["file"])
        assert outcome is not None and outcome.status == "accepted", outcome
    return program


def _put_aside(cell_dir: Path, label: str) -> None:
    """A part-type change on a one-design cell: journal and programs into history/<label>/."""
    aside = cell_dir / "history" / label
    (aside / "params").mkdir(parents=True)
    for path in cell_dir.glob("journal.sqlite*"):
        shutil.move(path, aside / path.name)
    for path in (cell_dir / "params").iterdir():
        shutil.move(path, aside / "params" / path.name)


def _first_run(label: str, program: dict, records: list, world_run: int, without) -> FirstRun:
    used = program["machine_model"] or {"bends": [], "offset_deg": [], "sd_deg": []}
    return FirstRun(
        label=label,
        world_run=world_run,
        bends=list(used["bends"]),
        with_model_deg=_mean_truth(records, world_run).tolist(),
        without_model_deg=np.asarray(without).tolist(),
        predicted_deg=list(used["offset_deg"]),
        sd_deg=list(used["sd_deg"]),
    )


def run_scenario(
    root: Path,
    *,
    world: str = "realistic",
    parts: int = 6,
    runs_a: int = 3,
    runs_b: int = 1,
    seed: int = 0,
    fmu_path: Path | None = None,
) -> Scenario:
    """The scenario of the module in ``root`` (a fresh folder)."""
    from hairpin_watch.cellfolder import create_cell
    from hairpin_watch.daemon import Daemon
    from hairpin_watch.design import load_design
    from hairpin_watch.machine_model import FILE_NAME
    from hairpin_watch.process_model import load_metamodel
    from plant_fmu.cell import VirtualCell
    from plant_fmu.truth import read_truth
    from plant_fmu.world import load_world

    metamodel = load_metamodel()
    cell_dir = root / "cell"
    create_cell(
        cell_dir, DESIGN_A, parts_per_run=parts, overrides={"recording": {"enabled": False}}
    )
    out = Scenario()
    options = dict(parts_per_run=parts, part_name="p", seed=seed, world=load_world(world),
                   chunks=1, chunk_delay_s=0.0, log=lambda line: None, fmu_path=fmu_path)  # fmt: skip

    def phase(design_file: Path, runs: int, runs_before: int, label: str, score: bool) -> None:
        design = load_design(design_file)
        nominal = {**design.wire, **design.material}
        with (
            Daemon(cell_dir, metamodel=metamodel) as daemon,
            VirtualCell(
                cell_dir, design.elements, nominal, runs_before=runs_before, **options
            ) as cell,
        ):
            for i in range(runs):
                program = _run(daemon, cell, cell_dir)
                if score and i == 0:
                    world_run = runs_before + int(program["run"])
                    without = _without_model(cell, program, design, metamodel, parts)
                    records = read_truth(cell_dir)
                    out.first_runs.append(_first_run(label, program, records, world_run, without))

    phase(DESIGN_A, runs_a, 0, "A", score=False)
    _put_aside(cell_dir, "A")
    shutil.copy(DESIGN_B, cell_dir / "design.json")
    phase(cell_dir / "design.json", runs_b, runs_a, "B run 0", score=True)
    data = json.loads((cell_dir / "design.json").read_text())
    bends = [e for e in data["elements"] if e["kind"] == "B"]
    bends[DIE_CHANGE[0]]["radius_mm"] = DIE_CHANGE[1]
    (cell_dir / "design.json").write_text(json.dumps(data, indent=2) + "\n")
    # the daemon starts on the changed die: it closes the open run and issues the next one
    # B's open run (runs_b) is closed unbent: the next program, runs_b + 1, is world run
    # runs_a + runs_b
    phase(cell_dir / "design.json", 1, runs_a - 1, "B die change", score=True)
    out.truth = read_truth(cell_dir)
    out.model = json.loads((cell_dir / FILE_NAME).read_text())["model"]
    return out

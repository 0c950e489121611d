"""What one event part (a misload, a bad scan) cost the loop, against the same part made right:
shared by tests/loop/test_loop.py and tests/loop/test_spatial.py (issue 10's bounds, 0.02 and
0.01 deg). The daemon's own closing, made again from its journal (benchmarks/loop.py measures
the same over 12 runs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hairpin_watch import demo
from hairpin_watch.config import load_config
from hairpin_watch.design import load_design
from hairpin_watch.journal import Journal
from hairpin_watch.processor import ScanProcessor


def event_lines(events: list[tuple[str, int, int, int, float]]) -> str:
    """World-file ``[[event]]`` tables for (kind, run, part, bend, angle_deg) tuples."""
    return "".join(
        f"\n[[event]]\nkind = '{kind}'\nrun = {run}\npart = {part}\nbend = {bend}\n"
        f"angle_deg = {angle_deg}\n"
        for kind, run, part, bend, angle_deg in events
    )


def moves(cell_dir: Path, world: Path, seed: int, run: int, part: int) -> tuple[float, float]:
    """How far scan ``part`` of run ``run`` moved the next program's die angles (the largest
    over the bends, deg): against the closing without it, and against the closing with the
    same part made right instead (bent again without its misload and scanned without its scan
    error, same scatter, wear, noise and pose), in the cell demo.run_wire ran with ``seed``
    and ``world`` (the default scanner). Checks that the closing made again is the program the
    daemon wrote."""
    from hairpin_watch.cellfolder import virtual_cell_setup
    from plant_fmu.cell import VirtualCell
    from plant_fmu.world import load_world

    config = load_config(cell_dir)
    setup = virtual_cell_setup(cell_dir)
    name = f"{setup['part_name']}_run-{run}_{part}.stl"
    program = json.loads(demo.program_path(cell_dir, run).read_text())
    wire = {**setup["wire"], **setup["material"]}
    with VirtualCell(
        cell_dir,
        setup["elements"],
        wire,
        part_name=setup["part_name"],
        seed=seed,
        world=load_world(str(world)),
        log=lambda line: None,
    ) as cell:
        data, _ = cell.make_part(program, part, clean=True)
    made_right = cell_dir / f"right-{name}"
    made_right.write_bytes(data)
    with Journal(config.journal_path, read_only=True) as journal:
        processor = ScanProcessor(config, load_design(config.design_path), journal)
        with_it = processor.reclose(run).step.bend_deg
        without = processor.reclose(run, [name]).step.bend_deg
        right = processor.reclose(run, replaced={name: processor.deviation_of(made_right)})
    made_right.unlink()
    program = json.loads(demo.program_path(cell_dir, run + 1).read_text())
    assert [op["bend_deg"] for op in program["operations"]] == pytest.approx(with_it, abs=1e-6)
    return (
        float(np.max(np.abs(with_it - without))),
        float(np.max(np.abs(with_it - right.step.bend_deg))),
    )

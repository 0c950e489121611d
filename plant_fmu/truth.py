"""The virtual cell's truth: what the machine really bent, one record per part made.

The virtual cell appends one JSON line per part to ``virtual-cell.jsonl`` in the cell folder
(program parameters, the FMU's final angles, the true wire, what the world did to the part), so
that a test, a benchmark or the demo can score the loop on the truth rather than on the scans.
The daemon never reads it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from plant_fmu.world import PartPlan

TRUTH_FILE = "virtual-cell.jsonl"


def part_index(run: int, part: int) -> int:
    """The FMU's part index (selects the part scatter): distinct per run and part."""
    return int(run) * 1000 + int(part)


def truth_record(
    elements: list[dict[str, Any]],
    program: dict[str, Any],
    plan: PartPlan,
    results: list[dict[str, float]],
    world: str,
    scan_seed: int,
) -> dict[str, Any]:
    """One line of ``virtual-cell.jsonl``: what the machine really bent (``final_angle_deg``,
    ``deviation_deg`` = final - reference, per bend) and what the world did to the part."""
    reference = [e["angle_deg"] for e in elements if e["kind"] == "B"]
    return {
        "run": plan.run,
        "part": plan.part,
        "part_index": part_index(plan.run, plan.part),
        "scan_seed": scan_seed,
        "world": world,
        "batch": plan.batch,
        "wire": plan.wire,
        "parts_bent": plan.parts_bent,
        "misload_deg": list(plan.misload_deg),
        "scan_error_deg": list(plan.scan_error_deg),
        "bend_deg": [op["bend_deg"] for op in program["operations"]],
        "reference_deg": reference,
        "loaded_angle_deg": [r["loaded_angle_deg"] for r in results],
        "final_angle_deg": [r["final_angle_deg"] for r in results],
        "final_radius_mm": [r["final_radius_mm"] for r in results],
        "springback_deg": [r["springback_deg"] for r in results],
        "part_youngs_modulus_gpa": results[0].get("part_youngs_modulus_gpa") if results else None,
        "part_swift_k_mpa": results[0].get("part_swift_k_mpa") if results else None,
        "deviation_deg": [r["final_angle_deg"] - w for r, w in zip(results, reference)],
    }


def read_truth(cell_dir: Path) -> list[dict[str, Any]]:
    """The virtual cell's truth records of a cell folder (one per part made)."""
    path = Path(cell_dir) / TRUTH_FILE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def true_mean_deviation(cell_dir: Path, design: str | None = None) -> dict[int, np.ndarray]:
    """Per run: the mean over its parts of the true deviation (FMU final angle - reference) of
    each bend, deg (``design``: of that part type only, in a cell of several)."""
    by_run: dict[int, list] = {}
    for record in read_truth(cell_dir):
        if design is not None and record.get("design", design) != design:
            continue
        by_run.setdefault(record["run"], []).append(record["deviation_deg"])
    return {run: np.mean(devs, axis=0) for run, devs in sorted(by_run.items())}

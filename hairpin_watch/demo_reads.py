"""What the demo reads off a cell folder after the daemon has worked on it: the geometry
model's error on each accepted scan (against the virtual cell's truth), the deviation a program
was made from, and the scans the daemon rejected. Plain functions over the folder's files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from plant_fmu.cell import rejected_reason


def scan_errors(cell_dir: Path, part: str | None = None) -> np.ndarray:
    """(parts, bends) deg: the angles the geometry model measured on each accepted scan, in the
    order it reported them (not the mirror average a symmetric part's control uses), minus what
    the scanned part showed (the FMU's final angle, plus the world's error of a bad scan),
    matched by file name: the geometry model's error. A scan of a symmetric part does not say
    which end it starts at; its error is taken in the direction closer to the truth. ``part``:
    the scans of that part type only."""
    from hairpin_watch.journal import Journal
    from plant_fmu.truth import read_truth

    truth = {
        r["file"]: np.asarray(r["final_angle_deg"]) + np.asarray(r.get("scan_error_deg") or 0.0)
        for r in read_truth(cell_dir)
    }
    errors = []
    with Journal(Path(cell_dir) / "journal.sqlite", read_only=True) as journal:
        for row in journal.scans(status="accepted"):
            features = json.loads(row["features"] or "{}")
            scanned = features.get("as_scanned_deg")
            if row["name"] not in truth or scanned is None or part not in (None, row["design"]):
                continue
            shown, scanned = truth[row["name"]], np.asarray(scanned)
            ways = {"forward": [scanned], "reverse": [scanned[::-1]]}
            candidates = ways.get(features.get("direction"), [scanned, scanned[::-1]])
            errors.append(min((c - shown for c in candidates), key=lambda e: np.abs(e).max()))
    return np.array(errors)


def control_deviation(program: dict[str, Any]) -> list[float] | None:
    """The mean deviation per bend a program was made from (None for a model-based run 0)."""
    control = program.get("control") or []
    values = [c.get("deviation_deg") for c in control]
    if not values or any(v is None for v in values):
        return None
    return [float(v) for v in values]


def rejected_scans(cell_dir: Path, run: int | None = None, part: str | None = None) -> list[Path]:
    """The daemon's ``rejected/NAME.error.json`` files (of run ``run``'s scans only, and of part
    type ``part`` only, by the virtual cell's file names ``<part>_run-<run>_<k>.stl``, when
    given)."""
    found = sorted((Path(cell_dir) / "rejected").glob("*.error.json"))
    if part is not None:
        found = [f for f in found if f.name.startswith(f"{part}_run-")]
    if run is not None:
        found = [f for f in found if f"_run-{run}_" in f.name]
    return found


def rejects_note(cell_dir: Path, run: int, part: str | None = None) -> str:
    """ ", 1 scan rejected and replaced (first reason)" for a run's progress line (of part type
    ``part``'s scans only, when given), or ""."""
    found = rejected_scans(cell_dir, run, part)
    if not found:
        return ""
    many = "scan" if len(found) == 1 else "scans"
    return f"; {len(found)} {many} rejected and replaced ({rejected_reason(found[0])})"

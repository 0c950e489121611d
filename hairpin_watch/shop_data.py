"""Shop data for the metamodel's training set: the cells' closed runs as DoE rows.

Each closed run measured, per bend, the angle ``y`` the machine made from die angle ``u``. As a
training row that is the metamodel's input at what is known of the bend (the cell's nominal wire
and material, the die radius and axis, ``u``) with the measured springback ``u - y`` as its
output. That is sound only for the part of the springback that is the ideal process's: the row
also carries what this machine adds (home position, compliance, servo, wear) and what the batch
did differently from the nominal E and K, and the metamodel then learns them as if they were the
bend's physics of every machine. So fold a cell's journal in when its machine is calibrated (its
machine model near 0) or to make a metamodel for that cell's machine; the weight (each row
repeated ``weight`` times among the DoE's) says how much it counts against the DoE.

    shop = from_journals([cell_a, cell_b], weight=5, metamodel=Metamodel.load())
    pipeline.regenerate(out, shop=shop)          # the model card records shop["record"]
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hairpin_watch.config import load_config
from hairpin_watch.errors import UserError
from hairpin_watch.journal import Journal


def run_rows(program: dict[str, Any], closing: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """One closed run's rows: x (m, 7) metamodel inputs at the nominal wire (DOE_COLUMNS order)
    and the measured springback (m,) deg, for the bends with a measured mean."""
    from models.runtime import metamodel_inputs

    xs, ys = [], []
    for op, y in zip(program["operations"], closing["measured_deg"]):
        if y is None:
            continue
        u = float(op["bend_deg"])
        xs.append(metamodel_inputs(op, program["wire"], program["material"], u))
        ys.append(u - float(y))
    return np.array(xs).reshape(-1, 7), np.array(ys, float)


def from_journals(cells: Sequence[str | Path], *, weight: int, metamodel: Any) -> dict[str, Any]:
    """The training rows of the cells' journals (read-only): {"x" (n, 7), "springback" (n,),
    "weight", "record"}; rows outside the metamodel's validity and rows of no springback (a bend
    measured at or beyond its die angle) are left out (counted).
    UserError for a folder that is no cell or has no closed run."""
    if weight < 1:
        raise UserError(f"--journal-weight must be at least 1, got {weight}")
    xs, ys, cells_record = [], [], []
    for cell in cells:
        config = load_config(cell)  # UserError for a folder that is no cell
        if not config.journal_path.exists():
            raise UserError(f"{cell}: no journal yet")
        with Journal(config.journal_path, read_only=True) as journal, journal.damage_check():
            closed = [r for r in journal.runs() if r["closing"]]
            runs = 0
            for row in closed:
                closing = json.loads(row["closing"])
                if "measured_deg" not in closing:  # a run closed at a die change
                    continue
                x, y = run_rows(json.loads(row["program"]), closing)
                xs.append(x)
                ys.append(y)
                runs += 1
        cells_record.append({"cell": str(Path(cell).resolve()), "name": config.name, "runs": runs})
    if not any(c["runs"] for c in cells_record):
        raise UserError(f"no closed run in {', '.join(map(str, cells))}")
    x, y = np.vstack(xs), np.concatenate(ys)
    inside = np.array([r is None for r in metamodel.check(x)], bool)
    # a bend measured at or beyond its die angle (a bad scan, an over-bend) has no springback
    # to learn: the training takes the log of springback / angle
    springs = y > 0
    keep = inside & springs
    return {
        "x": x[keep],
        "springback": y[keep],
        "weight": int(weight),
        "record": {
            "cells": cells_record,
            "runs": sum(c["runs"] for c in cells_record),
            "rows": int(keep.sum()),
            "left_out_outside_validity": int((~inside).sum()),
            "left_out_no_springback": int((inside & ~springs).sum()),
            "weight": int(weight),
            "rows_are": "measured springback u - y at the nominal wire, die and die angle u "
            "(machine and batch effects included)",
        },
    }

"""What the log says when a program is issued: the lines a person reads, with their levels.

Pure functions from a program document (:func:`hairpin_watch.program.build_program`) to
``(level, text, run)`` lines; the daemon writes them to its log and the part type's recording.
Levels: WARN for a part left out of a run's mean and for an alarm, INFO otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

Notice = tuple[str, str, int]


def _bends(document: dict[str, Any]) -> str:
    return ", ".join(f"{op['bend_deg']:.3f}" for op in document["operations"])


def first_program(document: dict[str, Any], named: bool) -> list[Notice]:
    """A part type's run 0 (``named``: say which part type, in a cell of several)."""
    alarms = [("WARN", f"alarm: {a}", 0) for a in document["alarms"]]
    of = f" of {document['part']}" if named else ""
    text = (
        f"run 0{of} issued: model-based program from the metamodel inverse "
        f"(bend_deg {_bends(document)})"
    )
    return [*alarms, ("INFO", text, 0)]


def program_issued(run: int, document: dict[str, Any], events: Sequence[str]) -> list[Notice]:
    """A program made from ``run``'s parts: the parts left out of the mean, the controller's
    ``events`` (changes detected, batch estimates), the alarms, the program itself."""
    left_out = [
        ("WARN", f"run {run}: part {s['name']} left out ({s['reason']})", run)
        for s in document["scans"]
        if s["left_out"]
    ]
    said = [("INFO", f"run {run}: {event}", run) for event in events]
    alarms = [("WARN", f"alarm: {a}", int(document["run"])) for a in document["alarms"]]
    issued = (
        f"{document['part']} run {document['run']} issued: bend_deg [{_bends(document)}] from "
        f"{len(document['scans'])} part(s) of run {run}"
    )
    return [*left_out, *said, *alarms, ("INFO", issued, int(document["run"]))]

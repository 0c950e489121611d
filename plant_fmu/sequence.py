"""A cell that bends several part types interleaved: a repeating sequence of designs.

A bending cell making the pins of one stator switches between hairpin types (e.g. A, B, C, A, B,
C, ...). :class:`PartSequence` plays that on one machine: one :class:`~plant_fmu.cell.VirtualCell`
per part type (its design, its program source: ``params/<part>/next.json``, or the OPC UA server's
newest job of that part), one FMU shared by all. Each step bends the next part of the sequence's
current type with that type's program of the moment; a type whose run is complete waits for its
next program before its next part, and while it waits it bends one more part for each scan of
its run that the daemon rejected (as the cell of one part type does). The scans land in the one
``inbox/`` named ``<part>_run-<N>_<k>.stl``; the truth records carry ``design``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from plant_fmu.cell import VirtualCell
from plant_fmu.errors import PlantError


@dataclass
class _Progress:
    program: dict[str, Any] | None = None
    part: int = 0  # the next part of the program's run
    runs_done: int = 0
    records: list[dict[str, Any]] = field(default_factory=list)  # the run's parts delivered


@dataclass
class PartSequence:
    """Several part types on one machine, bent in ``order`` (indices into ``cells``, repeated;
    default: each in turn). ``cells`` share the first one's FMU."""

    cells: Sequence[VirtualCell]
    order: Sequence[int] = ()
    log: Callable[[str], None] = print
    should_stop: Callable[[], bool] = lambda: False
    _progress: list[_Progress] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.cells:
            raise PlantError("part sequence: no part types")
        self.order = list(self.order) or list(range(len(self.cells)))
        if any(not 0 <= i < len(self.cells) for i in self.order):
            raise PlantError(f"part sequence: order {self.order} names no such part type")
        self._progress = [_Progress() for _ in self.cells]

    def close(self) -> None:
        shared = self.cells[0]._bender
        for cell in self.cells[1:]:
            if cell._bender is shared:
                cell._bender = None
            cell.close()
        self.cells[0].close()

    def __enter__(self) -> PartSequence:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def step(self, index: int, timeout_s: float | None = None) -> bool:
        """Bend, scan and deliver the next part of part type ``index`` (waiting for its next
        program when its run is complete). False when asked to stop."""
        cell, state = self.cells[index], self._progress[index]
        if state.program is None or state.part >= cell.parts_per_run:
            last = None if state.program is None else int(state.program["run"])
            program = cell.wait_program(last, timeout_s)
            if program is None:
                return False
            state.program, state.part = program, 0
            state.records = cell.open_run(program)
        if index:
            cell._bender = self.cells[0].bender  # one machine for every part type
        record = cell.deliver_part(state.program, state.part)
        state.records.append(record)
        state.part += 1
        if state.part == cell.parts_per_run:
            state.runs_done += 1
            self.log(
                f"{cell.part_name} run {state.program['run']}: {cell.parts_per_run} parts, last "
                f"true deviation [{', '.join(f'{d:+.3f}' for d in record['deviation_deg'])}] deg"
            )
        return True

    def run(
        self, runs: int | None = None, timeout_s: float | None = None, linger_s: float = 0.0
    ) -> list[int]:
        """Step through the order until each part type has made ``runs`` runs (forever when
        None) or a stop; returns the runs made per part type. ``linger_s``: then, for each part
        type in turn, keep replacing its rejected scans until the daemon has closed its last run
        or for at most that long (:meth:`VirtualCell.linger`)."""
        made = self._step_through(runs, timeout_s)
        if linger_s > 0 and runs is not None and not self.should_stop():
            for cell, state in zip(self.cells, self._progress):
                if state.program is not None and state.runs_done == runs:
                    cell.linger(int(state.program["run"]), linger_s)
        return made

    def _step_through(self, runs: int | None, timeout_s: float | None) -> list[int]:
        k = 0
        while not self.should_stop():
            if runs is not None and all(p.runs_done >= runs for p in self._progress):
                break
            index = self.order[k % len(self.order)]
            k += 1
            if runs is not None and self._progress[index].runs_done >= runs:
                continue
            if not self.step(index, timeout_s):
                break
        return [p.runs_done for p in self._progress]

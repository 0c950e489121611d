"""One scan's decision: measure, match to the design, judge, and plan the next program.

:class:`ScanProcessor` reads the journal but writes nothing and moves no file: it returns a
:class:`Decision` (or raises :class:`~hairpin_watch.rejects.BadScan` with the kind), and the daemon
commits and files it. The next program is computed here, before anything is written, so that a
failure while planning rejects the scan instead of stopping the daemon.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hairpin_watch import control, machine_model, program
from hairpin_watch.config import CellConfig
from hairpin_watch.design import Design
from hairpin_watch.journal import Journal, row_json, utc_now
from hairpin_watch.matching import Match, MatchError, match_design
from hairpin_watch.measure import Measurement, measure_file
from hairpin_watch.r2r import ClosedRun, LastProgram, close_run
from hairpin_watch.rejects import BadScan, RejectKind
from hairpin_watch.tolerance import Verdict, part_verdict, tolerances

if TYPE_CHECKING:
    from hairpin_watch.process_model import ProcessModel

RUN_IN_NAME = re.compile(r"(?<![a-z0-9])run-(\d+)", re.IGNORECASE)  # not "rerun-5"


def run_from_name(name: str) -> int | None:
    """The run named by ``run-<N>`` in a file name (None when it names none)."""
    m = RUN_IN_NAME.search(name)
    return int(m.group(1)) if m else None


def controller_state(step: control.ControlStep, state: control.State) -> dict[str, Any]:
    """The controller state a program is made from, as the journal keeps it (JSON): the
    program's bends (targets, die angles, inverse residuals, inside the validity), its alarms
    and the controller's estimates (:meth:`hairpin_watch.control.State.to_json`)."""
    return {
        "target_deg": step.target_deg.tolist(),
        "bend_deg": step.bend_deg.tolist(),
        "residual_deg": [None if not np.isfinite(r) else float(r) for r in step.residual_deg],
        "inside": step.inside.tolist(),
        "alarms": step.alarms,
        "controller": state.to_json(),
    }


def _left_out_bends(bends_out: Any, reason: str | None) -> dict[str, Any]:
    """A program's scan entry's fields for a part with bends left out ((n,) bool): their BOPs
    and the reason; none for a part kept whole."""
    if reason is None:
        return {}
    return {"left_out_bops": [int(k) + 1 for k in np.flatnonzero(bends_out)], "reason": reason}


@dataclass
class NextProgram:
    """A program to issue: its document, the controller state behind it, its creation time."""

    document: dict[str, Any]
    state: dict[str, Any]
    created: str


@dataclass
class RunClose:
    """This scan completes its run: the run's closing and the program it leads to."""

    program: NextProgram
    part_ids: list[int]  # journal ids of the run's accepted parts before this scan
    left_out: list[bool]  # per part (those parts, then this scan): left out of the mean
    closing: dict[str, Any]  # what the journal keeps with the closed run
    closed: ClosedRun  # the controller's work: statistics, update, alarms, events


@dataclass
class Decision:
    """An accepted scan: what was measured, the match, its verdict, the run it counts for, and
    the run's closing when it completes the run (None otherwise)."""

    measurement: Measurement
    match: Match
    verdict: Verdict
    run: int
    close: RunClose | None
    part: str = ""  # the design (part type) it was judged against


class ScanProcessor:
    """Measures and judges scans for one cell and plans its programs (reads the journal only)."""

    def __init__(
        self,
        config: CellConfig,
        design: Design,
        journal: Journal,
        *,
        measure: Callable[[Path], Measurement] = measure_file,
        metamodel: Any = None,
        wire: dict[str, float] | None = None,
        shares_batch_with: Sequence[str] = (),
    ):
        self.config = config
        self.design = design
        self.part = design.name  # the journal's key of this design's runs and scans
        self.wire = config.wire if wire is None else dict(wire)
        self.batch_group = [self.part, *(d for d in shares_batch_with if d != self.part)]
        self.journal = journal
        # the default geometry model is told the design's nominal wire (a one-sided scan needs it)
        self.measure = (
            partial(measure_file, wire=design.wire) if measure is measure_file else measure
        )
        self._metamodel = metamodel
        self._model: ProcessModel | None = None
        self.reference_deg = np.array([b.angle_deg for b in design.bends])
        self.tolerances = tolerances(design, **config.tolerance)

    @property
    def metamodel(self) -> Any:
        """The springback metamodel (loaded on first use; the part types of a cell share it)."""
        if self._metamodel is None:
            from hairpin_watch.process_model import load_metamodel

            self._metamodel = load_metamodel()
        return self._metamodel

    @property
    def model(self) -> ProcessModel:
        """The metamodel for the design's bends on the design's wire (loaded on first use)."""
        if self._model is None:
            from hairpin_watch.process_model import ProcessModel

            self._model = ProcessModel(self.metamodel, self.design, self.wire, self.config.material)
        return self._model

    def _program(
        self, run: int, step: control.ControlStep, state: control.State, **made_from: Any
    ) -> NextProgram:
        created = utc_now()
        doc = program.build_program(
            cell=self.config.name,
            design=self.design,
            run=run,
            created=created,
            wire=self.wire,
            material=self.config.material,
            bend_deg=step.bend_deg,
            target_deg=step.target_deg,
            residual_deg=step.residual_deg,
            inside=step.inside,
            alarms=step.alarms,
            controller={  # the state too: what a journal rebuilt from the files reads back
                **program.controller_block(self.config.settings, self.config.identify_batch),
                "state": state.to_json(),
            },
            batch=None
            if state.estimate is None
            else {**state.estimate.to_json(), "used": state.batch is not None},
            **made_from,
        )
        return NextProgram(doc, controller_state(step, state), created)

    @property
    def springback(self) -> machine_model.SpringbackFn:
        """The metamodel's springback on a nominal wire (the machine model's input: each run's
        rows on its program's wire, this design's bends on the design's wire)."""
        from hairpin_watch.process_model import nominal_springback

        return nominal_springback(self.model.metamodel)

    def _machine(
        self, state: control.State, bends: np.ndarray, bend_deg: np.ndarray
    ) -> dict[str, Any] | None:
        """Start ``bends`` (n,) bool from the cell's machine model: their level set to its
        prediction at die angles near ``bend_deg``, drift and change sums 0, nothing measured
        (``state`` is changed). The program's ``machine_model`` block, None without a model."""
        model, _ = machine_model.load(self.config.cell_dir)
        if model.runs == 0 or not bends.any():
            return None
        axis = [b.axis for b in self.design.bends]
        radius = np.array([b.radius_mm for b in self.design.bends])
        z, sd = machine_model.predict_bends(
            model, axis, radius, bend_deg, self.wire, self.config.material, self.springback
        )
        use = bends & np.isfinite(z)
        state.level_deg = np.where(use, z, state.level_deg)
        for name in ("drift_deg", "warmup_deg", "cusum_up", "cusum_down", "fresh"):
            setattr(state, name, np.where(use, 0, getattr(state, name)))
        return machine_model.used(model, np.flatnonzero(use), z, sd)

    def _replan(
        self, state: control.State, run: int, last: control.ControlStep | None = None
    ) -> control.ControlStep:
        """The program's bends at the targets of ``state`` (a bend whose target is ``last``'s
        keeps its die angle)."""
        material = None if state.batch is None else state.batch.material
        return control.program_step(
            control.targets(self.reference_deg, state, self.config.settings.law),
            lambda target: self.model.inverse(target, material),
            fallback_deg=self.reference_deg if last is None else last.bend_deg,
            run=run,
            last=last,
        )

    def first_program(self) -> NextProgram:
        """Run 0: the metamodel inverse at the reference angles, made good by the cell's machine
        model where it has one."""
        step = control.first_step(self.reference_deg, self.model.inverse)
        state = control.State.initial(len(self.reference_deg))
        used = self._machine(state, np.ones(len(self.reference_deg), bool), step.bend_deg)
        if used is not None:
            step = self._replan(state, 0)
        return self._program(0, step, state, machine_model=used)

    def die_change(self, run_row: Any) -> tuple[dict[str, Any], NextProgram] | None:
        """When the design's die (radius or axis) differs from the program of ``run_row`` (the
        latest run) on some bends: that run's closing (as it stands: no mean, its parts stay
        journalled) and the next program, the changed bends started from the machine model, the
        others as the controller had them. None without a change."""
        doc = json.loads(run_row["program"])
        changed = machine_model.die_changes(doc["operations"], self.design.bends)
        if not changed.any():
            return None
        run = int(run_row["run"])
        last = LastProgram.from_json(row_json(run_row, "state"), self.reference_deg)
        state = last.state
        state.level_deg = np.where(changed, 0.0, state.level_deg)
        used = self._machine(state, changed, last.bend_deg)
        step = self._replan(state, run + 1, last.step)
        bends = ", ".join(str(k) for k in np.flatnonzero(changed))
        how = "the machine model" if used else "the metamodel (no machine model yet)"
        text = f"die change on bend(s) {bends}: run {run} closed, run {run + 1} from {how}"
        closing = {"die_change": np.flatnonzero(changed).tolist(), "scans": [], "events": [text]}
        return closing, self._program(run + 1, step, state, machine_model=used)

    def decide(
        self, path: Path, name: str, sha256: str, measurement: Measurement | None = None
    ) -> Decision:
        """Judge one scan (content ``sha256``, file name ``name``; ``measurement``: measured
        already, e.g. to tell its design); BadScan with its kind."""
        measurement, match, run = self._judge(path, name, measurement)
        verdict = part_verdict(match.elements, self.design, self.tolerances)
        close = self._close_run(run, match, name, sha256)
        return Decision(measurement, match, verdict, run, close, self.part)

    def _judge(
        self, path: Path, name: str, measurement: Measurement | None
    ) -> tuple[Measurement, Match, int]:
        latest = self.journal.latest_run(self.part)
        assert latest is not None, "run 0 is issued at start"
        run = run_from_name(name)
        if run is None:
            run = int(latest["run"])
        elif self.journal.run_row(run, self.part) is None:
            raise BadScan(
                RejectKind.UNKNOWN_RUN,
                f"run {run} from the file name has no program of {self.part} (latest is run "
                f"{latest['run']})",
            )
        if measurement is None:
            measurement = self.measure(path)  # BadScan for a bad file
        try:
            match = match_design(
                measurement.elements,
                self.design.elements,
                symmetric=self.config.control["symmetric_parts"],
            )
        except MatchError as exc:
            raise BadScan(RejectKind.ANOTHER_PART, str(exc)) from None
        self._check_plausible(match)
        return measurement, match, run

    def _check_plausible(self, match: Match) -> None:
        if not np.all(np.isfinite(match.deviation_deg)):
            raise BadScan(
                RejectKind.UNREADABLE,
                "the geometry model gave no finite angle for BOP "
                f"{int(np.flatnonzero(~np.isfinite(match.deviation_deg))[0]) + 1}",
            )
        limit = self.config.control["max_deviation_deg"]
        worst = int(np.argmax(np.abs(match.deviation_deg)))
        if abs(match.deviation_deg[worst]) > limit:
            raise BadScan(
                RejectKind.IMPLAUSIBLE_DEVIATION,
                f"implausible deviation: BOP {worst + 1} measured "
                f"{match.measured_deg[worst]:.2f} deg vs reference "
                f"{match.reference_deg[worst]:.2f} deg "
                f"({match.deviation_deg[worst]:+.2f} deg, limit {limit:g})",
            )

    def deviation_of(self, path: Path) -> np.ndarray:
        """The deviation (n,) deg a scan file measures against the design, as the daemon would
        take it (no journal, no run, no plausibility check; BadScan for a bad file)."""
        measurement = self.measure(path)
        symmetric = self.config.control["symmetric_parts"]
        return match_design(
            measurement.elements, self.design.elements, symmetric=symmetric
        ).deviation_deg

    def _closing(self, run_row: Any, deviation_deg: np.ndarray) -> ClosedRun:
        """The controller's closing of a run from its parts' deviations (m, n), with the batch
        estimate shared by the designs of this wire spec."""
        last = LastProgram.from_json(row_json(run_row, "state"), self.reference_deg)
        self._share_batch(last)
        return close_run(
            deviation_deg,
            self.reference_deg,
            last,
            settings=self.config.settings,
            outliers=self.config.outliers,
            model=self.model,
            identify_batch=self.config.identify_batch,
            run=int(run_row["run"]),
        )

    def _share_batch(self, last: LastProgram) -> None:
        """Take the newest batch estimate of this design's wire group (another design may have
        made it since this design's last program): the same wire batch for all of them."""
        if len(self.batch_group) < 2:
            return
        shared = self.journal.latest_estimate(self.batch_group)
        if shared is None:
            return
        newest = control.State.from_json(shared, len(self.reference_deg))
        last.state.estimate = newest.estimate
        if self.config.identify_batch and newest.batch is not None:
            last.state.batch = newest.batch

    def reclose(
        self,
        run: int,
        without: Sequence[str] = (),
        replaced: Mapping[str, np.ndarray] | None = None,
    ) -> ClosedRun:
        """Run ``run``'s closing made again from the journal's parts (a what-if; nothing is
        written): the scans named in ``without`` taken out, those in ``replaced`` with other
        deviations (n,) deg, e.g. of the same part bent or scanned right."""
        run_row = self.journal.run_row(run, self.part)
        if run_row is None:
            raise ValueError(f"run {run} has no program")
        rows = [
            r for r in self.journal.accepted_parts(run, self.part) if r["name"] not in set(without)
        ]
        other = replaced or {}
        dev = np.array(
            [
                other[r["name"]]
                if r["name"] in other
                else json.loads(r["features"])["deviation_deg"]
                for r in rows
            ],
            dtype=float,
        )
        return self._closing(run_row, dev)

    def _close_run(self, run: int, match: Match, name: str, sha256: str) -> RunClose | None:
        """If this scan completes its run: the run's statistics (outliers left out), the
        controller's step and the next program. None otherwise."""
        run_row = self.journal.run_row(run, self.part)
        assert run_row is not None, "checked in _judge"
        parts = self.journal.accepted_parts(run, self.part)
        if run_row["closed_at"] is not None or len(parts) + 1 < self.config.parts_per_run:
            return None
        names = [p["name"] for p in parts] + [name]
        shas = [p["sha256"] for p in parts] + [sha256]
        features = [json.loads(p["features"]) for p in parts]
        dev = np.array([f["deviation_deg"] for f in features] + [match.deviation_deg.tolist()])
        closed = self._closing(run_row, dev)
        stats, step = closed.stats, closed.step
        step.alarms = closed.alarms
        scans = [
            {"name": n, "sha256": h, "left_out": bool(o), **_left_out_bends(bends, r)}
            for n, h, o, bends, r in zip(
                names, shas, stats.left_out, stats.bends_out, stats.reasons
            )
        ]
        next_program = self._program(
            run + 1,
            step,
            closed.state,
            measured_deg=self.reference_deg + stats.mean_deg,
            deviation_deg=stats.mean_deg,
            stderr_deg=stats.stderr_deg,
            update=closed.update,
            scans=scans,
        )
        closing = {
            "deviation_deg": stats.mean_deg.tolist(),
            "measured_deg": (self.reference_deg + stats.mean_deg).tolist(),
            "stderr_deg": stats.stderr_deg.tolist(),
            "scans": scans,
            "changes": closed.update.changed.tolist(),
            "events": closed.events,
        }
        return RunClose(
            next_program, [p["id"] for p in parts], stats.left_out.tolist(), closing, closed
        )

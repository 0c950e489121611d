"""The cell's part types at work: one :class:`~hairpin_watch.processor.ScanProcessor` per design, a
scan routed to its design, and designs added to a running cell.

A scan goes to the design its file name names (:func:`hairpin_watch.parttypes.by_token`); a name
that names none is measured and matched against every design
(:func:`hairpin_watch.parttypes.assign_by_shape`). A one-design cell takes every scan for its
design, as before part types (a scan of another part is rejected by the match, ``another-part``).

:meth:`Parts.reload` reads ``cell.toml`` again (the daemon calls it when the file changed): a
design added to ``cell.designs`` is taken in (the daemon issues its run 0); any other change is
said to need a restart, and the daemon goes on with what it has.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hairpin_watch.config import CONFIG_NAME, CellConfig, load_config
from hairpin_watch.errors import UserError
from hairpin_watch.journal import Journal
from hairpin_watch.measure import Measurement, measure_file
from hairpin_watch.parttypes import PartType, assign_by_shape, by_token, part_types, wire_group
from hairpin_watch.processor import Decision, ScanProcessor


class Parts:
    """The part types of one daemon and their processors (in ``cell.toml``'s order)."""

    def __init__(
        self,
        config: CellConfig,
        journal: Journal,
        *,
        measure: Callable[[Path], Measurement] = measure_file,
        metamodel: Any = None,
    ):
        self.config, self.journal, self.measure = config, journal, measure
        self._metamodel = metamodel
        self.types: dict[str, PartType] = {}
        self.processors: dict[str, ScanProcessor] = {}
        for part in part_types(config):
            self._add(part)

    def _add(self, part: PartType) -> ScanProcessor:
        self.types[part.name] = part
        first = next(iter(self.processors.values()), None)
        metamodel = self._metamodel if first is None else first.metamodel
        processor = ScanProcessor(
            self.config,
            part.design,
            self.journal,
            measure=self.measure,
            metamodel=metamodel,
            wire=part.wire,
        )
        self.processors[part.name] = processor
        for p in self.processors.values():  # the designs of one wire spec share the batch
            p.batch_group = [p.part] + [
                t.name for t in self.types.values() if t.name != p.part and t.group == part.group
            ]
        return processor

    @property
    def params_dirs(self) -> dict[str, Path]:
        return {name: t.params_dir for name, t in self.types.items()}

    def decide(self, path: Path, name: str, sha256: str) -> Decision:
        """The decision on one scan by its design's processor (BadScan with the kind)."""
        if len(self.processors) == 1:
            return next(iter(self.processors.values())).decide(path, name, sha256)
        part = by_token(name, self.config.part_pattern, list(self.processors))
        if part is not None:
            return self.processors[part].decide(path, name, sha256)
        # measured with the first design's nominal wire (a scan from one side needs one); a
        # design of another conductor measures the scan again with its own
        first = next(iter(self.processors.values()))
        measurement = first.measure(path)  # BadScan for a bad file
        part, _ = assign_by_shape(
            measurement.elements,
            {n: t.design.elements for n, t in self.types.items()},
            symmetric=self.config.control["symmetric_parts"],
            max_deviation_deg=float(self.config.control["max_deviation_deg"]),
        )
        same_wire = wire_group(self.types[part].design.wire) == wire_group(first.design.wire)
        return self.processors[part].decide(path, name, sha256, measurement if same_wire else None)

    def reload(self) -> tuple[list[ScanProcessor], str | None]:
        """Read ``cell.toml`` again: the processors of designs added (their run 0 is the
        daemon's to issue) and what else changed that needs a restart (None: nothing).
        UserError when the file is wrong now (the daemon keeps what it has)."""
        config = load_config(self.config.cell_dir)
        fresh = part_types(config)
        added = [self._add(t) for t in fresh if t.name not in self.types]
        self.config.data["cell"]["designs"] = config.data["cell"]["designs"]
        others = [
            f"[{section}]"
            for section in config.data
            if config.data[section] != self.config.data[section]
        ]
        gone = [n for n in self.types if n not in {t.name for t in fresh}]
        if gone:
            others.append(f"design(s) {', '.join(gone)} taken out")
        return added, (", ".join(others) if others else None)

    def newest(self, part: str) -> dict[str, Any]:
        """The newest program document of ``part``."""
        row = self.journal.latest_run(part)
        assert row is not None, "run 0 is issued at start"
        return dict(json.loads(row["program"]))

    def label(self, part: str) -> str | None:
        """The recording's prefix of a part type (None in a one-design cell: today's paths)."""
        return part if len(self.processors) > 1 else None

    def note(self, run: int, part: str) -> str:
        """What an accepted scan that closes no run adds to its log line."""
        run_row = self.journal.run_row(run, part)
        assert run_row is not None
        if run_row["closed_at"] is not None:
            return f"; run {run} is closed already (late part, recorded only)"
        n_parts = len(self.journal.accepted_parts(run, part)) + 1
        return f"; run {run}: {n_parts} of {self.config.parts_per_run} parts"

    def check_not_replaced(self, part: str) -> None:
        """UserError when ``part`` has no programs yet where the journal's programs of a design
        no longer listed were (``params/`` itself: the cell's design was replaced)."""
        gone = [d for d in self.journal.designs() if d not in self.processors]
        if gone and self.types[part].params_dir == self.config.folder("params"):
            raise UserError(
                f"{self.config.design_path.name} is no longer the design the journal's programs "
                f"were made for (part {gone[-1]}); start a new cell folder"
            )

    def forget(self, part: str) -> None:
        """Drop a design added by :meth:`reload` whose run 0 could not be issued."""
        self.types.pop(part, None)
        self.processors.pop(part, None)


def config_stamp(cell_dir: Path) -> tuple[int, int, int] | None:
    """What tells that ``cell.toml`` changed (mtime, size, inode); None when it is gone."""
    try:
        st = os.stat(Path(cell_dir) / CONFIG_NAME)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size, st.st_ino)

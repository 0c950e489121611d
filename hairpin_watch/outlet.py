"""The daemon's OPC UA outlet: the ``[opcua]`` section of ``cell.toml`` wired to
:class:`~hairpin_watch.opcua_handoff.JobHandoff`.

The folder hand-off in ``params/`` always stays (the audit copy); with an endpoint set, every
program is also stored as a job on the machine:

- at start, the hand-off is checked and started (a set-up mistake is
  :class:`~plant_fmu.opcua_security.OpcuaSetupError`: one line, exit 2) and the newest program of
  each part type is offered (idempotent: this covers a crash between writing a program and
  offering it);
- after each program's files are written it is offered (:meth:`Outlet.offer`); a failure to queue
  it (the record on a full disk) is logged, the folder copy stands, and it is offered again at the
  next start;
- at exit the delivery thread stops (queued jobs stay queued, on disk).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from hairpin_watch.config import CellConfig

log = logging.getLogger(__name__)


class Outlet:
    """The OPC UA hand-off of one cell's daemon (see the module docstring)."""

    def __init__(self, config: CellConfig):
        from hairpin_watch.opcua_handoff import JobHandoff, cell_settings

        opcua = config.opcua
        credentials = config.path_in_cell(opcua["credentials"]) if opcua["credentials"] else None
        self.settings = cell_settings(config.cell_dir, opcua["endpoint"], credentials)
        first_s, most_s = config.opcua_retry_s
        self.handoff = JobHandoff(self.settings, retry_initial_s=first_s, retry_max_s=most_s)

    @classmethod
    def of(cls, config: CellConfig) -> Outlet | None:
        """The cell's outlet, or None when ``[opcua]`` names no endpoint."""
        return cls(config) if config.opcua["endpoint"] else None

    def start(self, newest: Iterable[dict[str, Any]]) -> None:
        """Check the set-up (OpcuaSetupError), start delivering and offer ``newest`` (the
        newest program of each part type)."""
        self.handoff.start()
        for document in newest:
            self.offer(document)

    def offer(self, document: dict[str, Any]) -> None:
        """Queue a written program for the machine; a failure is logged, never raised."""
        try:
            self.handoff.submit(document)
        except Exception as exc:  # a full disk under opcua/, a locked record
            log.warning(
                "OPC UA: %s run %s not queued (%s: %s); the folder copy stands, offered again "
                "at the next start",
                document.get("part"),
                document.get("run"),
                type(exc).__name__,
                exc,
            )

    def close(self) -> None:
        self.handoff.close()


def outlet_status(config: CellConfig) -> dict[str, Any] | None:
    """The hand-off's record as ``status`` shows it (read-only): endpoint, counts (queued,
    acknowledged, refused), the last acknowledged job and ``waiting``: the oldest queued job
    (job_order_id, queued_at, attempts, error: why the last attempt failed) or None; None
    without ``[opcua]``."""
    endpoint = config.opcua["endpoint"]
    if not endpoint:
        return None  # before the import: a cell without OPC UA does not load asyncua (0.9 s)
    from hairpin_watch.opcua_handoff import OPCUA_DIR, RECORD_FILE, HandoffRecord, read_status

    path = Path(config.cell_dir) / OPCUA_DIR / RECORD_FILE
    if not path.exists():
        return {"endpoint": endpoint, "counts": None, "last_acknowledged": None, "waiting": None}
    record = HandoffRecord(path, readonly=True)
    try:
        queued = [r for r in record.rows() if r["state"] == "queued"]
    finally:
        record.close()
    keys = ("job_order_id", "queued_at", "attempts", "error")
    waiting = {k: queued[0][k] for k in keys} if queued else None
    return {"endpoint": endpoint, **read_status(path), "waiting": waiting}

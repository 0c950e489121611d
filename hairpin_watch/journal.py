"""The cell's journal: one SQLite file that makes the daemon restartable.

Every scan the daemon has taken is a row (name, sha256, status accepted / rejected / duplicate,
run, measured features as JSON, error text). Every issued bending program is a row in ``runs``
together with the controller state that made it (targets, bending parameters) and, once the run is
closed, the mean deviation it was closed with. A scan and the program it leads to are committed in
one transaction, so after a crash the journal is either before the scan or after it: a restart
re-takes the scan or finishes its file moves, never both, and never counts it twice.

``held`` lists inbox entries that cannot leave the inbox (an immutable file, a non-file where
``rejected/`` is another file system): the daemon journalled them once and ignores them until the
entry changes (its lstat identity: device, inode, size, mtime, ctime). A damaged file raises
:class:`JournalDamaged` (one line naming the previous good copy, :mod:`hairpin_watch.backups`).
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hairpin_watch import backups
from hairpin_watch.errors import UserError
from hairpin_watch.faults import is_damage
from hairpin_watch.rejects import DECIDED_BY_NAME

SCHEMA = """
CREATE TABLE IF NOT EXISTS scans (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('accepted', 'rejected', 'duplicate')),
    run INTEGER,
    outlier INTEGER NOT NULL DEFAULT 0,
    features TEXT,
    error TEXT,
    duplicate_of INTEGER,
    received_at TEXT NOT NULL,
    filed_at TEXT,
    design TEXT
);
CREATE INDEX IF NOT EXISTS scans_sha ON scans (sha256);
CREATE INDEX IF NOT EXISTS scans_run ON scans (run, status);
CREATE TABLE IF NOT EXISTS runs (
    design TEXT NOT NULL,
    run INTEGER NOT NULL,
    created_at TEXT NOT NULL,
    state TEXT NOT NULL,
    program TEXT NOT NULL,
    closed_at TEXT,
    closing TEXT,
    PRIMARY KEY (design, run)
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS scans_unfiled ON scans (id) WHERE filed_at IS NULL;
CREATE TABLE IF NOT EXISTS held (
    name TEXT PRIMARY KEY,
    identity TEXT NOT NULL,
    scan_id INTEGER,
    reason TEXT NOT NULL,
    since TEXT NOT NULL
);
"""
#: 2: runs per design (part types): runs keyed by (design, run), scans.design
SCHEMA_VERSION = "2"
_RUNS_V2 = (
    SCHEMA[SCHEMA.index("CREATE TABLE IF NOT EXISTS runs") :]
    .split(";")[0]
    .replace("IF NOT EXISTS runs", "runs_v2")
)


def utc_now() -> str:
    """ISO 8601 UTC timestamp with milliseconds, e.g. 2026-12-13T16:01:29.123Z."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JournalDamaged(UserError):
    """The journal file is damaged (corrupt, or no SQLite database): one line that names the
    previous good copy and the way back."""

    def __init__(self, path: Path, error: BaseException):
        detail = str(error).splitlines()[0] if str(error) else type(error).__name__
        super().__init__(
            f"{path.name} is damaged: {detail}; the previous copy is "
            f"{backups.previous_copy(path)}; recover with `hairpin-watch journal recover "
            f"{path.parent}`"
        )
        self.path = path


def entry_identity(entry: os.stat_result) -> str:
    """An inbox entry's lstat identity (changes when it is rewritten, replaced or chattr'ed)."""
    return f"{entry.st_dev}:{entry.st_ino}:{entry.st_size}:{entry.st_mtime_ns}:{entry.st_ctime_ns}"


class Journal:
    """The SQLite journal of one cell. Not shared between threads: one daemon thread owns it.

    ``Journal(path)`` opens it for the daemon (created and migrated when needed);
    ``Journal(path, read_only=True)`` opens an existing one for a reader beside a running daemon
    (``status``): no schema, no migration, no write (FileNotFoundError when there is none)."""

    def __init__(self, path: str | Path, *, read_only: bool = False):
        self.path = Path(path)
        if read_only:
            if not self.path.is_file():
                raise FileNotFoundError(2, "No such file or directory", str(self.path))
            self.db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
            self.db.row_factory = sqlite3.Row
            with self.damage_check():
                self.db.execute("SELECT count(*) FROM sqlite_master").fetchone()
                columns = {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}
            self.has_design = "design" in columns  # False: schema 1, until the daemon migrates
            return
        # isolation_level=None: we open transactions ourselves (BEGIN IMMEDIATE) so that a scan
        # and its program land together or not at all.
        self.db = sqlite3.connect(str(self.path), isolation_level=None, timeout=30.0)
        self.db.row_factory = sqlite3.Row
        with self.damage_check():
            self._migrate()

    def damage_check(self) -> _DamageCheck:
        """``with journal.damage_check():`` turns SQLite's "corrupt" / "not a database" errors
        into :class:`JournalDamaged`."""
        return _DamageCheck(self.path)

    def check(self) -> None:
        """JournalDamaged unless ``PRAGMA quick_check`` passes (the daemon's check at start)."""
        with self.damage_check():
            result = self.db.execute("PRAGMA quick_check").fetchone()[0]
        if result != "ok":
            raise JournalDamaged(self.path, sqlite3.DatabaseError(result))

    def backup(self, keep: int) -> Path:
        """A new rolling backup (:func:`hairpin_watch.backups.make_backup`)."""
        return backups.make_backup(self.db, self.path, keep=keep)

    def _migrate(self) -> None:
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(SCHEMA)
        columns = {r[1] for r in self.db.execute("PRAGMA table_info(scans)")}
        if "filed_at" not in columns:  # journals of the first daemon version
            self.db.execute("ALTER TABLE scans ADD COLUMN filed_at TEXT")
            self.db.execute("UPDATE scans SET filed_at = received_at")
        if "design" not in {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}:
            self._migrate_to_designs(has_column="design" in columns)
        self.db.execute("CREATE INDEX IF NOT EXISTS scans_design ON scans (design, run, status)")
        self.db.execute(
            "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (SCHEMA_VERSION,)
        )
        self.has_design = True

    def _migrate_to_designs(self, *, has_column: bool) -> None:
        """Schema 1 -> 2 in place, in one transaction: the runs keyed by (design, run), the
        design being the part of each run's program; the accepted and duplicate scans of a
        one-design journal get that part."""
        with self.transaction():
            self.db.execute(_RUNS_V2)
            self.db.execute(
                "INSERT INTO runs_v2 SELECT json_extract(program, '$.part'), run, created_at, "
                "state, program, closed_at, closing FROM runs ORDER BY run"
            )
            self.db.execute("DROP TABLE runs")
            self.db.execute("ALTER TABLE runs_v2 RENAME TO runs")
            if not has_column:
                self.db.execute("ALTER TABLE scans ADD COLUMN design TEXT")
            self.db.execute(
                "UPDATE scans SET design = (SELECT design FROM runs ORDER BY rowid DESC LIMIT 1) "
                "WHERE design IS NULL AND status != 'rejected'"
            )
            self.db.execute(
                "INSERT OR REPLACE INTO meta VALUES ('schema_version', ?)", (SCHEMA_VERSION,)
            )

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # transactions -------------------------------------------------------------------------
    def transaction(self) -> _Transaction:
        return _Transaction(self.db)

    # scans --------------------------------------------------------------------------------
    def add_scan(
        self,
        *,
        name: str,
        sha256: str,
        status: str,
        run: int | None = None,
        features: dict[str, Any] | None = None,
        error: str | None = None,
        duplicate_of: int | None = None,
        outlier: bool = False,
        received_at: str | None = None,
        design: str | None = None,
    ) -> int:
        cur = self.db.execute(
            "INSERT INTO scans (name, sha256, status, run, outlier, features, error, duplicate_of,"
            " received_at, design) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                name,
                sha256,
                status,
                run,
                int(outlier),
                None if features is None else json.dumps(features),
                error,
                duplicate_of,
                received_at or utc_now(),
                design,
            ),
        )
        assert cur.lastrowid is not None
        return int(cur.lastrowid)

    def mark_filed(self, scan_id: int) -> None:
        """The scan's file has been moved to archive/ or rejected/ (its effects are complete)."""
        self.db.execute("UPDATE scans SET filed_at = ? WHERE id = ?", (utc_now(), scan_id))

    def unfiled_rows(self) -> list[sqlite3.Row]:
        """Every decided scan whose file was not moved yet, oldest first."""
        return self.db.execute("SELECT * FROM scans WHERE filed_at IS NULL ORDER BY id").fetchall()

    # held entries -------------------------------------------------------------------------
    def hold(self, name: str, entry: os.stat_result, scan_id: int | None, reason: str) -> None:
        """``name`` cannot leave the inbox: ignore it while its identity stays ``entry``'s."""
        self.db.execute(
            "INSERT OR REPLACE INTO held VALUES (?, ?, ?, ?, ?)",
            (name, entry_identity(entry), scan_id, reason, utc_now()),
        )

    def is_held(self, name: str, entry: os.stat_result) -> bool:
        """The entry is held and unchanged since (so the daemon ignores it)."""
        row = self.db.execute("SELECT identity FROM held WHERE name = ?", (name,)).fetchone()
        return row is not None and row[0] == entry_identity(entry)

    def release(self, name: str) -> None:
        self.db.execute("DELETE FROM held WHERE name = ?", (name,))

    def held_entries(self) -> list[sqlite3.Row]:
        """The held entries, oldest first (none in a journal older than the held table)."""
        if not self.db.execute("SELECT 1 FROM sqlite_master WHERE name = 'held'").fetchone():
            return []
        return self.db.execute("SELECT * FROM held ORDER BY since").fetchall()

    def unfiled(self, name: str, sha256: str) -> sqlite3.Row | None:
        """A decided scan whose file was not moved yet (a crash between commit and move)."""
        return self.db.execute(
            "SELECT * FROM scans WHERE name = ? AND sha256 = ? AND filed_at IS NULL "
            "ORDER BY id DESC LIMIT 1",
            (name, sha256),
        ).fetchone()

    def mark_outliers(self, scan_ids: Iterable[int]) -> None:
        self.db.executemany("UPDATE scans SET outlier = 1 WHERE id = ?", [(i,) for i in scan_ids])

    def first_by_sha(self, sha256: str) -> sqlite3.Row | None:
        """The first non-duplicate row with this content (the one that had the effect), a
        reject of the file's name aside (:data:`~hairpin_watch.rejects.DECIDED_BY_NAME`: the
        content under another name is decided again)."""
        by_name = ", ".join(f"'{kind}'" for kind in DECIDED_BY_NAME)
        return self.db.execute(
            "SELECT * FROM scans WHERE sha256 = ? AND status != 'duplicate' AND NOT ("
            f"status = 'rejected' AND coalesce(json_extract(features, '$.kind'), '') IN ({by_name})"
            ") ORDER BY id LIMIT 1",
            (sha256,),
        ).fetchone()

    def known(self, name: str, sha256: str) -> sqlite3.Row | None:
        """The last row for exactly this file (name and content)."""
        return self.db.execute(
            "SELECT * FROM scans WHERE name = ? AND sha256 = ? ORDER BY id DESC LIMIT 1",
            (name, sha256),
        ).fetchone()

    def known_names(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT name FROM scans")}

    def _of(self, design: str | None) -> tuple[str, list[Any]]:
        """The SQL condition for one design (none: any design, or a schema-1 journal)."""
        if design is None or not self.has_design:
            return "", []
        return " AND design = ?", [design]

    def accepted_parts(self, run: int, design: str | None = None) -> list[sqlite3.Row]:
        """The accepted scans of ``design``'s run ``run`` (any design's when None), in order."""
        where, args = self._of(design)
        return self.db.execute(
            f"SELECT * FROM scans WHERE run = ? AND status = 'accepted'{where} ORDER BY id",
            [run, *args],
        ).fetchall()

    def scans(self, limit: int | None = None, status: str | None = None) -> list[sqlite3.Row]:
        sql = "SELECT * FROM scans"
        params: list[Any] = []
        if status:
            sql += " WHERE status = ?"
            params.append(status)
        sql += " ORDER BY id DESC"
        if limit:
            sql += f" LIMIT {int(limit)}"
        return list(reversed(self.db.execute(sql, params).fetchall()))

    def recent_rejects(self, limit: int) -> list[dict[str, Any]]:
        """The newest ``limit`` rejected scans, newest first: name, sha256, error, received_at."""
        return [
            dict(r)
            for r in self.db.execute(
                "SELECT name, sha256, error, received_at FROM scans WHERE status = 'rejected' "
                "ORDER BY id DESC LIMIT ?",
                (limit,),
            )
        ]

    def count_accepted(self, run: int, design: str | None = None) -> int:
        """How many scans were accepted for ``design``'s run ``run``."""
        return len(self.accepted_parts(run, design))

    def last_scan_id(self) -> int | None:
        """The newest scan's id (None in an empty journal)."""
        row = self.db.execute("SELECT MAX(id) FROM scans").fetchone()
        return None if row[0] is None else int(row[0])

    def run_parts(self, design: str | None = None) -> list[sqlite3.Row]:
        """The accepted scans of ``design`` (any design's when None) that count for a run, in
        order: id, run, name, outlier (1: its run's mean left some of its bends out), features."""
        where, args = self._of(design)
        return self.db.execute(
            "SELECT id, run, name, outlier, features FROM scans WHERE status = 'accepted' "
            f"AND run IS NOT NULL{where} ORDER BY id",
            args,
        ).fetchall()

    def counts(self) -> dict[str, int]:
        """Scans per status (accepted, rejected, duplicate), only those with any."""
        return {
            r[0]: r[1]
            for r in self.db.execute("SELECT status, COUNT(*) FROM scans GROUP BY status")
        }

    # runs ---------------------------------------------------------------------------------
    def add_run(
        self,
        run: int,
        *,
        state: dict[str, Any],
        program: dict[str, Any],
        created_at: str,
        design: str | None = None,
    ) -> None:
        """A new program of ``design`` (default: the program's part)."""
        self.db.execute(
            "INSERT INTO runs (design, run, created_at, state, program) VALUES (?, ?, ?, ?, ?)",
            (
                design or str(program.get("part", "")),
                run,
                created_at,
                json.dumps(state),
                json.dumps(program),
            ),
        )

    def close_run(self, run: int, closing: dict[str, Any], design: str | None = None) -> None:
        where, args = self._of(design)
        self.db.execute(
            f"UPDATE runs SET closed_at = ?, closing = ? WHERE run = ?{where}",
            [utc_now(), json.dumps(closing), run, *args],
        )

    def latest_run(self, design: str | None = None) -> sqlite3.Row | None:
        """The newest program of ``design`` (of any design when None)."""
        where, args = self._of(design)
        return self.db.execute(
            f"SELECT * FROM runs WHERE 1{where} ORDER BY rowid DESC LIMIT 1", args
        ).fetchone()

    def run_row(self, run: int, design: str | None = None) -> sqlite3.Row | None:
        where, args = self._of(design)
        return self.db.execute(
            f"SELECT * FROM runs WHERE run = ?{where} ORDER BY rowid LIMIT 1", [run, *args]
        ).fetchone()

    def runs(self, design: str | None = None) -> list[sqlite3.Row]:
        """The programs of ``design`` (every design's when None), in the order issued."""
        where, args = self._of(design)
        return self.db.execute(f"SELECT * FROM runs WHERE 1{where} ORDER BY rowid", args).fetchall()

    def designs(self) -> list[str]:
        """The designs the journal has programs of, in the order of their first program."""
        if not self.has_design:
            row = self.latest_run()
            return [] if row is None else [json.loads(row["program"])["part"]]
        rows = self.db.execute("SELECT design FROM runs GROUP BY design ORDER BY min(rowid)")
        return [r[0] for r in rows]

    def latest_estimate(self, designs: Iterable[str]) -> dict[str, Any] | None:
        """The controller state (``state.controller``) of the newest program among ``designs``
        that carries a batch estimate (the one they share), or None."""
        names = list(designs)
        marks = ", ".join("?" for _ in names)
        rows = self.db.execute(
            f"SELECT state FROM runs WHERE design IN ({marks}) ORDER BY rowid DESC", names
        )
        for (text,) in rows:
            controller = json.loads(text).get("controller") or {}
            if controller.get("estimate") is not None:
                return dict(controller)
        return None


class _DamageCheck:
    def __init__(self, path: Path):
        self.path = path

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        if exc is not None and is_damage(exc):
            raise JournalDamaged(self.path, exc) from None


class _Transaction:
    """``with journal.transaction():`` BEGIN IMMEDIATE ... COMMIT, ROLLBACK on an exception."""

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            try:
                self.db.execute("COMMIT")
                return
            except sqlite3.Error:
                if self.db.in_transaction:
                    self.db.execute("ROLLBACK")
                raise
        if self.db.in_transaction:  # SQLite may have rolled back itself (disk full)
            self.db.execute("ROLLBACK")


def row_json(row: sqlite3.Row | None, key: str) -> Any:
    """Decode a JSON column (None stays None)."""
    if row is None or row[key] is None:
        return None
    return json.loads(row[key])


def describe_counts(counts: dict[str, int], none: str = "none") -> str:
    """:meth:`Journal.counts` as a user reads it: ``3 accepted, 2 rejected`` (``none`` for none)."""
    return ", ".join(f"{n} {status}" for status, n in sorted(counts.items())) or none

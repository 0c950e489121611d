"""Why a scan had no effect: the reject kinds, in one place, and the exception that carries one.

A kind is decided where the fault is found (the inbox entry check, the file check, the geometry
model, the match, the plausibility check) and travels with the exception; it is never read back out
of the message, so a message can be reworded freely. The kinds are what ``<name>.error.json``, the
journal (``features`` of a rejected scan) and :class:`hairpin_watch.daemon.Outcome` carry, and what
the README lists.

A reason never quotes the file's content: :func:`content_free` takes out what a third-party parser
may have echoed from the file (quoted text, an exception's detail) before a reason is written
anywhere.
"""

from __future__ import annotations

import re
from enum import StrEnum

MAX_REASON_CHARS = 240
#: 'quoted' or "quoted" text (also b'...'): where parsers echo the bytes they choked on; a quote
#: right after a letter or digit is an apostrophe (the wire's width), not a quote
_QUOTED = re.compile(r"""(?<![^\W_])(?:b?'[^']*'?|b?"[^"]*"?)""")
#: "(SomeError: detail)": a parser's exception with its detail; the type alone is kept
_EXC_DETAIL = re.compile(r"\(([A-Z]\w*(?:Error|Exception|Warning|Exit))(?::.*)?\)")
_UNPRINTABLE = re.compile(r"[^\x20-\x7e\u00a0-\u024f\u2026]")


class RejectKind(StrEnum):
    """The kinds of rejected scan (their values are the words in files and the journal)."""

    NOT_A_FILE = "not-a-file"  # a symlink, FIFO, socket, device or directory: never opened
    FOREIGN_OWNER = "foreign-owner"  # a regular file owned by another user: never opened
    TOO_LARGE = "too-large"  # larger than watch.max_scan_mb: never read
    EMPTY = "empty"  # a zero-byte file
    WRONG_FORMAT = "wrong-format"  # not a scan format hairpin-watch reads
    UNREADABLE = "unreadable"  # truncated, corrupt, no hairpin in it, or cannot be opened
    ANOTHER_PART = "another-part"  # the elements do not match the design in either direction
    AMBIGUOUS_PART = "ambiguous-part"  # fits two of the cell's designs about equally
    IMPLAUSIBLE_DEVIATION = "implausible-deviation"  # beyond control.max_deviation_deg
    UNKNOWN_RUN = "unknown-run"  # run-<N> in the name has no program
    DUPLICATE = "duplicate"  # the same content as a scan rejected before
    INTERNAL_ERROR = "internal-error"  # a defect in hairpin-watch: traceback in the log


#: rejects that are the file name's fault, not the content's: the same content under a corrected
#: name (or once its run has a program) is decided again, not a duplicate of the reject
DECIDED_BY_NAME = (RejectKind.UNKNOWN_RUN, RejectKind.AMBIGUOUS_PART)

#: rejects whose file's geometry was read (the recording shows their mesh)
GEOMETRY_READ = (RejectKind.UNREADABLE, RejectKind.ANOTHER_PART, RejectKind.IMPLAUSIBLE_DEVIATION)


class BadScan(Exception):
    """The scan is rejected: ``kind`` (a :class:`RejectKind`) and a one-line ``reason``."""

    def __init__(self, kind: RejectKind, reason: str):
        super().__init__(reason)
        self.kind = RejectKind(kind)
        self.reason = reason


def content_free(reason: str) -> str:
    """``reason`` as one printable line of at most :data:`MAX_REASON_CHARS` that quotes nothing
    of the file: quoted text becomes ``'…'`` and ``(SomeError: detail)`` becomes
    ``(SomeError)`` (that is where parsers echo the bytes they could not read); the rest, which
    the geometry model and the daemon compose from names and numbers, is kept."""
    line = reason.splitlines()[0] if reason else ""
    line = _EXC_DETAIL.sub(r"(\1)", _QUOTED.sub("'…'", line))
    line = _UNPRINTABLE.sub("?", line).strip()
    if len(line) > MAX_REASON_CHARS:
        line = line[: MAX_REASON_CHARS - 1] + "…"
    return line or "no reason given"

"""``hairpin-watch watch CELL_DIR``: the daemon in the foreground."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "watch",
        help="run the daemon on a cell folder until SIGTERM/SIGINT",
        description="Watch CELL_DIR/inbox: measure each complete scan, run the control law, "
        "write params/run-<NNNNNN>.json and params/next.json atomically, journal and "
        "record everything. On first start with an empty params/ it writes run 0 "
        "from the metamodel inverse. SIGTERM/SIGINT: finish the scan in hand, "
        "flush, exit 0. Log lines go to stderr and CELL_DIR/hairpin-watch.log.",
    )
    p.add_argument("cell_dir", metavar="CELL_DIR", type=Path)
    p.add_argument(
        "--once",
        action="store_true",
        help="process the inbox as it is now, then exit (no observer)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    stop = stop_on_signals()  # before the heavy imports: a SIGTERM while starting is a stop too
    from hairpin_watch.service import serve

    return serve(args.cell_dir, once=args.once, stop=stop)


def stop_on_signals() -> threading.Event:
    """An event SIGTERM and SIGINT set from now on. Installed first thing: the imports and the
    start of a daemon take a second or more, and a SIGTERM then (systemd stopping a service it
    has just started, a test that is quick) had ended the process by the signal's default action
    (exit -15) instead of the documented stop. :meth:`Daemon.run` sets the same event."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return stop

"""``hairpin-watch watch CELL_DIR``: the daemon in the foreground."""

from __future__ import annotations

import argparse
from pathlib import Path

from hairpin_watch.commands.signals import stop_on_signals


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

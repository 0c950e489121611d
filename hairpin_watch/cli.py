"""The ``hairpin-watch`` command line: a thin argparse layer over the libraries.

Each subcommand lives in its own module under :mod:`hairpin_watch.commands` and exposes
``add_parser(subparsers)`` (which registers the parser and sets ``func``) and nothing else that
the CLI needs. Heavy imports (open3d, onnxruntime, torch) happen inside the command functions, so
``hairpin-watch --help`` stays fast.

A user's mistake raises :class:`hairpin_watch.errors.UserError` (or one of the library errors
listed in ``USER_ERRORS``); it is printed as one line on stderr and the exit status is 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from hairpin_watch import __version__, allocator
from hairpin_watch.errors import user_error_types

#: Subcommand modules in the order ``--help`` lists them.
COMMANDS = (
    "init",
    "design",
    "watch",
    "status",
    "report",
    "journal",
    "analyze",
    "plan",
    "train",
    "fmu",
    "bend",
    "cell",
    "demo",
    "opcua",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hairpin-watch",
        description="Closed-loop springback control for hairpin bending cells: "
        "scans in, bending programs out.",
    )
    parser.add_argument("--version", action="version", version=f"hairpin-watch {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"hairpin_watch.commands.{name}")
        except ModuleNotFoundError as exc:  # a command not written yet must not break the others
            if exc.name == f"hairpin_watch.commands.{name}":
                continue
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    allocator.hold_heap()  # before the first large array: see hairpin_watch.allocator
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except user_error_types() as exc:
        as_json = getattr(args, "json", False)
        if isinstance(exc, OSError) and exc.strerror and exc.filename:
            message = f"{exc.strerror.lower()}: {exc.filename}"
        else:
            message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if as_json:
            import json

            print(json.dumps({"error": message}))
        print(f"hairpin-watch {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hairpin-watch {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hairpin-watch analyze x | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

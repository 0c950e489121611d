"""``hairpin-watch cell CELL_DIR``: run the virtual bending cell (FMU + scanner) on a cell folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from hairpin_watch.commands.signals import stop_on_signals

HELP = "run the virtual bending cell (FMU machine + scanner simulation) on a cell folder"
DESCRIPTION = """\
The virtual cell behaves like the real one: it waits for params/next.json, bends the run's parts
with the HairpinBender FMU, scans each part with the scanner simulation (--scanner; by default
the realistic profile: bent sections, stripped ends, three views from above, seams, spikes, noise,
holes; "ideal" is the nominal section seen from all around with noise and holes), says which in
its first line, and writes the scans into inbox/ in chunks as <part>_run-<N>_<k>.stl; then it
waits for the next program. What the machine, the wire and the scanner do is the world
(--world: a name from samples/worlds or a world file; default "realistic": machine errors that
depend on the angle and the moment, bend-order loss, die wear and warm-up, true batches off
nominal, scatter, misloads, bad scans; "today" is the cell before issue 10, "ideal-machine" the
metamodel's own world). What it really made goes to virtual-cell.jsonl in the cell folder. A
batch change RUN:SPEC (e.g. 2:youngs_modulus_gpa=96,swift_k_mpa=470,width_mm=4.53) switches the
wire's true properties from that run on, over the world's, without telling the daemon.

A cell of several part types bends them interleaved (--sequence, default each in turn), each part
with its type's newest program (params/<part>/next.json). With --opcua URL the cell is the machine
too: it serves the OPC UA job object (certificate and trusted daemon certificates in
--machine-pki, default CELL/machine; the login it accepts in --users, default
MACHINE_PKI/users.toml; jobs kept in MACHINE_PKI/jobs.sqlite) and takes its programs from the jobs
stored there instead of next.json."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "cell",
        help=HELP,
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "cell_dir", metavar="CELL_DIR", help="the cell folder (made by `hairpin-watch init`)"
    )
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="make N runs, then exit (default: until SIGTERM)",
    )
    p.add_argument(
        "--batch-change",
        action="extend",
        nargs="+",
        default=[],
        metavar="RUN:SPEC",
        help="from run RUN on the true wire has SPEC (key=value,...); repeatable",
    )
    p.add_argument(
        "--world",
        default="realistic",
        metavar="NAME|FILE",
        help="the world the cell plays: a name in samples/worlds or a world file (default "
        "realistic)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of part scatter, misloads, bad scans and scanner (default 0; part type i of "
        "a cell of several: seed + i)",
    )
    p.add_argument(
        "--parts-per-run",
        type=int,
        default=None,
        metavar="N",
        help="parts per run (default: the cell config's)",
    )
    p.add_argument(
        "--scatter",
        type=float,
        default=None,
        help="part-to-part scatter: relative sd of E and K (default: the world's, 0 = none)",
    )
    p.add_argument(
        "--scanner",
        choices=("realistic", "ideal"),
        default=None,
        help="scanner profile: realistic (bent sections, three views from above, seams, spikes; "
        "the default) or ideal (nominal sections seen from all around, noise, holes)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="give up when no new program comes within S seconds (default: wait)",
    )
    p.add_argument(
        "--linger",
        type=float,
        default=0.0,
        metavar="S",
        help="with --runs: after the last run, bend a replacement for each scan the daemon "
        "rejects until it closes the run, at most S seconds (default 0: exit at once)",
    )
    _add_line_options(p)
    p.set_defaults(func=run)


def _add_line_options(p: argparse.ArgumentParser) -> None:
    """Several part types and the OPC UA machine."""
    p.add_argument(
        "--sequence",
        default=None,
        metavar="PARTS",
        help="the repeating order of part types, comma-separated part names (default: each in "
        "turn)",
    )
    p.add_argument(
        "--opcua",
        default=None,
        metavar="URL",
        help="serve the machine's OPC UA job object at URL (opc.tcp://HOST:PORT) and take the "
        "programs from it",
    )
    p.add_argument("--machine-pki", type=Path, default=None, metavar="DIR")
    p.add_argument("--users", type=Path, default=None, metavar="FILE")


def run(args) -> int:
    stop = stop_on_signals()  # before the imports: a SIGTERM while starting is a stop (exit 0)
    import contextlib
    import sys

    from hairpin_watch.cellfolder import virtual_cell_setup
    from hairpin_watch.errors import UserError
    from plant_fmu.cell import VirtualCell, parse_batch_change
    from plant_fmu.scanning import DEFAULT_PROFILE, profile
    from plant_fmu.sequence import PartSequence

    scanner = args.scanner or DEFAULT_PROFILE
    from plant_fmu.world import load_world

    if args.runs is not None and args.runs < 1:
        raise UserError("--runs must be at least 1")
    cell_dir = Path(args.cell_dir)
    setup = virtual_cell_setup(cell_dir)
    changes = [parse_batch_change(text) for text in args.batch_change]
    world = load_world(args.world)
    names = [p["part_name"] for p in setup["parts"]]
    order = _order(args.sequence, names)

    def log(line: str) -> None:
        print(f"cell: {line}", flush=True)

    with contextlib.ExitStack() as stack:
        server = stack.enter_context(_machine(args, cell_dir)) if args.opcua else None
        cells = []
        for i, part in enumerate(setup["parts"]):  # part type i: seed + i (its own events)
            wire = {**part["wire"], **setup["material"]}
            source = None if server is None else _source(server, part["part_name"])
            cells.append(
                VirtualCell(
                    cell_dir,
                    part["elements"],
                    wire,
                    parts_per_run=args.parts_per_run or setup["parts_per_run"],
                    part_name=part["part_name"],
                    seed=args.seed + i,
                    world=world,
                    batch_changes=changes,
                    part_scatter=args.scatter,
                    scanner_profile=scanner,
                    log=log,
                    should_stop=stop.is_set,
                    program_path=part["program_path"],
                    program_source=source,
                )
            )
            where = "the OPC UA jobs" if server else part["program_path"]
            log(
                f"scanner {scanner} ({profile(scanner).describe()}); "
                f"{part['part_name']}: {cells[-1].parts_per_run} parts per run, nominal wire "
                f"{wire['width_mm']:g} x {wire['height_mm']:g} mm, world {world.name}, waiting "
                f"for {where}"
            )
        if server is not None:  # (after the first line, which says the scanner)
            log(f"machine serving {server.url}")
        if len(cells) == 1:
            with cells[0] as cell:
                done = [cell.run(args.runs, timeout_s=args.timeout, linger_s=args.linger)]
        else:
            with PartSequence(cells, order, log=log, should_stop=stop.is_set) as seq:
                done = seq.run(args.runs, timeout_s=args.timeout, linger_s=args.linger)
    made = ", ".join(f"{n} {d}" for n, d in zip(names, done)) if len(names) > 1 else str(done[0])
    log(f"made {made} run(s)" + (" (stopped)" if stop.is_set() else ""))
    sys.stdout.flush()
    return 0


def _order(text: str | None, names: list[str]) -> list[int]:
    """--sequence as indices into the part types (UserError for an unknown name)."""
    from hairpin_watch.errors import UserError

    if not text:
        return list(range(len(names)))
    order = []
    for name in (n.strip() for n in text.split(",")):
        if name not in names:
            raise UserError(f"--sequence: no part type {name!r} (the cell has {', '.join(names)})")
        order.append(names.index(name))
    return order


def _machine(args, cell_dir: Path):
    """The machine's OPC UA server of --opcua (its PKI folder, login, job store)."""
    from plant_fmu.opcua_server import MachineServer

    pki = args.machine_pki or cell_dir / "machine"
    users = args.users or pki / "users.toml"
    return MachineServer(args.opcua, pki, users, store_path=pki / "jobs.sqlite")


def _source(server, part: str):
    return lambda: server.latest_program(part)

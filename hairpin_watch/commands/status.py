"""``hairpin-watch status CELL_DIR``: last run, its deviations, the queue, recent rejects."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "status",
        help="show a cell's last run, deviations, queue and recent rejects",
        description="Read the cell's journal (read-only) and inbox: the newest program, the "
        "deviations it was made from, the scans waiting in inbox/, recent rejects.",
    )
    p.add_argument("cell_dir", metavar="CELL_DIR", type=Path)
    p.add_argument("--rejects", type=int, default=5, metavar="N", help="recent rejects to show")
    p.add_argument("--json", action="store_true", help="print the status as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hairpin_watch.cellfolder import cell_status
    from hairpin_watch.journal import describe_counts

    status = cell_status(args.cell_dir, args.rejects)
    if args.json:
        print(json.dumps(status, indent=2))
        return 0
    designs = status["designs"] or [status]
    print(
        f"cell {status['cell']}: part {', '.join(str(d['part']) for d in designs)}, scans "
        f"{describe_counts(status['counts'])}"
    )
    for design in designs:
        if len(designs) > 1:
            print(f"== {design['part']}")
        _print_part(design, status["parts_per_run"])
    model = status.get("machine_model")
    if model:
        print(
            f"machine model: {model['file']} fitted from {model['fitted_from_runs']} run(s) on "
            f"{', '.join(model['dies']) or 'no die yet'}"
        )
    _print_opcua(status["opcua"])
    print(
        f"queue: {len(status['queue'])} file(s) in inbox"
        + (
            f" ({', '.join(status['queue'][:5])}{', ...' if len(status['queue']) > 5 else ''})"
            if status["queue"]
            else ""
        )
    )
    for h in status["held"]:
        print(
            f"  held in inbox/: {h['name']} (scan {h['scan_id']}, since {h['since']}): {h['reason']}"
        )
    if status["recent_rejects"]:
        print("recent rejects:")
        for r in status["recent_rejects"]:
            print(f"  {r['received_at']}  {r['name']}: {r['error']}")
    return 0


def _print_part(status: dict, parts_per_run: int) -> None:
    """One part type's newest program, batch, alarms and verdicts."""
    if status["latest_run"] is None:
        print("no program yet (start `hairpin-watch watch` to issue run 0)")
    else:
        print(
            f"latest program: run {status['latest_run']} ({status['created']}); "
            f"{status['parts_measured']} of {parts_per_run} part(s) measured for it"
        )
        controller = status.get("controller") or {}
        if controller:
            print(
                f"controller: {controller['law']}"
                + (" with batch identification" if controller.get("identify_batch") else "")
            )
        print("  bend   reference  measured  deviation  stderr   target   bend_deg")
        for b in status["bends"]:
            fmt = lambda v: "      -" if v is None else f"{v:7.3f}"  # noqa: E731
            print(
                f"  BOP {b['bend'] + 1}  {fmt(b['reference_deg'])}    {fmt(b['measured_deg'])}  "
                f"{fmt(b['deviation_deg'])}  {fmt(b.get('stderr_deg'))}  {fmt(b['target_deg'])}"
                f"  {fmt(b['bend_deg'])}"
            )
        batch = status.get("batch")
        if batch:
            print(
                f"batch (estimated from run {batch['run']}): E {batch['youngs_modulus_gpa']:.1f} "
                f"GPa, K {batch['swift_k_mpa']:.0f} MPa, machine offset "
                f"{batch['machine_offset_deg']:+.3f} deg"
                + ("" if batch.get("used") else " (shown only; the targets use the nominal wire)")
            )
        used = status.get("program_machine_model")
        if used:
            print(
                "machine model planned this program: "
                + ", ".join(
                    f"BOP {k + 1} {z:+.3f} +- {sd:.3f} deg"
                    for k, z, sd in zip(used["bends"], used["offset_deg"], used["sd_deg"])
                )
            )
        for a in status["alarms"]:
            print(f"  alarm: {a}")
    print_spc(status["spc"])
    v = status["verdicts"]
    if v["run"] is not None:
        print(
            f"verdicts of run {v['run']}: {v['in_tolerance']} of {v['parts']} part(s) in tolerance"
        )
        for part in v["out"]:
            print(f"  {part['name']}: out of tolerance: {'; '.join(part['failures'])}")


def _print_opcua(opcua: dict | None) -> None:
    """The OPC UA hand-off's record (nothing without [opcua])."""
    if opcua is None:
        return
    counts = opcua["counts"]
    if counts is None:
        print(f"OPC UA hand-off to {opcua['endpoint']}: nothing handed off yet")
        return
    last = opcua["last_acknowledged"]
    print(
        f"OPC UA hand-off to {opcua['endpoint']}: {counts['acknowledged']} acknowledged, "
        f"{counts['queued']} queued, {counts['refused']} refused"
        + ("" if last is None else f"; last {last['job_order_id']} at {last['acknowledged_at']}")
    )
    waiting = opcua["waiting"]
    if waiting is not None:
        print(
            f"  waiting: {waiting['job_order_id']} queued {waiting['queued_at']}, "
            f"{waiting['attempts']} attempt(s)"
            + (f", last: {waiting['error']}" if waiting["error"] else "")
        )


def print_spc(chart: dict | None) -> None:
    """The SPC lines of ``status``: per bend the latest run's X-bar against its limits, Cp, Cpk
    (nothing for a part type without a chart)."""
    rows = [] if chart is None else [b for b in chart["bends"] if b.get("run") is not None]
    if not rows:
        return
    fmt = lambda v, f="{:+.3f}": "   -" if v is None else f.format(v)  # noqa: E731
    assert chart is not None
    print(f"SPC (X-bar/s per run; {chart['rule']}):")
    for b in rows:
        limits = (
            "limits need more runs"
            if b["ucl_deg"] is None
            else f"limits {fmt(b['lcl_deg'])} .. {fmt(b['ucl_deg'])}"
        )
        print(
            f"  BOP {b['bop']}  run {b['run']}: X-bar {fmt(b['xbar_deg'])}, s "
            f"{fmt(b['s_deg'], '{:.4f}')} deg, {limits}; Cp {fmt(b['cp'], '{:.2f}')}, Cpk "
            f"{fmt(b['cpk'], '{:.2f}')} (tolerance +-{b['tolerance_deg']:g})"
            + ("  OUT OF CONTROL" if b["out_of_control"] else "")
        )

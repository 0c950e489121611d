"""The controllers in the realistic world, scored on what the plant really bent.

    nice -n 10 .venv/bin/python benchmarks/loop.py [--runs 12] [--parts 6] [--jobs 2]
        [--world realistic] [--laws eq1,ewma,dewma] [--identify off,on] [--cases ...]
        [--plot samples/controllers.png] [--control level_gain=0.3,drift_gain=0.05]
        [--scanner ideal|realistic] [--seed 0] [--moves 6] [--json FILE]

For each case (the paper's part on its three wires, and the 3-D part samples/designs/
spatial_4bend.json) and each controller (eq. 1 at gain 1, the paper's; EWMA; double EWMA; the
Kalman filter of wear and warm-up; each without and with batch identification) the real loop
runs in one process: the virtual cell (FMU, the world's machine, batches, drift, misloads, bad
scans) bends and scans every part into an STL in inbox/ under the scanner profile ``--scanner``
(plant_fmu.scanning), the daemon (hairpin_watch.daemon.Daemon, with the geometry model and the
metamodel) takes each scan and writes the next program, for ``--runs`` runs of ``--parts``
parts; the world changes the batch at run 6. A scan the daemon rejects (the geometry model could
not read it) is replaced by another part, as an operator would, and counted. Scored on the truth
(virtual-cell.jsonl), never on the scans:

- run 1: max |true mean deviation| over the bends in the first controlled run
- rms: steady-state RMS of the true mean deviation (runs 3 on, except the batch-change run and
  the one after it), misloaded parts aside (a misload is the machine's fault, not the law's)
- after: max |true mean deviation| in the run after the batch change; recover: runs after the
  change until every bend is back within 0.07 deg
- in tol.: share of the parts (misloads aside) within +-0.1 deg on every bend, runs 1 on, except
  the batch-change run
- misload / bad scan: the largest change of any bend's next die angle that a misloaded part / a
  bad scan caused, two ways: the program made from the run with the part against the one made
  without it (what the part did: its bend left out, what its other bends measured), and against
  the one made with the same part bent and scanned right instead (same scatter, wear, scan noise
  and pose: what the event cost; issue 10's bounds are on this one); the run's closing
  recomputed with the daemon's code
- oscillation: the die angle's change between runs alternating in sign with growing size on a
  bend (three changes in a row)

Prints a line per case and controller, then one per controller over the cases and the bounds of
issue 10; writes the plot (true mean deviation per run, per case and controller). Each rejected
scan is named with the daemon's reason. ``--moves N``: the N worst misloads and bad scans,
decomposed (:func:`decompose`: the run mean's term and the gain's, the part as read and made
right, the move split into what filling its left-out bends in cost and what its other bends,
read again in the scan made right, cost).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

BOUNDS = {"run1": 0.07, "rms": 0.02, "after": 0.07, "share": 0.95, "misload": 0.02, "bad": 0.01}
RECOVERED_DEG = 0.07
TOLERANCE_DEG = 0.1
SPATIAL = REPO / "samples" / "designs" / "spatial_4bend.json"


@dataclass
class Result:
    case: str
    law: str
    identify: bool
    reference_deg: list[float]
    truth: list[list[float]]  # per run: mean true deviation per bend (misloads aside)
    parts: list[list[list[float]]]  # per run, per part: true deviation per bend
    misloaded: list[list[bool]]
    change_runs: list[int]
    bend_deg: list[list[float]]  # per program: die angles
    moves: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    rejected: int = 0  # scans the daemon rejected (each replaced by another part)
    events: list[dict] = field(default_factory=list)  # misloads, bad scans: :func:`decompose`
    rejects: list[str] = field(default_factory=list)  # each rejected scan: "file: reason"


def cases() -> dict[str, tuple[Path, dict | None]]:
    from hairpin_watch.demo import PAPER_DESIGN, PAPER_WIRES

    out: dict[str, tuple[Path, dict | None]] = {w: (PAPER_DESIGN, spec) for w, spec in PAPER_WIRES}
    out["spatial"] = (SPATIAL, None)
    return out


def moves(
    daemon, cell, program: dict, record: dict, scratch: Path
) -> tuple[float, float, dict | None]:
    """How far one event part moved the next program's die angles: (against the run without
    the part, against the run with the same part made right, the decomposition of the second:
    :func:`decompose`, None when the daemon could not read the right scan). The daemon's own
    closing, made again from its journal; the right part bent, scanned and measured like any
    other (the second nan when the daemon could not read that scan: the realistic scanner may
    miss a bend)."""
    from hairpin_watch.matching import MatchError
    from hairpin_watch.rejects import BadScan

    run, name = int(program["run"]), record["file"]
    processor = daemon.processor
    closed = processor.reclose(run)
    actual = closed.step.bend_deg
    without = processor.reclose(run, [name]).step.bend_deg
    data, _ = cell.make_part(program, int(record["part"]), clean=True)
    path = scratch / f"clean-{name}"
    path.write_bytes(data)
    try:
        deviation = processor.deviation_of(path)
    except (MatchError, BadScan):
        return float(np.max(np.abs(actual - without))), float("nan"), None
    finally:
        path.unlink()
    right = processor.reclose(run, replaced={name: deviation})
    event = decompose(processor, run, name, closed, right, deviation)
    return (
        float(np.max(np.abs(actual - without))),
        float(np.max(np.abs(actual - right.step.bend_deg))),
        event,
    )


def decompose(processor, run: int, name: str, closed, right, deviation_deg) -> dict:
    """What one event part cost against the same part made right, on the bend that moved most
    (``benchmarks/loop_fast.event_cost``: the run mean's term and the gain's), with the part's
    deviations (n,) deg as read and as read made right, which of its bends were left out, the
    run means (n,) with it and made right; and the move split in two by a closing between
    them, the part as read with only its left-out bends as read made right: ``fill`` (the
    closing with the part against that one: what filling its left-out bends in cost, the
    control's part) and ``reread`` (that one against the part made right: its other bends read
    differently in the scan made right, the scanner's and the geometry model's part; 0 with
    the ideal scanner)."""
    from loop_fast import event_cost

    from hairpin_watch.journal import row_json
    from hairpin_watch.r2r import LastProgram

    row = processor.journal.run_row(run, processor.part)
    last = LastProgram.from_json(row_json(row, "state"), processor.reference_deg)
    rows = processor.journal.accepted_parts(run, processor.part)
    index = [r["name"] for r in rows].index(name)
    read = json.loads(rows[index]["features"])["deviation_deg"]
    cost = event_cost(closed, right, last.state, processor.config.settings)
    out = closed.stats.bends_out[index]
    between = processor.reclose(run, replaced={name: np.where(out, deviation_deg, read)})
    return {
        **cost,
        "fill": float(np.max(np.abs(closed.step.bend_deg - between.step.bend_deg))),
        "reread": float(np.max(np.abs(between.step.bend_deg - right.step.bend_deg))),
        "run": run,
        "read_deg": [float(v) for v in read],
        "right_deg": [float(v) for v in deviation_deg],
        "bends_out": [bool(v) for v in closed.stats.bends_out[index]],
        "mean_deg": closed.stats.mean_deg.tolist(),
        "mean_right_deg": right.stats.mean_deg.tolist(),
    }


def run_case(case: str, law: str, identify: bool, args: argparse.Namespace) -> Result:
    """One case and controller through the real loop (see the module)."""
    from hairpin_watch.cellfolder import create_cell
    from hairpin_watch.daemon import Daemon
    from hairpin_watch.demo import make_design
    from hairpin_watch.design import load_design
    from hairpin_watch.program import NEXT_NAME
    from plant_fmu.cell import VirtualCell
    from plant_fmu.truth import read_truth
    from plant_fmu.world import load_world

    t0 = time.perf_counter()
    design_path, wire = cases()[case]
    world = load_world(args.world)
    with tempfile.TemporaryDirectory(prefix="hw-loop-") as tmp:
        root = Path(tmp)
        design_file = make_design(design_path, wire, root / "design.json")
        cell_dir = root / "cell"
        control = {"law": law, "identify_batch": identify, **args.control}
        create_cell(
            cell_dir,
            design_file,
            parts_per_run=args.parts,
            overrides={"control": control, "recording": {"enabled": False}},
        )
        design = load_design(cell_dir / "design.json")
        nominal = {**design.wire, **design.material}
        seed = args.seed + sorted(cases()).index(case)
        bend_deg = []
        moved = {"misload": 0.0, "bad": 0.0, "misload_cost": 0.0, "bad_cost": 0.0}
        rejected = 0
        events: list[dict] = []
        rejects: list[str] = []
        with (
            Daemon(cell_dir) as daemon,
            VirtualCell(
                cell_dir,
                design.elements,
                nominal,
                parts_per_run=args.parts,
                part_name="p",
                seed=seed,
                world=world,
                scanner_profile=args.scanner,
                chunks=1,
                chunk_delay_s=0.0,
                log=lambda line: None,
            ) as cell,
        ):
            for run in range(args.runs):
                program = json.loads((cell_dir / "params" / NEXT_NAME).read_text())
                assert program["run"] == run, (program["run"], run)
                bend_deg.append([op["bend_deg"] for op in program["operations"]])
                records, replaced = bend_run(daemon, cell, program, args.parts, rejects)
                rejected += replaced
                for kind, key in (("misload", "misload_deg"), ("bad", "scan_error_deg")):
                    for record in records:
                        if any(record[key]):
                            left_out, cost, event = moves(daemon, cell, program, record, root)
                            moved[kind] = max(moved[kind], left_out)
                            moved[f"{kind}_cost"] = np.nanmax([moved[f"{kind}_cost"], cost])
                            if event is not None:
                                what = {"misload": "misload", "bad": "bad scan"}[kind]
                                events.append({"case": case, "seed": seed, "kind": what, **event})
        truth = truth_per_run(read_truth(cell_dir))
    return Result(
        case=case,
        law=law,
        identify=identify,
        reference_deg=[b.angle_deg for b in design.bends],
        **truth,
        bend_deg=bend_deg,
        moves=moved,
        seconds=time.perf_counter() - t0,
        rejected=rejected,
        events=events,
        rejects=rejects,
    )


MAX_REPLACED = 6  # per run: more rejected scans than that is a broken scanner, not a loop


def bend_run(daemon, cell, program: dict, parts: int, rejects: list[str]) -> tuple[list[dict], int]:
    """The run's parts bent, scanned and taken by the daemon; a rejected scan is replaced by
    another part (the next part number) until ``parts`` are accepted. Returns the records of
    the accepted parts and the number replaced; appends each rejected file and why to
    ``rejects``."""
    records, replaced, part = [], 0, 0
    while len(records) < parts:
        if replaced > MAX_REPLACED:
            raise RuntimeError(f"run {program['run']}: {replaced} scans rejected")
        record = cell.deliver_part(program, part)
        outcome = daemon.process_file(cell.cell_dir / "inbox" / record["file"])
        assert outcome is not None and outcome.status in ("accepted", "rejected"), outcome
        if outcome.status == "accepted":
            records.append(record)
        else:
            replaced += 1
            rejects.append(f"{record['file']}: {outcome.reason}")
        part += 1
    return records, replaced


def truth_per_run(records: list[dict]) -> dict:
    """From the virtual cell's truth records: per run the parts' true deviations, which were
    misloaded, the mean of the others, and the runs where the batch changed."""
    by_run: dict[int, list[dict]] = {}
    for record in records:
        by_run.setdefault(record["run"], []).append(record)
    runs = sorted(by_run)
    parts = [[r["deviation_deg"] for r in by_run[run]] for run in runs]
    misloaded = [[any(r["misload_deg"]) for r in by_run[run]] for run in runs]
    mean = [
        np.mean([p for p, m in zip(ps, ms) if not m] or ps, axis=0).tolist()
        for ps, ms in zip(parts, misloaded)
    ]
    batches = [by_run[run][0]["batch"] for run in runs]
    changes = [run for run, a, b in zip(runs[1:], batches, batches[1:]) if a != b]
    return {"truth": mean, "parts": parts, "misloaded": misloaded, "change_runs": changes}


def oscillates(bend_deg: np.ndarray) -> bool:
    """True when on some bend the die angle's change between runs alternates in sign with growing
    size three times in a row."""
    du = np.diff(np.asarray(bend_deg, float), axis=0)
    for k in range(du.shape[1]):
        d = du[1:, k]  # from run 1 on: run 0 -> 1 is the first correction
        for i in range(len(d) - 2):
            a, b, c = d[i : i + 3]
            if a * b < 0 and b * c < 0 and abs(a) < abs(b) < abs(c):
                return True
    return False


def score(res: Result) -> dict[str, float]:
    """The figures of one case and controller (see the module)."""
    truth = np.array(res.truth)
    change = res.change_runs[0] if res.change_runs else None
    skip = {change, change + 1} if change is not None else set()
    steady = [r for r in range(3, len(truth)) if r not in skip]
    in_tol = [
        bool(np.all(np.abs(dev) <= TOLERANCE_DEG))
        for run in range(1, len(truth))
        if run != change
        for dev, misloaded in zip(res.parts[run], res.misloaded[run])
        if not misloaded
    ]
    out = {
        "run1": float(np.max(np.abs(truth[1]))),
        "rms": float(np.sqrt(np.mean(truth[steady] ** 2))),
        "share": float(np.mean(in_tol)),
        "misload": res.moves["misload"],
        "bad": res.moves["bad"],
        "misload_cost": res.moves["misload_cost"],
        "bad_cost": res.moves["bad_cost"],
        "after": float("nan"),
        "recover": float("nan"),
        "oscillation": float(oscillates(np.array(res.bend_deg))),
    }
    if change is not None and change + 1 < len(truth):
        out["after"] = float(np.max(np.abs(truth[change + 1])))
        late = [r for r in range(change + 1, len(truth)) if np.max(np.abs(truth[r])) <= 0.07]
        out["recover"] = float(late[0] - change) if late else float("inf")
    return out


def label(law: str, identify: bool) -> str:
    name = {"eq1": "eq. (1) gain 1", "ewma": "EWMA", "dewma": "double EWMA", "kalman": "Kalman"}[
        law
    ]
    return name + (" + identification" if identify else "")


def line(head: str, s: dict[str, float]) -> str:
    return (
        f"{head:<40} run 1 {s['run1']:.3f}  rms {s['rms']:.3f}  after {s['after']:.3f}  "
        f"recover {s['recover']:.0f}  in tol. {s['share']:6.1%}  misload {s['misload']:.3f}/"
        f"{s['misload_cost']:.3f}  bad scan {s['bad']:.3f}/{s['bad_cost']:.3f}  "
        f"{'OSCILLATES' if s['oscillation'] else 'no oscillation'}"
    )


def summary(scores: list[dict[str, float]]) -> dict[str, float]:
    """Over the cases: the worst of each figure (the mean for rms, with its worst in rms_max)."""
    worst = {k: max(s[k] for s in scores) for k in scores[0]}
    worst["share"] = min(s["share"] for s in scores)
    worst["rms"] = float(np.sqrt(np.mean([s["rms"] ** 2 for s in scores])))
    worst["rms_max"] = max(s["rms"] for s in scores)
    return worst


def bounds_lines(worst: dict[str, float]) -> list[str]:
    checks = [
        ("run 1 within 0.07 deg on every bend", worst["run1"] <= BOUNDS["run1"]),
        ("steady-state rms within 0.02 deg (over the cases)", worst["rms"] <= BOUNDS["rms"]),
        ("  ... in every case", worst["rms_max"] <= BOUNDS["rms"]),
        ("back within 0.07 deg one run after the batch change", worst["after"] <= BOUNDS["after"]),
        (
            "a misload moves no die angle by more than 0.02 deg (against the part made right)",
            worst["misload_cost"] <= BOUNDS["misload"],
        ),
        (
            "a bad scan moves no die angle by more than 0.01 deg (against the part scanned right)",
            worst["bad_cost"] <= BOUNDS["bad"],
        ),
        ("95 % of the parts within +-0.1 deg", worst["share"] >= BOUNDS["share"]),
        ("no oscillation", worst["oscillation"] == 0),
    ]
    return [f"  {'holds' if ok else 'FAILS'}: {text}" for text, ok in checks]


def plot(results: list[Result], path: Path) -> Path:
    """PNG: per case, max over the bends of |true mean deviation| per run, one line per
    controller; the batch change dashed, 0.07 and 0.02 deg dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r.case for r in results))
    fig, axes = plt.subplots(1, len(names), figsize=(4.4 * len(names), 4.2), sharey=True)
    axes = np.atleast_1d(axes)
    styles = {"eq1": "-", "ewma": "--", "dewma": "-", "kalman": "-"}
    colours = {"eq1": "tab:gray", "ewma": "tab:blue", "dewma": "tab:orange", "kalman": "tab:green"}
    for ax, case in zip(axes, names):
        for res in (r for r in results if r.case == case):
            worst = np.max(np.abs(np.array(res.truth)), axis=1)
            ax.semilogy(
                range(len(worst)),
                worst,
                styles[res.law],
                color=colours[res.law],
                marker="o" if res.identify else "",
                ms=4,
                label=label(res.law, res.identify),
            )
            for run in res.change_runs:
                ax.axvline(run - 0.5, color="tab:red", ls="--", lw=1)
        for bound in (0.07, 0.02):
            ax.axhline(bound, color="k", ls=":", lw=1)
        ax.set_title(case)
        ax.set_xlabel("run")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("max over bends of |true mean deviation| (deg)")
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.suptitle("controllers in the realistic world, scored on what the plant bent")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--parts", type=int, default=6)
    parser.add_argument("--world", default="realistic")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--laws", default="eq1,ewma,dewma,kalman")
    from plant_fmu.scanning import DEFAULT_PROFILE, PROFILES

    parser.add_argument("--scanner", default=DEFAULT_PROFILE, choices=sorted(PROFILES))
    parser.add_argument("--identify", default="off,on")
    parser.add_argument("--cases", default=",".join(cases()))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--plot", default=str(REPO / "samples" / "controllers.png"))
    parser.add_argument("--json", default=None, help="also write the raw results here")
    parser.add_argument(
        "--moves", type=int, default=0, help="the N worst misloads and bad scans, decomposed"
    )
    parser.add_argument(
        "--control",
        default="",
        help="numeric [control] settings beside the defaults, e.g. level_gain=0.3,drift_gain=0.05",
    )
    args = parser.parse_args()
    from stamp import environment  # benchmarks/ is on sys.path as the script's folder

    print(environment(REPO), flush=True)
    args.control = {
        key: float(value)
        for key, value in (item.split("=", 1) for item in args.control.split(",") if item)
    }
    combos = [
        (case, law, ident == "on")
        for law in args.laws.split(",")
        for ident in args.identify.split(",")
        for case in args.cases.split(",")
    ]
    print(
        f"world {args.world}, scanner {args.scanner}, seed {args.seed}, {args.runs} runs of "
        f"{args.parts} parts, {len(combos)} loops "
        f"(cases {args.cases}), control {args.control or 'defaults'}; scored on the plant's "
        "truth; misload and bad scan: the largest die angle move, part left out / part made right"
    )
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_case, case, law, ident, args) for case, law, ident in combos]
        results = [f.result() for f in futures]
    scored: dict[tuple[str, bool], list[dict[str, float]]] = {}
    for res in results:
        s = score(res)
        scored.setdefault((res.law, res.identify), []).append(s)
        rejected = f", {res.rejected} scans rejected" if res.rejected else ""
        print(
            line(f"{res.case:<10} {label(res.law, res.identify)}", s)
            + f"  [{res.seconds:.0f} s{rejected}]"
        )
        for reject in res.rejects:
            print(f"    rejected {reject}")
    print()
    print("over the cases (worst of each; rms: root mean square over the cases):")
    for (law, ident), scores in scored.items():
        worst = summary(scores)
        print(line(label(law, ident), worst) + f"  (rms worst case {worst['rms_max']:.3f})")
        for text in bounds_lines(worst):
            print(text)
    if args.moves:
        from loop_fast import print_events

        print("misloads and bad scans against the part made right (worst, decomposed):")
        print_events([e for r in results for e in r.events], args.moves)
    if args.json:
        Path(args.json).write_text(json.dumps([r.__dict__ for r in results]))
    print(f"plot: {plot(results, Path(args.plot))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

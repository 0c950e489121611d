"""A fast stand-in of benchmarks/loop.py for comparing control settings over many seeds.

    nice -n 10 .venv/bin/python benchmarks/loop_fast.py [--seeds 30] [--world realistic]
        law=kalman law=dewma law=kalman,warmup_sd_deg=0.05 ...

The same world (the FMU, its machine, batches, drift, misloads, bad scans), the same metamodel and
the daemon's own run closing (hairpin_watch.r2r.close_run) as the real loop, but no STL and no
geometry model: a part's measured deviation is what the FMU bent plus gaussian scan noise
(SCAN_SD_DEG, about the geometry model's error per part) plus the world's scan error. Each setting
runs the four cases (the paper's part on its three wires, the 3-D part) for the seeds 0, 10, 20, ...
(``--seeds`` of them; seed s of a case is the real loop's seed s). Prints per setting the steady-
state RMS over all loops (root mean square), per seed 0, 10 and 20 (over the cases), the share of
seeds whose RMS over the cases is above 0.02 deg, and the worst run 1 and run after the batch
change. Scored on the truth as benchmarks/loop.py (runs 3 on, without the change run and the one
after; misloaded parts aside). About 2 s per seed and setting on a quiet machine.

``--moves N``: also what each misload and bad scan cost against the same part made right (the
part bent again without its misload, scanned with the same noise but without the world's scan
error; the run's closing made again with it), the largest and the share above issue 10's
bounds (0.02 / 0.01 deg), and the N worst events decomposed: the next prediction's change
``dp = g_a e_a - g_r e_r = g_a (e_a - e_r) + (g_a - g_r) e_r`` into the change of the run mean
(the innovation e, times the gain) and the change of the gain g (the next prediction's change
per innovation: the filter's gains summed over level and drifts), with the standard errors
and whether the change detector fired, either way.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

SCAN_SD_DEG = 0.006
CHANGE_RUN = 6


def run_case(
    case: str,
    settings,
    seed: int,
    world: str,
    model_cache: dict,
    runs: int = 12,
    events: list | None = None,
    scan_sd_deg: float = SCAN_SD_DEG,
):
    """One case through the stand-in loop: per run the true mean deviation (n,) of the parts
    bent right (misloads aside). ``events``: a list to append each misload's and bad scan's
    cost to (:func:`event_cost`)."""
    import loop

    from hairpin_watch import control
    from hairpin_watch.demo import make_design
    from hairpin_watch.design import load_design
    from hairpin_watch.process_model import ProcessModel, load_metamodel
    from hairpin_watch.program import operations
    from hairpin_watch.r2r import LastProgram, Outliers, close_run
    from plant_fmu.cell import VirtualCell
    from plant_fmu.world import load_world

    design_path, wire = loop.cases()[case]
    if "meta" not in model_cache:
        model_cache["meta"] = load_metamodel()
    with tempfile.TemporaryDirectory(prefix="hw-fast-") as tmp:
        design = load_design(make_design(design_path, wire, Path(tmp) / "design.json"))
        model = ProcessModel(model_cache["meta"], design, design.wire, design.material)
        reference = np.array([b.angle_deg for b in design.bends])
        rng = np.random.default_rng(1000 + seed)
        step = control.first_step(reference, model.inverse)
        state = control.State.initial(len(reference))
        last = LastProgram(step.target_deg, step.bend_deg, step.residual_deg, state, step.inside)
        truth = []
        with VirtualCell(
            Path(tmp),
            design.elements,
            {**design.wire, **design.material},
            seed=seed + sorted(loop.cases()).index(case),
            world=load_world(world),
            log=lambda line: None,
        ) as cell:
            for run in range(runs):
                program = {"run": run, "operations": operations(design, last.bend_deg)}
                measured, right, made_right = [], [], {}
                for part in range(cell.parts_per_run):
                    plan, results = cell.bend(program, part)
                    bent = np.array([r["final_angle_deg"] for r in results]) - reference
                    if not any(plan.misload_deg):
                        right.append(bent)
                    noise = rng.normal(0.0, scan_sd_deg, len(reference))
                    measured.append(bent + np.array(plan.scan_error_deg) + noise)
                    kind = "misload" if any(plan.misload_deg) else "bad scan"
                    if events is not None and (any(plan.misload_deg) or any(plan.scan_error_deg)):
                        _, clean = cell.bend(program, part, clean=True)
                        made = np.array([r["final_angle_deg"] for r in clean]) - reference
                        made_right[part] = (kind, made + noise)
                truth.append(np.mean(right or measured, axis=0))

                def closing(deviation_deg, last=last, run=run):
                    return close_run(
                        np.array(deviation_deg),
                        reference,
                        last,
                        settings=settings,
                        outliers=Outliers(),
                        model=model,
                        identify_batch=False,
                        run=run,
                    )

                closed = closing(measured)
                for part, (kind, made) in made_right.items():
                    other = np.array(measured)
                    other[part] = made
                    cost = event_cost(closed, closing(other), last.state, settings)
                    events.append({"case": case, "seed": seed, "run": run, "kind": kind, **cost})  # type: ignore[union-attr]
                s = closed.step
                last = LastProgram(s.target_deg, s.bend_deg, s.residual_deg, closed.state, s.inside)
    return np.array(truth)


def event_cost(closed, right, state, settings) -> dict:
    """What one event part cost: the closing with it (``closed``) against the closing with the
    same part made right (``right``), both from the controller ``state``. On the bend whose die
    angle moved most: the move (deg), the next prediction's change dp and its two terms (the
    run mean's: g_a (e_a - e_r); the gain's: (g_a - g_r) e_r), the innovations e, the gains g,
    the standard errors and the change calls (with the part / made right)."""
    from hairpin_watch import control

    move = np.abs(closed.step.bend_deg - right.step.bend_deg)
    k = int(np.argmax(move))
    seen = np.isfinite(closed.update.offset_deg)
    se = np.where(seen, closed.stats.stderr_deg, np.nan)
    # the next prediction if this run had measured what was predicted (no innovation)
    still = control.update(
        state, np.where(seen, control.predicted_offset(state, settings.law), np.nan), se, settings
    )
    base = control.predicted_offset(still.state, settings.law)[k]
    out = {"bend": k, "move": float(move[k])}
    for name, c in (("a", closed), ("r", right)):
        e = float(c.update.innovation_deg[k])
        dp = float(control.predicted_offset(c.state, settings.law)[k]) - base
        out |= {f"e_{name}": e, f"g_{name}": dp / e if e else float("nan"), f"p_{name}": dp}
        out |= {
            f"se_{name}": float(c.stats.stderr_deg[k]),
            f"change_{name}": bool(c.update.changed[k]),
        }
    out["dp"] = out["p_a"] - out["p_r"]
    out["mean_term"] = out["g_a"] * (out["e_a"] - out["e_r"])
    out["gain_term"] = (out["g_a"] - out["g_r"]) * out["e_r"]
    return out


def print_events(events: list[dict], worst: int) -> None:
    """Per kind: how many, the largest move, the share beyond issue 10's bound, the worst."""
    for kind, bound in (("misload", 0.02), ("bad scan", 0.01)):
        chosen = sorted((e for e in events if e["kind"] == kind), key=lambda e: -e["move"])
        if not chosen:
            continue
        moved = np.array([e["move"] for e in chosen])
        print(
            f"  {kind}: {len(chosen)} events, against the part made right: largest move "
            f"{moved.max():.4f} deg, 90 % within {np.quantile(moved, 0.9):.4f}, above "
            f"{bound} deg {np.mean(moved > bound):.0%}"
            + (
                f"; largest fill {max(e['fill'] for e in chosen):.4f}, reread "
                f"{max(e['reread'] for e in chosen):.4f}"
                if "fill" in chosen[0]
                else ""
            )
        )
        for e in chosen[:worst]:
            print(
                f"    seed {e['seed']:3d} {e['case']:<10} run {e['run']:2d} BOP {e['bend'] + 1}: "
                f"move {e['move']:.4f}  dp {e['dp']:+.4f} = mean {e['mean_term']:+.4f} + gain "
                f"{e['gain_term']:+.4f}  (e {e['e_a']:+.4f}/{e['e_r']:+.4f}, g {e['g_a']:.2f}/"
                f"{e['g_r']:.2f}, se {e['se_a']:.4f}/{e['se_r']:.4f}, change "
                f"{e['change_a']}/{e['change_r']}; with the part / made right)"
            )
            if "read_deg" in e:  # the real loop's: the part as read, its run's means
                print(
                    "      part read "
                    + " ".join(
                        f"{'*' if o else ''}{v:+.4f}" for v, o in zip(e["read_deg"], e["bends_out"])
                    )
                    + "  made right "
                    + " ".join(f"{v:+.4f}" for v in e["right_deg"])
                    + "  run mean change "
                    + " ".join(f"{a - b:+.4f}" for a, b in zip(e["mean_deg"], e["mean_right_deg"]))
                    + f"  (* left out); of the move: fill {e['fill']:.4f}, reread {e['reread']:.4f}"
                )


def figures(truth: np.ndarray) -> tuple[float, float, float]:
    """(run 1, steady-state rms, the run after the change) of one loop's truth (runs, n)."""
    steady = [r for r in range(3, len(truth)) if r not in (CHANGE_RUN, CHANGE_RUN + 1)]
    return (
        float(np.abs(truth[1]).max()),
        float(np.sqrt(np.mean(truth[steady] ** 2))),
        float(np.abs(truth[CHANGE_RUN + 1]).max()),
    )


def main() -> int:
    import loop

    from hairpin_watch.control import Settings

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="+", help="law=kalman,warmup_sd_deg=0.05 ...")
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--world", default="realistic")
    parser.add_argument(
        "--moves", type=int, default=None, help="the misloads' and bad scans' costs, N worst"
    )
    parser.add_argument(
        "--scan-sd",
        type=float,
        default=SCAN_SD_DEG,
        help="sd of a scan's reading error per bend, deg (independent bend to bend)",
    )
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    cache: dict = {}
    for spec in args.settings:
        values = dict(item.split("=", 1) for item in spec.split(",") if item)
        law = values.pop("law", "kalman")
        settings = Settings(law=law, **{k: float(v) for k, v in values.items()})
        rms, run1, after, per_seed = [], [], [], []
        events: list | None = None if args.moves is None else []
        for seed in range(0, 10 * args.seeds, 10):
            scores = [
                figures(
                    run_case(
                        case,
                        settings,
                        seed,
                        args.world,
                        cache,
                        events=events,
                        scan_sd_deg=args.scan_sd,
                    )
                )
                for case in loop.cases()
            ]
            run1 += [s[0] for s in scores]
            rms += [s[1] for s in scores]
            after += [s[2] for s in scores]
            per_seed.append(float(np.sqrt(np.mean([s[1] ** 2 for s in scores]))))
        seeds = np.array(per_seed)
        print(
            f"{spec:<50} rms {np.sqrt(np.mean(np.square(rms))):.4f}  seed 0/10/20 "
            f"{'/'.join(f'{v:.4f}' for v in seeds[:3])}  seeds above 0.02 {np.mean(seeds > 0.02):.0%}"
            f"  run 1 worst {max(run1):.3f}  after worst {max(after):.3f}",
            flush=True,
        )
        if events is not None:
            print_events(events, args.moves)
    return 0


if __name__ == "__main__":
    sys.exit(main())

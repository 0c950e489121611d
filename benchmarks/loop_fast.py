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


def run_case(case: str, settings, seed: int, world: str, model_cache: dict, runs: int = 12):
    """One case through the stand-in loop: per run the true mean deviation (n,) of the parts
    bent right (misloads aside)."""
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
                measured, right = [], []
                for part in range(cell.parts_per_run):
                    plan, results = cell.bend(program, part)
                    bent = np.array([r["final_angle_deg"] for r in results]) - reference
                    if not any(plan.misload_deg):
                        right.append(bent)
                    noise = rng.normal(0.0, SCAN_SD_DEG, len(reference))
                    measured.append(bent + np.array(plan.scan_error_deg) + noise)
                truth.append(np.mean(right or measured, axis=0))
                closed = close_run(
                    np.array(measured),
                    reference,
                    last,
                    settings=settings,
                    outliers=Outliers(),
                    model=model,
                    identify_batch=False,
                    run=run,
                )
                s = closed.step
                last = LastProgram(s.target_deg, s.bend_deg, s.residual_deg, closed.state, s.inside)
    return np.array(truth)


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
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    cache: dict = {}
    for spec in args.settings:
        values = dict(item.split("=", 1) for item in spec.split(",") if item)
        law = values.pop("law", "kalman")
        settings = Settings(law=law, **{k: float(v) for k, v in values.items()})
        rms, run1, after, per_seed = [], [], [], []
        for seed in range(0, 10 * args.seeds, 10):
            scores = [
                figures(run_case(case, settings, seed, args.world, cache)) for case in loop.cases()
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
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""DoE executor (Dask distributed) figures: FMU rows vs a plain loop, 1 vs 2 workers, FE runs.

    nice -n 10 .venv/bin/python benchmarks/executor.py [--rows 20000] [--batch default,512,2000]
                                                        [--repeat 7] [--fe 6] [--fe-repeat 2]

FMU: the same Latin hypercube rows through Bender.springback_deg in a plain loop (the same
batches) and through models.executor.evaluate_rows into a fresh store each time, on a
LocalCluster of 1 and one of 2 workers, both started beforehand and warmed up (the figure is the
cost of tasks, transfer and the per-batch store, not the cluster's start, which is printed
apart). The loop and the two executors run in turns, --repeat times, best of each for wall time
and CPU time: the loop's own against everything the executor spent (this process, with the
scheduler, and that cluster's workers). FE: --fe coarse pure bends (CalculiX) on the 1- and
2-worker clusters in turns, best of --fe-repeat. The machine is shared with other jobs: the
load average is printed beside the figures.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def cpu_s(client=None) -> float:
    """CPU seconds of this process (client, schedulers, nannies) and of the workers of
    ``client`` (none: of all child processes)."""
    import psutil

    procs = [psutil.Process()]
    if client is None:
        procs += procs[0].children(recursive=True)
    else:
        procs += [psutil.Process(pid) for pid in client.run(os.getpid).values()]
    total = 0.0
    for proc in procs:
        try:
            total += sum(proc.cpu_times()[:2])
        except psutil.NoSuchProcess:
            pass
    return total


def best(times: list[tuple[float, float]]) -> tuple[float, float]:
    """(best wall, best CPU) of several runs."""
    return min(t[0] for t in times), min(t[1] for t in times)


def fmu_loop(sim, x, batch: int) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(0, len(x), batch):
        sim(x[i : i + batch])
    return time.perf_counter() - t0, time.process_time() - c0


DEFAULT = 0  # --batch "default": the executor's own task size (models.executor.task_rows)


def fmu_turns(make, sim, x, y_loop, batch: int, repeat: int, clients: dict):
    """{"loop": (wall, CPU), 1: ..., 2: ...} best of ``repeat``: the loop and the executor on
    each cluster (workers -> client) in turns, so that all see the same load."""
    from models.doe import INPUTS
    from models.executor import evaluate_rows, task_rows

    times: dict = {"loop": [], **{w: [] for w in clients}}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            loop_batch = batch or task_rows(len(x), make.row_cost_s)
            times["loop"].append(fmu_loop(sim, x, loop_batch))
            for workers, client in clients.items():
                run = dict(make=make, columns=INPUTS, client=client, progress=False)
                t0, c0 = time.perf_counter(), cpu_s(client)
                out = Path(tmp) / f"doe{k}-{workers}"
                size = None if batch == DEFAULT else batch
                y = evaluate_rows(x, out_dir=out, batch_size=size, **run)
                times[workers].append((time.perf_counter() - t0, cpu_s(client) - c0))
                assert (y == y_loop).all(), "the executor changed the FMU's results"
    return {key: best(t) for key, t in times.items()}


@contextlib.contextmanager
def clusters(make=None, x=None) -> Iterator[tuple[dict, dict]]:
    """({workers: client} for 1 and 2 workers, {workers: start s}); warmed up with make on x."""
    from models.doe import INPUTS
    from models.executor import connect, evaluate_rows

    with contextlib.ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        clients, start_s = {}, {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            clients[workers] = stack.enter_context(connect(workers=workers))
            start_s[workers] = time.perf_counter() - t0
            if make is not None:
                run = dict(make=make, columns=INPUTS, client=clients[workers], progress=False)
                evaluate_rows(x[: 4 * workers], out_dir=Path(tmp) / f"w{workers}", **run)
        yield clients, start_s


def fmu_figures(rows: int, batches: list[int], repeat: int) -> None:
    from models.doe import FmuFactory, latin_hypercube
    from models.executor import task_rows
    from plant_fmu.build import build_fmu

    x = latin_hypercube(rows, 7)
    make = FmuFactory(build_fmu())
    sim = make()
    y_loop = sim(x)
    with clusters(make, x) as (clients, start_s):
        starts = ", ".join(f"{w} worker(s) {s:.1f} s" for w, s in start_s.items())
        print(f"cluster start (once per DoE session, not in the figures): {starts}")
        for batch in batches:
            size = f"{batch}" if batch else f"{task_rows(rows, make.row_cost_s)} (the default)"
            print(f"FMU, {rows} rows in batches of {size}, best of {repeat} in turns; {load()}")
            fig = fmu_turns(make, sim, x, y_loop, batch, repeat, clients)
            loop_wall, loop_cpu = fig["loop"]
            print(
                f"  plain loop:            wall {loop_wall:.3f} s = "
                f"{loop_wall / rows * 1e6:.1f} us/row, CPU {loop_cpu:.3f} s"
            )
            for workers in clients:
                wall, cpu = fig[workers]
                print(
                    f"  executor, {workers} worker(s): wall {wall:.3f} s = "
                    f"{wall / rows * 1e6:.1f} us/row ({100 * (wall / loop_wall - 1):+.1f} % vs "
                    f"the loop), CPU {cpu:.3f} s ({100 * (cpu / loop_cpu - 1):+.1f} %, all its "
                    "processes)"
                )
            print(f"  FMU rows speed-up 2 vs 1 workers: {fig[1][0] / fig[2][0]:.2f}x; {load()}")


def fe_samples(n: int) -> list[dict]:
    return [
        {
            "id": f"fe{i}",
            "width_mm": 4.5,
            "height_mm": 2.36,
            "edge_radius_mm": 0.7,
            "die_radius_mm": 3.0 + i,
            "bend_deg": 60.0,
            "youngs_modulus_gpa": 88.0,
            "swift_k_mpa": 441.0,
            "axis": "h",
            "size_mm": 0.4,
        }
        for i in range(n)
    ]


def fe_figures(n: int, repeat: int) -> None:
    from models.executor import run_doe
    from models.fe.doe import PureBendTask

    print(f"FE, {n} coarse pure bends (0.4 mm elements), best of {repeat} in turns; {load()}")
    wall: dict = {1: [], 2: []}
    with clusters() as (clients, _):
        for _ in range(repeat):
            for workers, client in clients.items():
                with tempfile.TemporaryDirectory() as tmp:
                    rep = run_doe(PureBendTask(), fe_samples(n), tmp, client=client, progress=False)
                wall[workers].append(rep.wall_s)
                print(
                    f"  {workers} worker(s): {rep.wall_s:.1f} s ({len(rep.failed)} failed); {load()}"
                )
    print(f"  FE speed-up 2 vs 1 workers: {min(wall[1]) / min(wall[2]):.2f}x")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=20000)
    ap.add_argument(
        "--batch",
        default="default,512,2000",
        help="rows per task, comma-separated; 'default': the executor's own choice from the "
        "table's size and the FMU's row cost (what train's DoE uses)",
    )
    ap.add_argument("--repeat", type=int, default=7, help="FMU runs of each kind (best of)")
    ap.add_argument("--fe", type=int, default=6, help="FE samples for the speed-up (0: skip)")
    ap.add_argument("--fe-repeat", type=int, default=2, help="FE runs on each cluster (best of)")
    args = ap.parse_args(argv)
    batches = [DEFAULT if b == "default" else int(b) for b in args.batch.split(",")]
    fmu_figures(args.rows, batches, args.repeat)
    if args.fe:
        fe_figures(args.fe, args.fe_repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

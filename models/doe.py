"""Design of experiments for the springback metamodel (paper sect. 4.2).

A non-collapsing, space-filling Latin hypercube (scipy's ``LatinHypercube`` with the
``random-cd`` optimization, which keeps the one-point-per-stratum property) over the seven
metamodel inputs, evaluated on the ``HairpinBender`` FMU with ``machine_ideal = true`` through
the DoE executor (:mod:`models.executor`: Dask workers, each batch of rows stored as it completes,
so a killed DoE started again skips what is done). Training (864) and test (172) designs are
drawn independently, from different seeds; a seed gives the same file byte for byte.

The edge radius is constrained by the section (below half the smaller side), so its column of the
hypercube is a *fraction* of the allowed interval [0.3, edge_radius_max_mm(width, height)]: every
stratum of the fraction stays filled and the design does not collapse onto the constraint.

Files: ``models/data/{train,test}.csv`` with ``#`` header lines carrying the FMU source hash
(``plant_fmu.build.source_hash()``), the seed and the column units; the CSV body has the seven
inputs and ``springback_deg``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import MetamodelError
from plant_fmu.variables import DOE_COLUMNS, REFERENCE_MATERIAL, REFERENCE_WIRE

#: The seven metamodel inputs, in the order of the ONNX input's columns: the columns of the DoE
#: simulator (``plant_fmu.driver.Bender.springback_deg``), defined in :mod:`plant_fmu.variables`.
INPUTS = DOE_COLUMNS
#: column index of each input
COLUMN = {name: j for j, name in enumerate(INPUTS)}
OUTPUT = "springback_deg"
UNITS = {
    "width_mm": "mm",
    "height_mm": "mm",
    "edge_radius_mm": "mm",
    "die_radius_mm": "mm",
    "bend_deg": "deg",
    "youngs_modulus_gpa": "GPa",
    "swift_k_mpa": "MPa",
    "springback_deg": "deg",
}
#: DoE (= validity) ranges, physical units. Width and height both 1.5..6 mm, any aspect ratio,
#: because a bend in width direction feeds the metamodel with the two swapped
#: (ARCHITECTURE.md, "The element contract").
RANGES = {
    "width_mm": (1.5, 6.0),
    "height_mm": (1.5, 6.0),
    "edge_radius_mm": (0.3, 0.9),
    "die_radius_mm": (2.0, 8.0),
    "bend_deg": (5.0, 90.0),
    "youngs_modulus_gpa": (80.0, 130.0),
    "swift_k_mpa": (380.0, 500.0),
}
#: The edge radius stays this far below half the smaller side (a corner arc must leave a flat).
EDGE_MARGIN_MM = 0.02
#: wire parameters that are not inputs: the DoE runs at these (the paper's reference wire); the
#: metamodel is only valid for them (its card lists them, the runtime checks them)
FIXED = {
    "coating_mm": REFERENCE_WIRE["coating_mm"],
    "swift_eps0": REFERENCE_MATERIAL["swift_eps0"],
    "swift_n": REFERENCE_MATERIAL["swift_n"],
}
N_TRAIN, N_TEST = 864, 172
SEED_TRAIN, SEED_TEST = 864, 172

Simulator = Callable[[np.ndarray], np.ndarray]


def edge_radius_max_mm(width_mm: np.ndarray, height_mm: np.ndarray) -> np.ndarray:
    """Largest edge radius of the DoE for a section: (n,) mm -> (n,) mm."""
    smaller = np.minimum(np.asarray(width_mm, float), np.asarray(height_mm, float))
    return np.minimum(RANGES["edge_radius_mm"][1], 0.5 * smaller - EDGE_MARGIN_MM)


def from_unit(unit: np.ndarray) -> np.ndarray:
    """Map points of the unit hypercube (n, 7) to physical inputs (n, 7) in INPUTS order/units;
    the edge radius column is a fraction of its allowed interval for the row's section."""
    unit = np.asarray(unit, float)
    x = np.empty_like(unit)
    for j, name in enumerate(INPUTS):
        lo, hi = RANGES[name]
        x[:, j] = lo + unit[:, j] * (hi - lo)
    edge, lo = COLUMN["edge_radius_mm"], RANGES["edge_radius_mm"][0]
    high = edge_radius_max_mm(x[:, COLUMN["width_mm"]], x[:, COLUMN["height_mm"]])
    x[:, edge] = lo + unit[:, edge] * (high - lo)
    return x


def latin_hypercube(n: int, seed: int) -> np.ndarray:
    """A space-filling, non-collapsing LHS of n runs: (n, 7) physical inputs."""
    from scipy.stats import qmc

    if n < 2:
        raise MetamodelError(f"a Latin hypercube needs at least 2 runs, got {n}")
    sampler = qmc.LatinHypercube(d=len(INPUTS), optimization="random-cd", rng=seed)
    return from_unit(sampler.random(n))


def fmu_simulator(fmu_path: Path | None = None) -> tuple[Simulator, str, Callable[[], None]]:
    """The numerical process model in this process: (springback_deg(x), FMU source hash, close).
    fmu_path: a built FMU (default: the cached build of the current sources)."""
    from plant_fmu.build import source_hash
    from plant_fmu.driver import Bender

    bender = Bender(fmu_path)
    # the parameters that are not DoE inputs stay at the paper's values
    # (ARCHITECTURE.md, "The element contract")
    bender.set_wire(**FIXED)
    return bender.springback_deg, source_hash(), bender.close


class FmuFactory:
    """Makes the DoE simulator on an executor worker (:class:`models.executor.ArrayTask`): the
    ideal-machine FMU at the DoE's fixed wire values. It carries the .fmu's bytes, so a worker on
    another machine needs neither the file nor a compiler; ``key`` names the FMU (one simulator
    per worker process). ``row_cost_s``: what a row costs on this machine (benchmarks/executor.py:
    80 us in a plain loop), from which the executor sizes its tasks."""

    row_cost_s = 8e-5

    def __init__(self, fmu_path: Path):
        self.path = str(fmu_path)
        self.data = Path(fmu_path).read_bytes()
        self.key = "fmu-" + hashlib.sha256(self.data).hexdigest()

    def _local_path(self) -> Path:
        path = Path(self.path)
        if path.exists() and file_sha256(path) == self.key[4:]:
            return path
        import tempfile

        path = Path(tempfile.mkdtemp(prefix="hairpin-doe-")) / path.name
        path.write_bytes(self.data)
        return path

    def __call__(self) -> Simulator:
        import atexit

        from plant_fmu.driver import Bender

        bender = Bender(self._local_path())
        bender.set_wire(**FIXED)
        atexit.register(bender.close)  # the worker's FMU lives as long as the worker
        return bender.springback_deg


def evaluate(
    x: np.ndarray,
    simulator: Simulator,
    *,
    chunk: int = 16,
    progress: bool = True,
    desc: str = "DoE",
) -> np.ndarray:
    """Run the simulator on (n, 7) inputs in chunks with a progress bar -> (n,) springback_deg."""
    from tqdm import tqdm

    x = np.asarray(x, float)
    y = np.empty(len(x))
    with tqdm(total=len(x), desc=desc, unit="run", disable=not progress, leave=False) as bar:
        for start in range(0, len(x), chunk):
            y[start : start + chunk] = np.asarray(
                simulator(x[start : start + chunk]), float
            ).reshape(-1)
            bar.update(min(chunk, len(x) - start))
    if not np.all(np.isfinite(y)):
        raise MetamodelError(
            f"the simulator returned {np.sum(~np.isfinite(y))} non-finite springbacks"
        )
    return y


def csv_text(x: np.ndarray, y: np.ndarray, meta: dict[str, str]) -> str:
    """A DoE file's text: '# key: value' header lines, the column names, then inputs (n, 7) and
    springback (n,) per row to 10 significant digits."""
    buf = io.StringIO()
    for key, value in meta.items():
        buf.write(f"# {key}: {value}\n")
    buf.write(",".join((*INPUTS, OUTPUT)) + "\n")
    for row, out in zip(np.asarray(x, float), np.asarray(y, float)):
        buf.write(",".join(f"{v:.10g}" for v in (*row, out)) + "\n")
    return buf.getvalue()


def write_csv(path: Path, x: np.ndarray, y: np.ndarray, meta: dict[str, str]) -> str:
    """Write inputs (n, 7) + springback (n,) as :func:`csv_text`; return the file's sha256."""
    data = csv_text(x, y, meta).encode()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
    """Read a DoE file -> (x (n, 7), springback_deg (n,), header meta dict)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MetamodelError(f"DoE data not found: {path}") from None
    meta: dict[str, str] = {}
    lines = text.splitlines()
    body_start = 0
    for i, line in enumerate(lines):
        if not line.startswith("#"):
            body_start = i
            break
        key, _, value = line[1:].partition(":")
        meta[key.strip()] = value.strip()
    if lines[body_start].split(",") != [*INPUTS, OUTPUT]:
        raise MetamodelError(f"{path}: unexpected columns {lines[body_start]!r}")
    table = np.loadtxt(lines[body_start + 1 :], delimiter=",", ndmin=2)
    return table[:, : len(INPUTS)], table[:, len(INPUTS)], meta


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes: the one digest the models package stamps and checks files
    with (DoE data, tables, the ONNX file, the FMU a worker receives)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def design_meta(name: str, n: int, seed: int) -> dict[str, str]:
    """The DoE file header fields that describe the design (after the source's)."""
    return {
        "set": name,
        "runs": str(n),
        "seed": str(seed),
        "design": "LatinHypercube(d=7, optimization=random-cd), edge radius as fraction",
        "units": ",".join(UNITS[k] for k in (*INPUTS, OUTPUT)),
    }


def designs(n_train: int, n_test: int, seed_train: int, seed_test: int):
    """The two designs: (name, runs, seed, x (runs, 7)) for train and test."""
    for name, n, seed in (("train", n_train, seed_train), ("test", n_test, seed_test)):
        yield name, n, seed, latin_hypercube(n, seed)


def store_name(process: str, name: str, **identity: Any) -> str:
    """The executor folder of one design: process, set and a digest of what makes the DoE."""
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
    return f"{process}-{name}-{digest[:12]}"


@contextlib.contextmanager
def store_root(store_dir: Path | None) -> Iterator[Path]:
    """The folder of a DoE's executor stores: store_dir, or a temporary one removed after."""
    if store_dir is not None:
        yield Path(store_dir)
        return
    import tempfile

    with tempfile.TemporaryDirectory(prefix="hairpin-doe-store-") as tmp:
        yield Path(tmp)


def generate(
    out_dir: Path,
    *,
    n_train: int = N_TRAIN,
    n_test: int = N_TEST,
    seed_train: int = SEED_TRAIN,
    seed_test: int = SEED_TEST,
    progress: bool | None = False,
    fmu_path: Path | None = None,
    store_dir: Path | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    client: Any = None,
    log: Callable[[str], None] = print,
) -> dict[str, dict[str, str]]:
    """Draw the training and test designs, evaluate them on the FMU (machine_ideal) through the
    DoE executor, write ``train.csv`` and ``test.csv`` in out_dir.

    store_dir: the executor's folders: every batch of rows is stored as it completes, so a
    killed run started again skips what is done (None: a temporary folder, no restart). scheduler / workers /
    client: where it runs (:func:`models.executor.connect`). fmu_path: a built FMU (default:
    the cached build of the current sources).
    Returns {"train": {"path", "sha256", "fmu_source_hash"}, "test": {...}}."""
    from models import executor
    from plant_fmu.build import build_fmu, source_hash

    out_dir = Path(out_dir)
    source = source_hash()
    make = FmuFactory(Path(fmu_path) if fmu_path is not None else build_fmu())
    result = {}
    with executor.session(client, scheduler, workers) as ses, store_root(store_dir) as root:
        for name, n, seed, x in designs(n_train, n_test, seed_train, seed_test):
            y, report = executor.run_rows(
                x,
                make,
                INPUTS,
                root / store_name("fmu", name, runs=n, seed=seed, source=source),
                meta={"fmu_source_hash": source},
                client=ses,
                progress=progress,
                desc=f"DoE {name}",
                log=log,
            )
            log(f"DoE {name}: {report.summary()}")
            if report.failed:  # the ideal machine takes every row of its validity range
                first = next(iter(report.failed.items()))
                raise MetamodelError(
                    f"DoE {name}: {len(report.failed)} FMU rows failed, first {first[0]}: {first[1]}"
                )
            meta = {"fmu_source_hash": source, **design_meta(name, n, seed)}
            meta["machine_ideal"] = "true"
            path = out_dir / f"{name}.csv"
            digest = write_csv(path, x, y, meta)
            result[name] = {"path": str(path), "sha256": digest, "fmu_source_hash": source}
    return result

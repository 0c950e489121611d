"""The FE bend as a DoE task (one sample dict -> one pure-bend result, for models.executor), and
the FE process of the metamodel's DoE (:func:`generate`, what ``train --process fe`` runs).

Sample keys: id, width_mm, height_mm, edge_radius_mm, die_radius_mm, bend_deg,
youngs_modulus_gpa, swift_k_mpa (the metamodel's seven inputs) and axis ("h"/"w"); optional:
coating_mm, swift_eps0, swift_n, load_to, and the mesh (size_mm, slice_mm, layers, element).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from models.fe.bend import MeshSpec, Wire, pure_bend
from models.fe.errors import FeError

WIRE_KEYS = tuple(f.name for f in fields(Wire))
MESH_KEYS = tuple(f.name for f in fields(MeshSpec))


class PureBendTask:
    """Callable task: sample -> result dict (threads: ccx threads per run)."""

    def __init__(self, threads: int = 1, timeout_s: float = 1800):
        self.threads, self.timeout_s = threads, timeout_s

    def __call__(self, sample: dict) -> dict:
        wire = Wire(**{k: float(sample[k]) for k in WIRE_KEYS if k in sample})
        mesh_kw = {k: sample[k] for k in MESH_KEYS if k in sample}
        mesh = MeshSpec(**mesh_kw)
        return pure_bend(
            wire,
            float(sample["die_radius_mm"]),
            float(sample["bend_deg"]),
            sample.get("axis", "h"),
            mesh,
            load_to=sample.get("load_to", "centroid"),
            threads=self.threads,
            timeout_s=self.timeout_s,
        )


class DrawTask:
    """Callable task: sample -> a 2-D rotary draw result (models.fe.draw2d); sample keys as a
    pure bend's (wire, die_radius_mm, bend_deg, axis) plus optional element, element_mm,
    across_elements, gap_mm, clamp_mm, wiper, max_step_deg, roller_mm, penalty_per_e, contact,
    die_friction, die_turns."""

    OPTIONS = (
        "element",
        "element_mm",
        "across_elements",
        "gap_mm",
        "clamp_mm",
        "wiper",
        "max_step_deg",
        "roller_mm",
        "penalty_per_e",
        "contact",
        "die_friction",
        "die_turns",
    )

    def __init__(self, timeout_s: float = 3600):
        self.timeout_s = timeout_s

    def __call__(self, sample: dict) -> dict:
        from models.fe.draw2d import rotary_draw_2d

        wire = Wire(**{k: float(sample[k]) for k in WIRE_KEYS if k in sample})
        return rotary_draw_2d(
            wire,
            float(sample["die_radius_mm"]),
            float(sample["bend_deg"]),
            sample.get("axis", "h"),
            **{k: sample[k] for k in self.OPTIONS if k in sample},
            timeout_s=self.timeout_s,
        )


# ------------------------------------------------------------------ the FE process of a DoE

#: the quick FE DoE (tests, a first look): few runs on a coarse mesh, seconds each
QUICK = {"n_train": 8, "n_test": 4}
QUICK_MESH = MeshSpec(size_mm=1.0)
#: a set needs at least this many finished runs to be trained or tested on
MIN_RUNS = 4
#: the sources whose change changes an FE springback
SOURCES = ("bend.py", "mesh.py", "deck.py", "ccx.py")


def fe_source() -> str:
    """What makes the FE springbacks: the solver's version and a hash of the FE sources."""
    import hashlib

    from models.fe.ccx import ccx_version

    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (Path(__file__).parent / name).read_bytes())
    version = ccx_version().replace("This is ", "") or "unknown version"
    return f"CalculiX {version}, models.fe {digest.hexdigest()[:12]}"


def mesh_text(mesh: MeshSpec) -> str:
    return " ".join(f"{k}={v}" for k, v in asdict(mesh).items())


def design_samples(x: Any, name: str, mesh: MeshSpec) -> list[dict]:
    """The samples of a design x (n, 7) (INPUTS order): one axis-h pure bend each at the DoE's
    fixed wire values, ids '<name>0000'..."""
    from models.doe import FIXED, INPUTS

    return [
        {
            "id": f"{name}{i:04d}",
            **{c: float(v) for c, v in zip(INPUTS, row)},
            **FIXED,
            "axis": "h",
            **asdict(mesh),
        }
        for i, row in enumerate(x)
    ]


def generate(
    out_dir: Path,
    *,
    n_train: int,
    n_test: int,
    seed_train: int,
    seed_test: int,
    mesh: MeshSpec | None = None,
    store_dir: Path | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    client: Any = None,
    progress: bool | None = False,
    log: Callable[[str], None] = print,
) -> dict[str, dict]:
    """The metamodel's two designs evaluated by FE pure bending through the DoE executor (each
    run stored as it completes in store_dir, None: a temporary folder); writes ``train.csv`` and
    ``test.csv`` with the finished runs (a failed run, after its retry, is left out and counted
    in the header's ``failed``). FeError when a set keeps fewer than MIN_RUNS. mesh: default
    MeshSpec() (0.3 mm elements). Returns {"train": {"path", "sha256", "failed"}, "test": ...}."""
    import numpy as np

    from models import doe, executor

    mesh = mesh if mesh is not None else MeshSpec()
    out_dir = Path(out_dir)
    source = fe_source()
    result = {}
    with executor.session(client, scheduler, workers) as ses, doe.store_root(store_dir) as root:
        for name, n, seed, x in doe.designs(n_train, n_test, seed_train, seed_test):
            samples = design_samples(x, name, mesh)
            folder = root / doe.store_name(
                "fe", name, runs=n, seed=seed, source=source, mesh=asdict(mesh)
            )
            report = executor.run_doe(
                PureBendTask(),
                samples,
                folder,
                client=ses,
                progress=progress,
                desc=f"FE DoE {name}",
                log=log,
            )
            log(f"FE DoE {name}: {report.summary()}")
            stored = executor.read_results(folder)
            keep = [i for i, s in enumerate(samples) if s["id"] in stored]
            _check_kept(name, n, keep, report)
            y = np.array([stored[samples[i]["id"]]["springback_deg"] for i in keep])
            meta = {"process": "fe", "fe_source": source, **doe.design_meta(name, n, seed)}
            meta.update({"mesh": mesh_text(mesh), "failed": str(n - len(keep))})
            path = out_dir / f"{name}.csv"
            digest = doe.write_csv(path, x[keep], y, meta)
            result[name] = {"path": str(path), "sha256": digest, "failed": report.failed}
    return result


def _check_kept(name: str, n: int, keep: list[int], report: Any) -> None:
    if len(keep) >= MIN_RUNS:
        return
    first = next(iter(report.failed.items()), ("-", "-"))
    raise FeError(
        f"FE DoE {name}: only {len(keep)} of {n} runs finished (at least {MIN_RUNS} needed); "
        f"first failure {first[0]}: {first[1]}"
    )

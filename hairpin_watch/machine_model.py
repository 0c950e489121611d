"""The cell's machine model: what this machine does beyond the metamodel, learned from its runs.

Every closed run measured, per bend, the angle ``y`` the machine made from die angle ``u``; the
metamodel at the nominal wire predicts ``f(u)`` there, so ``z = y - f(u)`` (deg, negative: the part
comes out under-bent) is what the real machine, the real batch and the real wire add. The machine
model is a Bayesian linear regression of ``z`` on a few physically meaningful features of a bend:

=============  =================================================  ========================
feature        stands for                                         prior sd of its weight
=============  =================================================  ========================
offset         1: the die's home position, a constant arc lost    1.0 deg
moment         M, N.m: the head and clamp yield with the moment   0.5 deg per N.m
moment_sq      M^2: a head that yields progressively              0.05 deg per (N.m)^2
angle          u / 100 deg: a servo scale error                   0.2 deg per 100 deg
springback     f's springback at u, deg: the batch's E and K      0.11 (8 % each, identify)
runs           runs the cell made since its first row: wear       0.05 deg per run
=============  =================================================  ========================

M is the rigid-plastic moment of the rounded-rectangle section at the die curvature (Swift
hardening, nominal wire): die radius and bend axis enter through it, so a bend at a die radius or
axis the cell has not made yet gets the moment's share. Every prior is centred on zero: with no
data the model predicts 0 (the metamodel as it is) with a wide sd; a run at one die radius and
angle fixes what is common to all bends there and leaves the rest to the prior (the prediction's
sd says how much). Rows are weighted by their run mean's standard error and a per-bend floor
(MODEL_SD_DEG), and forgotten with a half-life of HALF_LIFE_RUNS runs (a machine changes).

The model is per cell and design-agnostic: its inputs are per bend the die radius, the axis, the
die angle and the wire, its output the predicted ``z`` and its sd. It lives in
``<cell>/machine-model.json`` (written atomically) together with the rows it was fitted from, so
it outlives a journal (a part type or a die change starts a new one on this branch).

    rows = run_rows(program_doc, closing, springback)   # one closed run -> rows (dicts)
    model = fit(rows)                                   # MachineModel
    z, sd = model.predict(features(axis, radius, u, wire, material, springback_deg), runs=next)
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FILE_NAME = "machine-model.json"
SCHEMA = "hairpin-watch/machine-model"
FEATURES = ("offset", "moment", "moment_sq", "angle", "springback", "runs")
PRIOR_SD = np.array([1.0, 0.5, 0.05, 0.2, 0.11, 0.05])
MODEL_SD_DEG = 0.02  # per bend and run: what no feature explains (servo ripple, bend order)
HALF_LIFE_RUNS = 20.0
SECTION_POINTS = 400  # midpoint rule across the section's height
MAX_RUNS_KEPT = 400

#: springback(axis (n,), die_radius_mm (n,), bend_deg (n,), wire, material) -> (n,) deg, the
#: metamodel's on that nominal wire and material (nan where it cannot answer): a part type of
#: another conductor has its own
SpringbackFn = Callable[
    [Sequence[str], np.ndarray, np.ndarray, Mapping[str, float], Mapping[str, float]], np.ndarray
]


# ------------------------------------------------------------------------------ features
def section_moment_nm(
    axis: Sequence[str],
    die_radius_mm: np.ndarray,
    wire: Mapping[str, float],
    material: Mapping[str, float],
) -> np.ndarray:
    """(n,) N.m: the rigid-plastic bending moment of the conductor (rounded rectangle) wrapped
    around dies of radius (n,) mm, per bend axis ("h": bent in height direction). The strain
    at height y from the centre line is y / rho (rho = die radius + half the bent side), the
    stress K (eps0 + |eps|)^n (Swift), no elastic core: a feature, not the FMU's moment."""
    axes = np.asarray(axis)
    width, height = float(wire["width_mm"]), float(wire["height_mm"])
    edge = float(wire["edge_radius_mm"])
    thick = np.where(axes == "w", width, height)[:, None]  # the side in the bending plane
    breadth = np.where(axes == "w", height, width)[:, None]
    s = (np.arange(SECTION_POINTS) + 0.5) / SECTION_POINTS - 0.5  # (m,) -0.5..0.5
    y = s[None, :] * thick  # (n, m) mm from the centre line
    into = np.clip(np.abs(y) - (thick / 2 - edge), 0.0, edge)  # depth into the rounded edge
    b = breadth - 2.0 * (edge - np.sqrt(edge**2 - into**2))
    rho = np.asarray(die_radius_mm, float)[:, None] + thick / 2
    eps = np.abs(y) / rho
    k, eps0, n = (float(material[key]) for key in ("swift_k_mpa", "swift_eps0", "swift_n"))
    sigma = k * (eps0 + eps) ** n
    moment_nmm = np.sum(sigma * np.abs(y) * b, axis=1) * (thick[:, 0] / SECTION_POINTS)
    return moment_nmm * 1e-3


def feature_matrix(
    moment_nm: np.ndarray, bend_deg: np.ndarray, springback_deg: np.ndarray, runs: np.ndarray
) -> np.ndarray:
    """(n, 6) features in FEATURES order from per bend (n,) moment N.m, die angle deg, the
    metamodel's springback deg and the cell's run count."""
    m = np.asarray(moment_nm, float)
    return np.column_stack(
        [
            np.ones_like(m),
            m,
            m**2,
            np.asarray(bend_deg, float) / 100.0,
            np.asarray(springback_deg, float),
            np.asarray(runs, float),
        ]
    )


# ------------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class MachineModel:
    """A fitted machine model: posterior mean (6,) and covariance (6, 6) of the feature weights,
    the runs and rows it was fitted from and the run count it predicts for (``next_run``)."""

    mean: np.ndarray
    covariance: np.ndarray
    runs: int
    rows: int
    next_run: int

    @classmethod
    def prior(cls) -> MachineModel:
        return cls(np.zeros(len(FEATURES)), np.diag(PRIOR_SD**2), 0, 0, 0)

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features (n, 6) -> (predicted z (n,) deg, its sd (n,) deg: the weights' posterior
        and MODEL_SD_DEG)."""
        x = np.atleast_2d(np.asarray(x, float))
        var = np.einsum("ij,jk,ik->i", x, self.covariance, x) + MODEL_SD_DEG**2
        return x @ self.mean, np.sqrt(var)

    def to_json(self) -> dict[str, Any]:
        return {
            "features": list(FEATURES),
            "prior_sd": PRIOR_SD.tolist(),
            "mean": [round(float(v), 9) for v in self.mean],
            "covariance": [[float(v) for v in row] for row in self.covariance],
            "fitted_from_runs": self.runs,
            "fitted_from_rows": self.rows,
            "next_run": self.next_run,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> MachineModel:
        return cls(
            np.asarray(data["mean"], float),
            np.asarray(data["covariance"], float),
            int(data["fitted_from_runs"]),
            int(data["fitted_from_rows"]),
            int(data["next_run"]),
        )


def fit(rows: Sequence[Mapping[str, Any]]) -> MachineModel:
    """The posterior of the weights from rows (dicts with moment_nm, bend_deg, springback_deg,
    seq (the cell's run count), offset_deg (z) and stderr_deg): ridge regression with the
    priors of the module, each row weighted by 1 / (stderr^2 + MODEL_SD^2) and forgotten with
    the half-life HALF_LIFE_RUNS (in runs before the newest)."""
    if not rows:
        return MachineModel.prior()
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k not in ("axis", "key")}
    seq = col["seq"]
    x = feature_matrix(col["moment_nm"], col["bend_deg"], col["springback_deg"], seq)
    age = seq.max() - seq
    weight = 0.5 ** (age / HALF_LIFE_RUNS) / (col["stderr_deg"] ** 2 + MODEL_SD_DEG**2)
    precision = x.T @ (weight[:, None] * x) + np.diag(1.0 / PRIOR_SD**2)
    covariance = np.linalg.inv(precision)
    mean = covariance @ (x.T @ (weight * col["offset_deg"]))
    runs = len({r["key"] for r in rows})
    return MachineModel(mean, covariance, runs, len(rows), int(seq.max()) + 1)


# ------------------------------------------------------------------------------ rows
def run_rows(
    program: Mapping[str, Any],
    closing: Mapping[str, Any],
    springback: SpringbackFn,
    seq: int,
) -> list[dict[str, Any]]:
    """One closed run's rows: per bend with a measured mean (the run's program document and its
    journal closing), the die's axis and radius, the die angle u, the measured angle y, its
    standard error, the metamodel's springback at u (on the program's wire and material) and
    z = y - (u - springback). ``seq``: the cell's run count of this run. Bends the metamodel
    cannot answer are left out."""
    ops = program["operations"]
    axis = [op["axis"] for op in ops]
    radius = np.array([op["die_radius_mm"] for op in ops], float)
    u = np.array([op["bend_deg"] for op in ops], float)
    y = np.array([np.nan if v is None else v for v in closing["measured_deg"]], float)
    # a closing journal recover rebuilt has no standard errors: the per-bend floor only
    stderr = closing.get("stderr_deg") or [None] * len(ops)
    se = np.array([0.0 if v is None else v for v in stderr], float)
    wire, material = program["wire"], program["material"]
    sb = np.asarray(springback(axis, radius, u, wire, material), float)
    moment = section_moment_nm(axis, radius, wire, material)
    key = f"{program['part']}/{program['run']}/{program['created']}"
    return [
        {
            "key": key,
            "seq": int(seq),
            "bend": k,
            "axis": axis[k],
            "die_radius_mm": float(radius[k]),
            "bend_deg": float(u[k]),
            "moment_nm": round(float(moment[k]), 6),
            "springback_deg": round(float(sb[k]), 6),
            "measured_deg": float(y[k]),
            "stderr_deg": float(se[k]),
            "offset_deg": round(float(y[k] - (u[k] - sb[k])), 6),
        }
        for k in range(len(ops))
        if np.isfinite(y[k]) and np.isfinite(se[k]) and np.isfinite(sb[k])
    ]


def merge(stored: Sequence[dict[str, Any]], runs: Sequence[tuple[str, Any]]) -> list[dict]:
    """The stored rows and those of new runs ((key, rows thunk) pairs, in run order) whose key
    is not stored yet, each new run numbered after the newest stored; at most MAX_RUNS_KEPT
    runs (the oldest go)."""
    out = list(stored)
    keys = {r["key"] for r in out}
    seq = max((int(r["seq"]) for r in out), default=-1) + 1
    for key, make in runs:
        if key in keys:
            continue
        new = make(seq)
        out += new
        keys.add(key)
        seq += 1
    first_kept = seq - MAX_RUNS_KEPT
    return [r for r in out if int(r["seq"]) >= first_kept]


def predict_bends(
    model: MachineModel,
    axis: Sequence[str],
    die_radius_mm: np.ndarray,
    bend_deg: np.ndarray,
    wire: Mapping[str, float],
    material: Mapping[str, float],
    springback: SpringbackFn,
) -> tuple[np.ndarray, np.ndarray]:
    """(z (n,), sd (n,)) deg the model predicts for bends (axis, die radius mm, die angle deg
    (n,)) on the nominal wire, at the run after its newest (nan where the metamodel cannot
    answer)."""
    radius, u = np.asarray(die_radius_mm, float), np.asarray(bend_deg, float)
    sb = np.asarray(springback(axis, radius, u, wire, material), float)
    moment = section_moment_nm(axis, radius, wire, material)
    z, sd = model.predict(feature_matrix(moment, u, sb, np.full(len(u), model.next_run)))
    return np.where(np.isfinite(sb), z, np.nan), np.where(np.isfinite(sb), sd, np.nan)


def die_changes(operations: Sequence[Mapping[str, Any]], bends: Sequence[Any]) -> np.ndarray:
    """(n,) bool: the bends whose die (axis or radius) differs from the program's operations."""
    return np.array(
        [
            op["axis"] != b.axis or not np.isclose(float(op["die_radius_mm"]), b.radius_mm)
            for op, b in zip(operations, bends)
        ],
        bool,
    )


def used(model: MachineModel, bends: np.ndarray, z: np.ndarray, sd: np.ndarray) -> dict:
    """The program's ``machine_model`` block: the file, the runs it was fitted from, the bends
    it planned (indices) and per bend its predicted offset and sd (deg)."""
    return {
        "file": FILE_NAME,
        "fitted_from_runs": model.runs,
        "bends": [int(k) for k in bends],
        "offset_deg": [round(float(z[k]), 4) for k in bends],
        "sd_deg": [round(float(sd[k]), 4) for k in bends],
    }


# ------------------------------------------------------------------------------ files
def refresh(cell_dir: str | Path, journal_runs: Sequence[Any], springback: SpringbackFn) -> Path:
    """Fold a journal's closed runs (rows with ``program`` and ``closing`` JSON) that the cell's
    machine model does not hold yet into it, fit it again and write it (atomically). The path
    (not written when nothing is new)."""
    _, stored = load(cell_dir)

    def rows_of(program: dict, closing: dict) -> Callable[[int], list[dict[str, Any]]]:
        return lambda seq: run_rows(program, closing, springback, seq)

    runs = []
    for row in journal_runs:
        closing = json.loads(row["closing"]) if row["closing"] else {}
        if "measured_deg" in closing:  # a run closed at a die change has no mean
            program = json.loads(row["program"])
            key = f"{program['part']}/{program['run']}/{program['created']}"
            runs.append((key, rows_of(program, closing)))
    rows = merge(stored, runs)
    path = Path(cell_dir) / FILE_NAME
    if len(rows) == len(stored) and (path.exists() or not rows):
        return path  # nothing new (no file for a cell that has closed no run yet)
    return save(cell_dir, fit(rows), rows)


def load(cell_dir: str | Path) -> tuple[MachineModel, list[dict[str, Any]]]:
    """The cell's machine model and its rows (the prior and none when there is no file)."""
    path = Path(cell_dir) / FILE_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return MachineModel.prior(), []
    return MachineModel.from_json(data["model"]), list(data["rows"])


def summary(cell_dir: str | Path) -> dict[str, Any] | None:
    """What ``status`` shows of the cell's machine model: file, runs and rows it was fitted from,
    the dies they were bent on ("h R4"); None when the cell has none yet."""
    path = Path(cell_dir) / FILE_NAME
    if not path.exists():
        return None
    model, rows = load(cell_dir)
    dies = sorted({f"{r['axis']} R{float(r['die_radius_mm']):g}" for r in rows})
    return {"file": FILE_NAME, "fitted_from_runs": model.runs, "rows": model.rows, "dies": dies}


def document(model: MachineModel, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    return {"schema": SCHEMA, "schema_version": 1, "model": model.to_json(), "rows": list(rows)}


def save(cell_dir: str | Path, model: MachineModel, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``<cell>/machine-model.json`` atomically (readers see the old or the new one)."""
    from hairpin_watch.program import atomic_write_text

    path = Path(cell_dir) / FILE_NAME
    atomic_write_text(path, json.dumps(document(model, rows), indent=1) + "\n")
    return path

"""Bending program files: ``params/run-<NNNNNN>.json`` per run and ``params/next.json``.

Each file is written atomically: a temporary file in the same folder, written, fsynced, renamed
over the target (``os.replace``), and the folder fsynced, so a reader on the machine side sees the
old file or the new one, never a part of one. The document shape is described by
``hairpin_watch/schemas/bending_program.schema.json`` (see the README).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hairpin_watch.control import KALMAN_KEYS, Settings, Update
from hairpin_watch.design import Design

LAW_TEXT = {
    "eq1": "paper eq. 1",
    "ewma": "EWMA of the offset",
    "dewma": "double EWMA: offset and drift",
    "kalman": "Kalman filter: offset, wear and warm-up",
}

SCHEMA_NAME = "hairpin-watch/bending-program"
SCHEMA_VERSION = 2  # 2: control[].stderr_deg, offset_deg, drift_deg, change; controller; batch
SCHEMA_PATH = Path(__file__).with_name("schemas") / "bending_program.schema.json"
NEXT_NAME = "next.json"


def run_file_name(run: int) -> str:
    return f"run-{run:06d}.json"


def _num(x: Any, nd: int = 6) -> float | None:
    """A JSON number rounded to nd decimals; None for nan/None (JSON has no nan)."""
    if x is None:
        return None
    x = float(x)
    return None if not np.isfinite(x) else round(x, nd)


def operations(design: Design, bend_deg: Iterable[float]) -> list[dict[str, Any]]:
    """One bending operation per bend: feed_mm, rotation_deg, axis, die_radius_mm, bend_deg."""
    return [
        {
            "feed_mm": _num(b.feed_mm),
            "rotation_deg": _num(b.rotation_deg),
            "axis": b.axis,
            "die_radius_mm": _num(b.radius_mm),
            "bend_deg": _num(u),
        }
        for b, u in zip(design.bends, bend_deg)
    ]


def controller_block(settings: Settings, identify_batch: bool) -> dict[str, Any]:
    """The program's ``controller``: the law and its parameters that made it."""
    return {
        "law": settings.law,
        "gain": settings.gain,
        "level_gain": settings.level_gain,
        "drift_gain": settings.drift_gain,
        "dead_band_deg": settings.dead_band_deg,
        "change_threshold": settings.change_threshold,
        **{key: getattr(settings, key) for key in KALMAN_KEYS},
        "identify_batch": bool(identify_batch),
    }


def _at(values: np.ndarray | None, k: int, nd: int = 6) -> float | None:
    return None if values is None else _num(values[k], nd)


def made_from_text(
    run: int, controller: dict[str, Any], machine_model: dict[str, Any] | None
) -> str:
    """The program's ``made_from``: the metamodel inverse (run 0) or the last run's mean under
    the law, and the machine model when it planned some bends."""
    law = LAW_TEXT.get(controller.get("law", ""), controller.get("law", ""))
    text = (
        "metamodel inverse at the reference angles"
        if run == 0
        else f"run {run - 1} mean deviation ({law})"
    )
    if machine_model is None:
        return text
    return text + (
        f"; machine model ({machine_model['file']}, fitted from "
        f"{machine_model['fitted_from_runs']} runs) on bends "
        + ", ".join(str(k) for k in machine_model["bends"])
    )


def build_program(
    *,
    cell: str,
    design: Design,
    run: int,
    created: str,
    wire: dict[str, float],
    material: dict[str, float],
    bend_deg: np.ndarray,
    target_deg: np.ndarray,
    residual_deg: np.ndarray,
    inside: np.ndarray,
    controller: dict[str, Any] | None = None,
    batch: dict[str, Any] | None = None,
    measured_deg: np.ndarray | None = None,
    deviation_deg: np.ndarray | None = None,
    stderr_deg: np.ndarray | None = None,
    update: Update | None = None,
    scans: list[dict[str, Any]] | None = None,
    alarms: list[str] | None = None,
    machine_model: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The program document for ``run`` (a JSON-ready dict).

    measured_deg / deviation_deg / stderr_deg: (n,) mean of the previous run's parts and its
    standard error (None for run 0); update: the controller's update from that run (its offsets,
    drifts and change calls); scans: the previous run's scans it was made from: {"name",
    "sha256", "left_out", "reason"}; controller: :func:`controller_block` (None: the default
    settings'); batch: the batch estimate (:meth:`hairpin_watch.identify.Batch.to_json`) or None;
    machine_model: :func:`hairpin_watch.machine_model.used` when the cell's machine model planned
    some bends (run 0, a die change), else None.
    """
    if controller is None:
        controller = controller_block(Settings(), identify_batch=False)
    state = None if update is None else update.state
    rows = []
    for k, b in enumerate(design.bends):
        rows.append(
            {
                "bend": k,
                "reference_deg": _num(b.angle_deg),
                "measured_deg": _at(measured_deg, k),
                "deviation_deg": _at(deviation_deg, k),
                "stderr_deg": _at(stderr_deg, k),
                "target_deg": _num(target_deg[k]),
                "residual_deg": _num(residual_deg[k]),
                "inside_validity": bool(inside[k]),
                "offset_deg": None if state is None else _num(state.level_deg[k]),
                "drift_deg": None if state is None else _num(state.drift_deg[k] + state.warmup[k]),
                "change": bool(update is not None and update.changed[k]),
            }
        )
    return {
        "schema": SCHEMA_NAME,
        "schema_version": SCHEMA_VERSION,
        "cell": cell,
        "part": design.name,
        "run": int(run),
        "created": created,
        "made_from": made_from_text(run, controller, machine_model),
        "machine_model": machine_model,
        "scans": list(scans or []),
        "wire": {k: _num(v) for k, v in wire.items()},
        "material": {k: _num(v) for k, v in material.items()},
        "operations": operations(design, bend_deg),
        "tail_feed_mm": _num(design.tail_feed_mm),
        "control": rows,
        "controller": dict(controller),
        "batch": None if batch is None else dict(batch),
        "alarms": list(alarms or []),
    }


def program_text(document: dict[str, Any]) -> str:
    return json.dumps(document, indent=2) + "\n"


def fsync_path(path: Path) -> None:
    """fsync a file or a folder (a folder: so that a rename in it survives a power cut)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_all(fd: int, data: bytes) -> None:
    """Write all of ``data`` to ``fd`` (os.write may write less than it is given)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def atomic_write(path: str | Path, blocks: Iterable[bytes]) -> None:
    """Write ``blocks`` to ``path`` so that readers see the old or the new content, never a part:
    temporary file in the same folder (same file system, so the rename is atomic), fsync, rename,
    fsync the folder (so the rename itself survives a power cut). Nothing is left behind when
    the folder takes no writes (disk full, read-only)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            for block in blocks:
                write_all(fd, block)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename == str(tmp):
            exc.filename = str(path)  # the file asked for, not our temporary name beside it
        raise
    fsync_path(path.parent)


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write` of ``text`` (UTF-8)."""
    atomic_write(path, [text.encode("utf-8")])


def write_program(
    params_dir: str | Path, document: dict[str, Any], *, make_next: bool = True
) -> Path:
    """Write ``run-<NNNNNN>.json`` and (by default) ``next.json``, each atomically. Returns the
    run file's path. Skips a file whose content is already exactly this (restart recovery)."""
    params_dir = Path(params_dir)
    text = program_text(document)
    targets = [params_dir / run_file_name(document["run"])]
    if make_next:
        targets.append(params_dir / NEXT_NAME)
    for target in targets:
        try:
            if target.read_text(encoding="utf-8") == text:
                continue
        except (FileNotFoundError, UnicodeDecodeError):
            pass
        atomic_write_text(target, text)
    return targets[0]


def load_schema() -> dict[str, Any]:
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def validate_program(document: dict[str, Any]) -> None:
    """Raise jsonschema.ValidationError when the document does not follow the schema."""
    import jsonschema

    jsonschema.validate(document, load_schema(), cls=jsonschema.Draft202012Validator)

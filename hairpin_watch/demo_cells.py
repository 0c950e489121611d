"""The demo's other cells: several part types in one cell, and the OPC UA hand-off.

:func:`run_part_types` is ``demo --part-types``: one cell of several designs (the paper's part,
the spatial 4-bend part, a 45-70-45 pin: one wire spec, one batch estimate), the daemon and the
virtual cell bending them interleaved, each part type scored on the plant's truth of its own parts.
:func:`enable_opcua` is ``demo --opcua``: the daemon's and the machine's certificates and login
made and trusted both ways (:func:`plant_fmu.opcua_security.provision_pair`), ``[opcua]`` set in
``cell.toml``; the virtual cell then serves the machine's job object and bends what it is sent.
"""

from __future__ import annotations

import json
import socket
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

from hairpin_watch import demo_reads
from hairpin_watch.demoreport import WireResult, truth_by_run

REPO_DESIGNS = Path(__file__).resolve().parent.parent / "samples" / "designs"
PART_TYPES = tuple(
    REPO_DESIGNS / name for name in ("paper_3x60.json", "spatial_4bend.json", "pin_45_70.json")
)


def enable_opcua(cell_dir: Path) -> str:
    """Set a cell up to hand its programs to a virtual machine over OPC UA on a free loopback
    port: the daemon's PKI in ``CELL/opcua``, the machine's in ``CELL/machine`` (the layout
    ``hairpin-watch cell --opcua`` expects), ``[opcua] endpoint`` in cell.toml. Returns the URL."""
    from hairpin_watch.config import CONFIG_NAME, write_config
    from hairpin_watch.opcua_handoff import CREDENTIALS_FILE, OPCUA_DIR
    from plant_fmu.opcua_security import provision_pair

    cell_dir = Path(cell_dir)
    client, machine = cell_dir / OPCUA_DIR, cell_dir / "machine"
    provision_pair(client, machine, client / CREDENTIALS_FILE, machine / "users.toml")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        url = f"opc.tcp://127.0.0.1:{s.getsockname()[1]}"
    raw = tomllib.loads((cell_dir / CONFIG_NAME).read_text(encoding="utf-8"))
    raw["opcua"] = {"endpoint": url}
    write_config(cell_dir, raw)
    return url


def run_part_types(
    folder: Path,
    design_paths: Sequence[Path],
    *,
    runs: int,
    parts_per_run: int,
    seed: int,
    progress: Callable[[str], None],
    run_timeout_s: float,
    world: str,
    opcua: bool = False,
) -> list[WireResult]:
    """Init one cell of ``design_paths``, run daemon + virtual cell for ``runs`` runs of each
    part type, stop both; one result per part type, scored on the truth of its parts."""
    from hairpin_watch import demo
    from plant_fmu.world import load_world

    cell_dir = folder / "cell-part-types"
    argv = ["init", str(cell_dir), "--parts-per-run", str(parts_per_run)]
    demo.hairpin_cmd(argv + [a for p in design_paths for a in ("--design", str(p))])
    designs = [json.loads(Path(p).read_text(encoding="utf-8")) for p in design_paths]
    names = [str(d["name"]) for d in designs]
    results = [
        WireResult(
            demo.wire_label(d["wire"]),
            cell_dir,
            [e["angle_deg"] for e in d["elements"] if e["kind"] == "B"],
            part=name,
            edge_radius_mm=d["wire"].get("edge_radius_mm"),
            world=load_world(world).name,
        )
        for name, d in zip(names, designs)
    ]
    tol = _tolerances(cell_dir)
    url = enable_opcua(cell_dir) if opcua else None
    children = demo._children(
        folder,
        "part-types",
        cell_dir,
        runs=runs,
        seed=seed,
        world=world,
        run_timeout_s=run_timeout_s,
        batch_changes=[],
        opcua_url=url,
    )
    try:
        for child in children:
            child.start()
        t_run = time.monotonic()
        for run in range(1, runs + 1):
            for result in results:
                _score_run(cell_dir, result, run, children, run_timeout_s, tol[result.part])
                line = demo.run_line(
                    result.part,
                    run - 1,
                    result.measured_deviation_deg[run - 1],
                    result.truth.get(run - 1),
                )
                line += demo_reads.rejects_note(cell_dir, run - 1, result.part)
                progress(f"{line} [{time.monotonic() - t_run:.1f} s]")
                t_run = time.monotonic()
    finally:
        for child in reversed(children):
            child.stop()
    for result in results:
        result.scan_error_deg = demo_reads.scan_errors(cell_dir, result.part)
    _own_recordings(cell_dir, results)
    return results


def _own_recordings(cell_dir: Path, results: list[WireResult]) -> None:
    """Each part type's newest recording (:mod:`hairpin_watch.recorders`: the first part
    type's is named as the cell, the others ``<cell>-<part>-<day>``)."""
    from hairpin_watch.config import load_config

    cell = load_config(cell_dir).name
    files = sorted((cell_dir / "recordings").glob("*.rrd"))
    others = {r.part: [p for p in files if p.name.startswith(f"{cell}-{r.part}-")] for r in results}
    for k, result in enumerate(results):
        if k == 0:
            taken = {p for r in results[1:] for p in others[r.part]}
            own = [p for p in files if p not in taken]
        else:
            own = others[result.part]
        result.recording = own[-1] if own else None


def _tolerances(cell_dir: Path) -> dict:
    """Per part type: the angle tolerance (n,) deg its verdicts use."""
    from hairpin_watch.config import load_config
    from hairpin_watch.parttypes import part_types
    from hairpin_watch.tolerance import tolerances

    config = load_config(cell_dir)
    return {t.name: tolerances(t.design, **config.tolerance).angle_deg for t in part_types(config)}


def _score_run(cell_dir, result, run, children, timeout_s, tol_deg) -> None:
    """Wait for the part type's program ``run`` and score run ``run - 1`` on the truth."""
    from hairpin_watch import demo
    from hairpin_watch.errors import UserError
    from plant_fmu.truth import read_truth

    program = demo.wait_for_program(
        cell_dir, run, children, timeout_s, result.part, replaces_rejected=True
    )
    measured = demo_reads.control_deviation(program)
    if measured is None:
        raise UserError(f"program {result.part} run {run} has no measured deviation")
    result.measured_deviation_deg[run - 1] = measured
    mine = [r for r in read_truth(cell_dir) if r.get("design") == result.part]
    result.truth = truth_by_run(mine, tol_deg)

"""Robustness sweep of the geometry model on the virtual cell's realistic scanner (issue 9):
rejects (with their reasons), misreads (element kinds, bend axes) and the worst error per bend.

    .venv/bin/python benchmarks/geometry_sweep.py [--seeds 30] [--first 400] [--cloud]
        [--cases paper:4.50x2.36,spatial:3.20x2.80,torsion:4.50x2.36,...] [--rejects DIR]
        [--jsonl FILE]

Scans: plant_fmu.scanning's realistic profile (the FE keystone relation, stripped ends, three
views from above, seams, spikes, noise, holes, a random pose), mesh (binary STL) unless --cloud,
analyzed with the nominal wire, as the daemon does. Truth: the design the part was swept from,
never the section fit. --rejects DIR: also the loop's rejected scans copied there with their
design and the virtual cell's record (:func:`reject_scans`). Per scan one line (and one JSON
row to --jsonl); then per case the count of rejects and misreads and the worst |error| per bend
(angle, inner radius) and per straight (length).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the paper's three wires and a nearer-square one, conductor sizes and edge radius, mm
WIRES = {
    "4.50x2.36": {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7, "coating_mm": 0.1},
    "3.20x2.80": {"width_mm": 3.2, "height_mm": 2.8, "edge_radius_mm": 0.7, "coating_mm": 0.1},
    "5.00x2.00": {"width_mm": 5.0, "height_mm": 2.0, "edge_radius_mm": 0.6, "coating_mm": 0.1},
    "3.00x2.80": {"width_mm": 3.0, "height_mm": 2.8, "edge_radius_mm": 0.7, "coating_mm": 0.1},
}
#: the parts by their case names (geometry.accuracy.CASES); the torsion part (a 90 deg torsion
#: between two bends) only when asked for
PARTS = {"paper": "paper_3x60", "spatial": "spatial_4bend", "torsion": "torsion_90"}
DEFAULT_CASES = ",".join(f"{p}:{w}" for p in ("paper", "spatial") for w in list(WIRES)[:3])


def per_element_errors(measured: list[dict], truth: list[dict]) -> list[dict[str, float]]:
    """|measured - true| per element in the same order (kinds equal): bends' angle_deg and
    radius_mm (and the measured angle_se_deg and radius_se_mm), straights' length_mm; nan for
    a quantity the scan did not measure (None: the coverage contract)."""

    def err(m: dict, t: dict, key: str) -> float:
        return float("nan") if m.get(key) is None else abs(m[key] - t[key])

    def se(m: dict, key: str) -> float:
        return float("nan") if m.get(key) is None else float(m[key])

    out = []
    for m, t in zip(measured, truth):
        if t["kind"] == "B":
            out.append(
                {
                    "angle_deg": err(m, t, "angle_deg"),
                    # the lines' own standard error of the angle: what the scan pins
                    "angle_se_deg": se(m, "angle_se_deg"),
                    "radius_mm": err(m, t, "radius_mm"),
                    # the fillet fit's own standard error: what the scan pins
                    "radius_se_mm": se(m, "radius_se_mm"),
                }
            )
        else:
            out.append({"length_mm": err(m, t, "length_mm")})
    return out


def _worst(values: list[float]) -> float:
    """The largest of values, nan ones (not measured) aside; nan if none is measured."""
    finite = [v for v in values if not np.isnan(v)]
    return max(finite) if finite else float("nan")


def pattern(els: list) -> list[str]:
    """The element kinds with the bends' axes ("S", "Bh", "Bw", "T")."""
    return [e["kind"] + e.get("axis", "") for e in els]


def true_candidates(measured: list, elements: list[dict], wire: dict) -> tuple[list, list[list]]:
    """The true elements of the part (elements as bent, wire the conductor) forward, and those
    of the directions (forward, reverse) whose pattern the measured elements have."""
    from geometry.elements import reverse_elements
    from geometry.truth import true_features
    from geometry.wire import scanned_wire

    wire_mm = scanned_wire(wire)
    fwd = true_features(elements, wire_mm)["elements"]
    rev = true_features(reverse_elements(elements), wire_mm)["elements"]
    return fwd, [t for t in (fwd, rev) if pattern(t) == pattern(measured)]


def analyze_scan(path: Path, elements: list[dict], wire: dict, pose: np.ndarray | None) -> dict:
    """One scan file analyzed with the nominal wire and scored against its bent elements ->
    {"rejected": reason or None, "misread": what or None, "per_element": [...], "rms": mm}."""
    from geometry.analyze import analyze_file
    from geometry.errors import ScanError
    from geometry.truth import centerline_rms_mm
    from geometry.wire import scanned_wire

    try:
        a = analyze_file(path, wire=wire)
    except ScanError as exc:
        return {"rejected": str(exc), "misread": None, "per_element": [], "rms": float("nan")}
    gaps = {u["reason"] for e in a.elements for u in e.get("unmeasured", ())}
    fwd, candidates = true_candidates(a.elements, elements, wire)
    if not candidates:
        return {
            "rejected": None,
            "misread": f"read {''.join(pattern(a.elements))}, design {''.join(pattern(fwd))}",
            "per_element": [],
            "rms": float("nan"),
        }
    # along the design either way: the reversed truth's errors read back to front
    errs = min(
        (per_element_errors(a.elements, t)[:: 1 if t is fwd else -1] for t in candidates),
        # (the angles' standard errors left out: the same either way, they only move a tie)
        key=lambda es: sum(v for e in es for q, v in e.items() if q != "angle_se_deg"),
    )
    rms = (
        float("nan")
        if pose is None
        else centerline_rms_mm(a.centerline_mm, elements, scanned_wire(wire), pose)
    )
    return {
        "rejected": None,
        "misread": None,
        "per_element": errs,
        "rms": rms,
        "unmeasured": sorted(gaps),
    }


def synthetic_scans(cases: list[str], seeds: range, cloud: bool):
    """(case label, seed, elements, wire, writer) for each case and seed; writer(dir) -> (path,
    pose) writes the realistic profile's scan."""
    from geometry import accuracy, scanner
    from plant_fmu.scanning import scan_result

    for case in cases:
        part, wire_name = case.split(":")
        els = accuracy.CASES[PARTS[part]][0]
        wire = WIRES[wire_name]
        for seed in seeds:

            def write(tmp: Path, els=els, wire=wire, seed=seed):
                res, _ = scan_result(els, wire, seed=seed, name="realistic", point_cloud=cloud)
                path = scanner.write_scan(res, tmp / ("scan.ply" if cloud else "scan.stl"))
                return path, res.pose

            yield case, seed, els, wire, write


def reject_scans(folder: Path):
    """The same for loop scans kept with their records (`<name>.design.json`, the design file,
    and `<name>.truth.json`, the virtual cell's record of the part: true wire, the FMU's final
    angles and centerline radii, the world's scan error, the scan's seed and profile); the scan
    is `<name>.stl` beside them, or rebuilt from the record bit for bit (the virtual cell's
    scanner, its seed); no pose (no centerline RMS)."""
    from plant_fmu.cell import bent_elements, scan_bytes, scanned_elements

    for design_file in sorted(folder.glob("*.design.json")):
        name = design_file.name[: -len(".design.json")]
        path, truth_file = folder / f"{name}.stl", folder / f"{name}.truth.json"
        if not truth_file.exists():
            continue
        design = json.loads(design_file.read_text())
        record = json.loads(truth_file.read_text())[0]
        results = [
            {"final_angle_deg": a, "final_radius_mm": r}
            for a, r in zip(record["final_angle_deg"], record["final_radius_mm"])
        ]
        part = bent_elements(design["elements"], results, record["wire"])
        part = scanned_elements(part, record.get("scan_error_deg", ()))

        def scan(tmp: Path, path=path, part=part, record=record) -> tuple[Path, None]:
            if path.exists():
                return path, None
            out = tmp / path.name
            profile = record.get("scanner_profile", "realistic")
            seed = int(record["scan_seed"])
            out.write_bytes(scan_bytes(part, record["wire"], seed=seed, profile=profile))
            return out, None

        yield f"loop:{name}", 0, part, design["wire"], scan


def summarize(rows: list[dict[str, Any]]) -> None:
    """Per case: scans, rejects, misreads, worst per element (index along the design)."""
    by_case: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_case[r["case"]].append(r)
    print("\nsummary (realistic profile, independent scan generators):")
    for case, rs in by_case.items():
        rej = [r for r in rs if r["rejected"]]
        mis = [r for r in rs if r["misread"]]
        read = [r for r in rs if r["per_element"]]
        gaps = [r for r in rs if r.get("unmeasured")]
        print(
            f"  {case}: {len(rs)} scans, {len(rej)} rejected, {len(mis)} misread, "
            f"{len(gaps)} read with quantities not measured"
        )
        for r in rej + mis:
            print(f"    {r['case']} seed {r['seed']}: {r['rejected'] or r['misread']}")
        for r in gaps:
            print(f"    {r['case']} seed {r['seed']}: not measured: {'; '.join(r['unmeasured'])}")
        if not read:
            continue
        n = len(read[0]["per_element"])
        for k in range(n):
            keys = read[0]["per_element"][k].keys()
            worst = {q: _worst([r["per_element"][k][q] for r in read]) for q in keys}
            seed_at = {
                q: next((r["seed"] for r in read if r["per_element"][k][q] == worst[q]), "-")
                for q in keys
            }
            text = ", ".join(f"{q} {v:.4f} (seed {seed_at[q]})" for q, v in worst.items())
            print(f"    element {k + 1}: {text}")
        rms = [r["rms"] for r in read]
        print(f"    centerline rms: max {max(rms):.4f}, median {np.median(rms):.4f} mm")
        # the angles' errors in their own standard errors: is the reported se honest?
        bends_read = [e for r in read for e in r["per_element"] if "angle_se_deg" in e]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.array([e["angle_deg"] for e in bends_read]) / np.array(
                [e["angle_se_deg"] for e in bends_read]
            )
        z = z[np.isfinite(z)]
        if len(z):
            print(
                f"    angle error / angle_se_deg: rms {np.sqrt(np.mean(z * z)):.2f}, beyond 2 se "
                f"{np.mean(z > 2):.0%}, beyond 3 se {np.mean(z > 3):.0%} of {len(z)} bends"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=400)
    ap.add_argument("--cases", default=DEFAULT_CASES)
    ap.add_argument("--cloud", action="store_true")
    ap.add_argument("--rejects", type=Path)
    ap.add_argument("--jsonl", type=Path)
    args = ap.parse_args()
    from stamp import environment  # benchmarks/ is on sys.path as the script's folder

    print(environment(ROOT), flush=True)
    scans: list = []
    if args.cases:
        seeds = range(args.first, args.first + args.seeds)
        scans.append(synthetic_scans(args.cases.split(","), seeds, args.cloud))
    if args.rejects:
        scans.append(reject_scans(args.rejects))
    rows = []
    out = args.jsonl.open("a") if args.jsonl else None
    for source in scans:
        for case, seed, els, wire, write in source:
            with tempfile.TemporaryDirectory() as tmp:
                path, pose = write(Path(tmp))
                r = {"case": case, "seed": seed, **analyze_scan(path, els, wire, pose)}
            rows.append(r)
            worst = {
                q: _worst([e[q] for e in r["per_element"] if q in e])
                for q in ("angle_deg", "radius_mm", "length_mm")
            }
            status = r["rejected"] or r["misread"] or "ok"
            if r.get("unmeasured"):
                status += " (not measured: " + "; ".join(r["unmeasured"]) + ")"
            print(
                f"{case} seed {seed}: angle {worst['angle_deg']:.4f} radius "
                f"{worst['radius_mm']:.4f} length {worst['length_mm']:.4f} rms {r['rms']:.4f}: "
                f"{status}",
                flush=True,
            )
            if out:
                out.write(json.dumps(r) + "\n")
                out.flush()
    summarize(rows)


if __name__ == "__main__":
    main()

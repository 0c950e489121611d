"""What a bend's section coverage lets the geometry model measure (issue 9): the angle, the
radius and the adjacent straights of bends seen little, against the truth, by coverage.

    .venv/bin/python benchmarks/coverage_contract.py [--seeds 4] [--first 400]
        [--cases paper:4.50x2.36,spatial:4.50x2.36] [--levels -0.2,0,...] [--rejects DIR] [--jsonl FILE]

Scans: plant_fmu.scanning's realistic profile (independent scan generators; mesh, the nominal
wire given, as the daemon does), and --rejects DIR the loop's kept records (rebuilt bit for bit,
benchmarks/geometry_sweep.py). Each sweep scan is read whole and then with one bend seen less:
the surface samples on that bend's true arc (the design's centerline moved by the scan's pose)
whose outward direction from the true centerline, along a direction across the wire (toward
the bend's center, or along its axis), is below a level are dropped (level -1 keeps them all,
+1 drops them all): the bend's section is then seen over a share of its contour that falls with
the level. The coverage contract's thresholds are off for these reads
(analyze_points(contract=False): no quantity nulled, no straight's line checked): every bend is scored
with the section coverage the analysis gives it. Truth: the design the part was swept with.

Prints one line per read bend (coverage, |angle error|, |radius error|, worst adjacent straight)
and, per coverage bin, the count and the worst angle, radius and straight errors: where the angle
would stop holding ANGLE_BOUND_DEG would be the angle's minimum coverage (it holds down to 0 %).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from geometry_sweep import PARTS as SWEEP_PARTS  # noqa: E402
from geometry_sweep import (  # noqa: E402
    WIRES,
    pattern,
    per_element_errors,
    reject_scans,
    true_candidates,
)

#: the sweep's parts and a U (one 180 deg bend: its legs parallel, its plane the arc's)
PARTS = {**SWEEP_PARTS, "u": "u_180"}

#: the angle bound the loop needs (geometry.accuracy.BOUNDS)
ANGLE_BOUND_DEG = 0.05
#: the levels (the outward direction's component below which a sample is dropped) the bends are
#: thinned at: their sections seen over less and less of the contour (a bend not seen at all,
#: or over most of its contour, splits the scan in two parts: rejected so)
DEFAULT_LEVELS = "-0.2,0,0.2,0.4,0.7"
#: coverage bins (share of the section's contour seen)
BINS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.6, 1.01)


def scored_bends(
    points: np.ndarray, elements: list, wire: dict, name: str, pose: np.ndarray | None = None
) -> dict[str, Any]:
    """Analyze surface samples (m, 3) mm with the coverage contract off and score each bend
    against the design elements, along the design (with the scan's pose (4, 4): the direction
    whose first leg starts where the measured centerline does; else the one of the smaller
    angle errors, which a symmetric part leaves open) -> {"rejected": reason or None,
    "misread": ... or None, "bends": [{"k", "coverage", "angle_deg", "radius_mm",
    "straight_mm"}, ...]}."""
    from geometry import analyze
    from geometry.errors import ScanError
    from geometry.truth import true_features
    from geometry.wire import scanned_wire

    try:
        a = analyze.analyze_points(points, name=name, wire=wire, contract=False)
    except ScanError as exc:
        return {"rejected": str(exc), "misread": None, "bends": []}
    fwd, candidates = true_candidates(a.elements, elements, wire)
    if not candidates:
        misread = f"read {''.join(pattern(a.elements))}, design {''.join(pattern(fwd))}"
        return {"rejected": None, "misread": misread, "bends": []}
    # along the design either way: the reversed truth's errors read back to front
    ways = [(t is fwd, per_element_errors(a.elements, t)) for t in candidates]
    if pose is not None:
        start = true_features(elements, scanned_wire(wire))["centerline_mm"][0]
        start = np.asarray(pose, float)[:3, :3] @ start + np.asarray(pose, float)[:3, 3]
        ends = np.linalg.norm(a.centerline_mm[[0, -1]] - start, axis=1)
        ways = [w for w in ways if w[0] == (ends[0] < ends[1])] or ways
    forward, errs = min(ways, key=lambda w: sum(e.get("angle_deg", 0.0) for e in w[1]))
    measured = a.elements if forward else a.elements[::-1]
    errs = errs if forward else errs[::-1]
    out, k = [], 0
    for i, (m, e) in enumerate(zip(measured, errs)):
        if m["kind"] != "B":
            continue
        k += 1
        straights = [errs[j]["length_mm"] for j in (i - 1, i + 1) if "length_mm" in errs[j]]
        out.append(
            {
                "k": k,
                "coverage": float(m.get("section_coverage", float("nan"))),
                "angle_deg": e["angle_deg"],
                "radius_mm": e["radius_mm"],
                "straight_mm": max(straights, default=float("nan")),
            }
        )
    return {"rejected": None, "misread": None, "bends": out}


def thinned(
    points: np.ndarray,
    elements: list,
    wire: dict,
    pose: np.ndarray,
    bend: int,
    level: float,
    across: str,
) -> np.ndarray:
    """The samples (m, 3) mm without those on the arc of bend ``bend`` (0-based, along the
    design) whose outward direction from the true centerline has a component below ``level``
    along ``across`` ("inner": toward the bend's center, "side": along its rotation axis)."""
    from scipy.spatial import cKDTree

    from geometry.sweep import centerline
    from geometry.wire import scanned_wire

    cl = centerline(elements, scanned_wire(wire), step_mm=0.05)
    rot, shift = np.asarray(pose, float)[:3, :3], np.asarray(pose, float)[:3, 3]
    line = cl.points_mm @ rot.T + shift
    info = cl.bends[bend]
    on_arc = cl.element_index == info["element_index"]
    _, idx = cKDTree(line).query(points, k=1)
    radial = points - line[idx]
    radial -= np.sum(radial * (cl.tangents[idx] @ rot.T), 1, keepdims=True) * (
        cl.tangents[idx] @ rot.T
    )
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
    if across == "inner":
        center = np.asarray(info["center_mm"], float) @ rot.T + shift
        toward = center - line[idx]
        toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-9)
    else:
        toward = np.broadcast_to(np.asarray(info["b"], float) @ rot.T, points.shape)
    drop = on_arc[idx] & (np.sum(radial * toward, 1) < level)
    return points[~drop]


def sweep_reads(cases: list[str], seeds: range, levels: list[float]) -> Iterator[dict]:
    """Each case and seed: the scan read whole, then each bend thinned at each level, both
    directions across the wire."""
    from geometry import accuracy, io, scanner
    from plant_fmu.scanning import scan_result

    for case in cases:
        part, wire_name = case.split(":")
        els, wire = accuracy.CASES[PARTS[part]][0], WIRES[wire_name]
        for seed in seeds:
            res, _ = scan_result(els, wire, seed=seed, name="realistic")
            with tempfile.TemporaryDirectory() as tmp:
                path = scanner.write_scan(res, Path(tmp) / "scan.stl")
                points = io.load_scan(path).points_mm
            whole = scored_bends(points, els, wire, "scan.stl", res.pose)
            yield {"case": case, "seed": seed, "thinned": None, **whole}
            n_bends = sum(e["kind"] == "B" for e in els)
            for bend in range(n_bends):
                for across, level in ((a, v) for a in ("inner", "side") for v in levels):
                    pts = thinned(points, els, wire, res.pose, bend, level, across)
                    r = scored_bends(pts, els, wire, "scan.stl", res.pose)
                    r["bends"] = [b for b in r["bends"] if b["k"] == bend + 1]
                    thin = f"bend {bend + 1} {across} {level:+.2f}"
                    yield {"case": case, "seed": seed, "thinned": thin, **r}


def record_reads(folder: Path) -> Iterator[dict]:
    """The loop's kept records (geometry_sweep.reject_scans), read with the thresholds off."""
    from geometry import io

    for case, seed, part, wire, scan in reject_scans(folder):
        with tempfile.TemporaryDirectory() as tmp:
            path, _ = scan(Path(tmp))
            points = io.load_scan(path).points_mm
        yield {
            "case": case,
            "seed": seed,
            "thinned": None,
            **scored_bends(points, part, wire, path.name),
        }


def summarize(rows: list[dict]) -> None:
    """Per coverage bin: bends read, the worst angle, radius and adjacent straight errors, and
    how many bends hold the angle bound."""
    bends = [b for r in rows for b in r["bends"] if np.isfinite(b["coverage"])]
    print("\nby the bend's section coverage (independent scan generators; thresholds off):")
    print(
        f"  {'coverage':>12} {'bends':>6} {'angle max':>10} {'over':>5} {'radius max':>11} "
        f"{'straight max':>13}"
    )
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        sel = [b for b in bends if lo <= b["coverage"] < hi]
        if not sel:
            continue
        ang = max(b["angle_deg"] for b in sel)
        over = sum(b["angle_deg"] > ANGLE_BOUND_DEG for b in sel)
        rad = max(b["radius_mm"] for b in sel)
        st = np.nanmax([b["straight_mm"] for b in sel])
        print(
            f"  {100 * lo:4.0f}-{100 * min(hi, 1):3.0f} % {len(sel):6d} {ang:10.4f} {over:5d} "
            f"{rad:11.3f} {st:13.3f}"
        )
    over = sorted((b["coverage"] for b in bends if b["angle_deg"] > ANGLE_BOUND_DEG), reverse=True)
    print(
        f"  angle over {ANGLE_BOUND_DEG} deg at coverage: "
        + (", ".join(f"{100 * c:.1f} %" for c in over[:10]) or "none")
    )
    rej = [r for r in rows if r["rejected"]]
    mis = [r for r in rows if r["misread"]]
    print(f"  reads rejected {len(rej)}, misread {len(mis)} of {len(rows)}")
    for r in rej + mis:
        print(
            f"    {r['case']} seed {r['seed']} {r['thinned'] or ''}: {r['rejected'] or r['misread']}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--first", type=int, default=400)
    ap.add_argument("--cases", default="paper:4.50x2.36,spatial:4.50x2.36")
    ap.add_argument("--levels", default=DEFAULT_LEVELS)
    ap.add_argument("--rejects", type=Path)
    ap.add_argument("--jsonl", type=Path)
    args = ap.parse_args()
    sources: list[Iterator[dict]] = []
    if args.rejects:
        sources.append(record_reads(args.rejects))
    if args.cases:
        seeds = range(args.first, args.first + args.seeds)
        levels = [float(v) for v in args.levels.split(",")]
        sources.append(sweep_reads(args.cases.split(","), seeds, levels))
    rows = [r for source in sources for r in source if _shown(r, args.jsonl)]
    summarize(rows)


def _shown(r: dict, jsonl: Path | None) -> bool:
    """Print one read's line (and append its row to jsonl); True."""
    text = "; ".join(
        f"bend {b['k']} {100 * b['coverage']:.1f} %: angle {b['angle_deg']:.4f} radius "
        f"{b['radius_mm']:.3f} straight {b['straight_mm']:.3f}"
        for b in r["bends"]
    )
    status = r["rejected"] or r["misread"] or ""
    print(f"{r['case']} seed {r['seed']} {r['thinned'] or 'whole'}: {text} {status}", flush=True)
    if jsonl is not None:
        with jsonl.open("a") as out:
            out.write(json.dumps(r) + "\n")
    return True


if __name__ == "__main__":
    main()

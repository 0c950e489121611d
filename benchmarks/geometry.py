"""Benchmark of the geometry model (issue 9): accuracy per scan artifact and combined, CAD
tessellations, speed on a 170k-triangle mesh and a 1 M-point cloud, and the readers' memory.

    .venv/bin/python benchmarks/geometry.py [--seeds 3] [--repeat 5]
        [--only realistic,accuracy,cad,speed,memory]

Accuracy: the paper's part and the 3-D part (samples/designs/spatial_4bend.json), mesh (binary
STL, 120k triangles) and cloud (binary PLY, 300k points before the views), each artifact of
geometry.artifacts alone and the issue's combination (keystone nu 0.5 + one-sided + stripped ends
+ noise 0.01 mm + holes), all with noise 0.01 mm, 6 holes, partial end faces, random poses;
analyzed with the design's nominal wire, as the daemon does. Truth: the design and the deformed
polygon the part was swept with (geometry.deformed_wire), never the section model. A row gives
the worst error over its seeds.

Realistic: scans of the virtual cell's realistic scanner profile (plant_fmu.scanning: the FE
keystone relation, stripped ends, three views from above, seams, spikes), the README's figures.

Speed and memory: each file is read and analyzed in a fresh child process (its peak RSS is the
analysis alone); best of --repeat after one warm-up, wall and CPU seconds (the machine is shared:
CPU time is the steadier figure).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEYS = ("angle_deg", "radius_mm", "length_mm", "centerline_rms_mm", "width_mm", "wire_err_mm")
#: how many inner and outer widths a scan did not measure (None: its side not seen), summed
UNMEASURED = "widths_unmeasured"


def _worst(rows: list[dict]) -> dict:
    out = {"ok": all(r["ok"] for r in rows), "failed": [f for r in rows for f in r["failed"]]}
    for k in KEYS:
        vals = [r[k] for r in rows if not np.isnan(r[k])]
        out[k] = max(vals) if vals else float("nan")
    out["cpu_s"] = max(r["cpu_s"] for r in rows)
    out[UNMEASURED] = sum(r[UNMEASURED] for r in rows)
    return out


def score(case: str, artifact: str, cloud: bool, seed: int) -> dict:
    """One synthetic scan of geometry.artifacts through a file, analyzed, scored."""
    from geometry import accuracy, artifacts

    els, wire = accuracy.CASES[case]
    s = artifacts.make_scan(els, wire, artifacts.ARTIFACTS[artifact], seed=seed, point_cloud=cloud)
    return score_scan(s.result, s.deformation, els, wire, cloud)


def score_realistic(case: str, cloud: bool, seed: int) -> dict:
    """One scan of the virtual cell's realistic scanner profile (plant_fmu.scanning: the FE
    keystone relation, stripped ends, three views from above, seams, spikes, noise, holes)."""
    from geometry import accuracy
    from plant_fmu.scanning import scan_result

    els, wire = accuracy.CASES[case]
    result, deformation = scan_result(els, wire, seed=seed, name="realistic", point_cloud=cloud)
    return score_scan(result, deformation, els, wire, cloud)


def score_scan(result, deformation, els: list, wire: dict, cloud: bool) -> dict:
    """A scan written to a file (binary STL or PLY), analyzed with the nominal wire, scored
    against the design and the deformation it was bent with."""
    from geometry import accuracy, scanner
    from geometry.analyze import analyze_file
    from geometry.deformed_wire import Deformation, bend_section_truth
    from geometry.errors import ScanError
    from geometry.truth import compare
    from geometry.wire import scanned_wire

    with tempfile.TemporaryDirectory() as tmp:
        path = scanner.write_scan(result, Path(tmp) / ("scan.ply" if cloud else "scan.stl"))
        t = time.process_time()
        try:
            a = analyze_file(path, wire=wire)
        except ScanError as exc:
            return {
                "ok": False,
                "failed": [f"rejected: {exc}"],
                "cpu_s": 0.0,
                UNMEASURED: 0,
                **dict.fromkeys(KEYS, float("nan")),
            }
        cpu = time.process_time() - t
    truth = bend_section_truth(els, scanned_wire(wire), deformation or Deformation())
    e = compare(a, els, wire, result.pose, truth)
    failed = accuracy.within_bounds(e)
    return {
        "ok": not failed,
        "failed": failed,
        "cpu_s": cpu,
        UNMEASURED: int(e.get(UNMEASURED, 0)),
        **{k: e.get(k, float("nan")) for k in KEYS},
    }


HEAD = ("case", "artifact", "input", "angle", "radius", "length", "cl_rms", "width", "wire")
HEAD += ("w unmeas",)


def _row(case: str, label: str, cloud: bool, w: dict, worst: dict) -> None:
    for k in KEYS:
        if not np.isnan(w[k]):
            worst[k] = max(worst.get(k, 0.0), w[k])
    vals = [case[:10], label, "cloud" if cloud else "mesh"]
    vals += [f"{w[k]:.4f}" for k in KEYS] + [w[UNMEASURED], f"{w['cpu_s']:.2f}"]
    vals.append("yes" if w["ok"] else "; ".join(w["failed"])[:60])
    print("  " + " ".join(f"{v:>10}" for v in vals), flush=True)


def _table(title: str, rows) -> None:
    """Print title, a header and one row per (case, label, cloud, scores of its seeds)."""
    print(title)
    print("  " + " ".join(f"{h:>10}" for h in (*HEAD, "cpu s", "ok")))
    worst: dict[str, float] = {}
    unmeasured = 0
    for case, label, cloud, scores in rows:
        w = _worst(scores())
        _row(case, label, cloud, w, worst)
        unmeasured += w[UNMEASURED]
    print("  worst: " + ", ".join(f"{k} {v:.4f}" for k, v in worst.items()))
    print(f"  widths not measured (None, not scored; why: the bends' unmeasured): {unmeasured}")


def realistic_table(seeds: int) -> None:
    from geometry import accuracy

    _table(
        f"accuracy on the virtual cell's realistic scanner profile (worst over {seeds} seeds; "
        f"random pose; nominal wire given); bounds: {accuracy.BOUNDS}",
        [
            (case, "realistic", cloud,
             lambda c=case, p=cloud: [score_realistic(c, p, 200 + k) for k in range(seeds)])
            for case in ("paper_3x60", "spatial_4bend") for cloud in (False, True)
        ],
    )  # fmt: skip


def accuracy_table(seeds: int) -> None:
    from geometry import accuracy, artifacts

    _table(
        f"accuracy (worst over {seeds} seeds; noise 0.01 mm, 6 holes, partial end faces, random "
        f"pose; nominal wire given); bounds: {accuracy.BOUNDS}",
        [
            (case, art, cloud,
             lambda c=case, a=art, p=cloud: [score(c, a, p, 100 + k) for k in range(seeds)])
            for case in ("paper_3x60", "spatial_4bend") for art in artifacts.ARTIFACTS
            for cloud in (False, True)
        ],
    )  # fmt: skip


def cad_table() -> None:
    """CAD tessellations of both parts: bend facets x fillet facets -> errors vs the design."""
    from geometry import accuracy, scanner, sweep
    from geometry.analyze import analyze_file
    from geometry.scanner import ScanResult
    from geometry.truth import compare
    from geometry.wire import scanned_wire

    print("CAD STL (vertices on the exact surface, no noise), bound 0.01 deg and 0.02 mm:")
    head = ("case", "bend", "fillet", "faces", "angle", "radius", "length", "cl_rms")
    print("  " + " ".join(f"{h:>8}" for h in head))
    for case in ("paper_3x60", "spatial_4bend"):
        els, wire = accuracy.CASES[case]
        for bend_seg, fillet_seg in ((8, 4), (12, 6), (24, 8)):
            mesh = sweep.cad_mesh(els, scanned_wire(wire), bend_seg, fillet_seg)
            with tempfile.TemporaryDirectory() as tmp:
                res = ScanResult(mesh, None, None, np.eye(4), 0)
                a = analyze_file(scanner.write_scan(res, Path(tmp) / "cad.stl"))
            e = compare(a, els, wire, None)
            vals = [case[:8], bend_seg, fillet_seg, len(mesh.faces)]
            vals += [
                f"{e[k]:.4f}" for k in ("angle_deg", "radius_mm", "length_mm", "centerline_rms_mm")
            ]
            print("  " + " ".join(f"{v:>8}" for v in vals))


def child(path: str, repeat: int, wire: str) -> None:
    """In the child: imports, a warm-up, best of repeat analyses; JSON on stdout."""
    t0 = time.perf_counter()
    from geometry.analyze import analyze_file

    t_import = time.perf_counter() - t0
    runs = []
    for _ in range(repeat + 1):
        w, c = time.perf_counter(), time.process_time()
        a = analyze_file(path, wire=json.loads(wire))
        runs.append((time.perf_counter() - w, time.process_time() - c, a.stage_seconds))
    best = min(runs[1:], key=lambda r: r[1])
    print(
        json.dumps(
            {
                "import_s": t_import,
                "first_s": runs[0][0],
                "wall_s": min(r[0] for r in runs[1:]),
                "cpu_s": best[1],
                "stages": best[2],
                # VmHWM, not ru_maxrss: that one keeps the parent's peak across the exec
                "peak_rss_mb": _vm_hwm_kb() / 1024.0,
                "n_points": int(len(a.points)),
                "elements": len(a.elements),
            }
        )
    )


def _vm_hwm_kb() -> int:
    with open("/proc/self/status") as fh:
        return int(next(line for line in fh if line.startswith("VmHWM:")).split()[1])


def _run_child(path: Path, repeat: int, wire: dict) -> dict:
    out = subprocess.run(
        [
            sys.executable,
            __file__,
            "--child",
            str(path),
            "--repeat",
            str(repeat),
            "--wire",
            json.dumps(wire),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def speed(repeat: int) -> None:
    from geometry import accuracy, artifacts, scanner

    els, wire = accuracy.CASES["spatial_4bend"]
    art = artifacts.ARTIFACTS["combined"]
    with tempfile.TemporaryDirectory() as tmp:
        # the views keep about half the faces: 330k swept, 170k in the file
        mesh = artifacts.make_scan(els, wire, art, seed=8, triangles=330_000)
        stl = scanner.write_scan(mesh.result, Path(tmp) / "spatial.stl")
        cloud = artifacts.make_scan(els, wire, art, seed=8, point_cloud=True, n_points=1_000_000)
        ply = scanner.write_scan(cloud.result, Path(tmp) / "spatial.ply")
        for label, path, n in (
            ("mesh, binary STL", stl, f"{len(mesh.result.mesh.faces)} triangles"),
            ("cloud, binary PLY", ply, f"{len(cloud.result.points)} points"),
        ):
            r = _run_child(path, repeat, wire)
            print(
                f"speed: 3-D part, combined artifacts, {label}, {n} ({path.stat().st_size / 1e6:.0f} MB), "
                f"{r['n_points']} samples, {r['elements']} elements"
            )
            print(
                f"  best of {repeat}: wall {r['wall_s']:.3f} s, CPU {r['cpu_s']:.3f} s (first "
                f"{r['first_s']:.3f} s; imports {r['import_s']:.2f} s once per process); peak RSS "
                f"{r['peak_rss_mb']:.0f} MB"
            )
            print("    " + "  ".join(f"{k} {v:.3f}" for k, v in r["stages"].items()))


def memory() -> None:
    """Peak memory of load_scan per MB of file, per format: a 500 MB binary STL (the daemon's
    default max_scan_mb; bound: about 1 GB), ~100 MB clouds."""
    print(
        "readers: load_scan's peak of allocated memory (tracemalloc: arrays, copies) and of RSS "
        "(which counts the mapped file's pages read, page cache), per MB of file"
    )
    code = (
        "import sys, time, tracemalloc; from geometry import io; import numpy\n"
        "def kb(key):\n"
        "    return int(next(l for l in open('/proc/self/status') if l.startswith(key)).split()[1])\n"
        "io.load_scan(sys.argv[1])\n"  # warm: imports and first-call costs
        "base = kb('VmRSS:'); open('/proc/self/clear_refs', 'w').write('5')\n"
        "t = time.perf_counter(); c = time.process_time(); s = io.load_scan(sys.argv[1])\n"
        "w, cpu = time.perf_counter() - t, time.process_time() - c\n"
        "rss = (kb('VmHWM:') - base) / 1024.0\n"
        "tracemalloc.start(); io.load_scan(sys.argv[1]); heap = tracemalloc.get_traced_memory()[1]\n"
        "print(heap / 2**20, rss, w, cpu, len(s.points_mm))"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name, path in _big_files(Path(tmp)):
            out = subprocess.run(
                [sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True
            ).stdout.split()
            size = path.stat().st_size / 2**20
            heap, rss = float(out[0]), float(out[1])
            print(
                f"  {name:<32} {size:5.0f} MB: allocated {heap:5.0f} MB ({heap / size:.2f} per MB), "
                f"RSS +{rss:4.0f} MB ({rss / size:.2f} per MB), {float(out[2]):.2f} s wall, "
                f"{float(out[3]):.2f} s CPU, {out[4]} samples"
            )


def _big_files(tmp: Path):
    """Big files of each format, the 3-D part's scan repeated side by side (the content of a
    scan; what is measured is the reading)."""
    from geometry import accuracy, scanner, sweep
    from geometry.wire import scanned_wire

    els, wire = accuracy.CASES["spatial_4bend"]
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), target_triangles=200_000)
    res = scanner.scan(mesh, seed=1, sigma_mm=0.01, holes=0)
    one = np.frombuffer(scanner.to_bytes(res, "stl")[84:], dtype=np.uint8).reshape(-1, 50)
    copies = -(-10_000_000 // len(one))  # a 500 MB binary STL, the daemon's default limit
    stl = tmp / "big.stl"
    with open(stl, "wb") as fh:
        fh.write(b"\0" * 80 + np.uint32(copies * len(one)).tobytes())
        rec = one.copy().view([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        for k in range(copies):
            moved = rec.copy()
            moved["v"] += np.float32(200.0 * k)
            fh.write(moved.tobytes())
    yield f"binary STL ({copies * len(one) / 1e6:.1f} M triangles)", stl
    cloud = scanner.scan(mesh, seed=1, sigma_mm=0.01, point_cloud=True, n_points=4_000_000)
    ply = tmp / "big.ply"
    ply.write_bytes(scanner.to_bytes(cloud, "ply"))
    yield "binary PLY cloud (4 M points)", ply
    xyz = tmp / "big.xyz"
    xyz.write_bytes(
        scanner.to_bytes(
            scanner.ScanResult(None, cloud.points[:3_000_000], None, np.eye(4), 0), "xyz"
        )
    )
    yield "XYZ text cloud (3 M points)", xyz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", default="realistic,accuracy,cad,speed,memory")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--wire", default="null", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.repeat, args.wire)
        return
    from stamp import environment  # benchmarks/ is on sys.path as the script's folder

    print(environment(ROOT), flush=True)
    parts = args.only.split(",")
    if "speed" in parts:
        speed(args.repeat)
    if "memory" in parts:
        memory()
    if "cad" in parts:
        cad_table()
    if "realistic" in parts:
        realistic_table(args.seeds)
    if "accuracy" in parts:
        accuracy_table(args.seeds)


if __name__ == "__main__":
    main()

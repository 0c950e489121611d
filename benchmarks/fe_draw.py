"""What the ends of a bend add: 2-D rotary draw with die contact (CalculiX) vs the FMU's free length.

    nice -n 10 .venv/bin/python benchmarks/fe_draw.py [--workers 2] [--out DIR]

Per point (reference wire, die radius, angle, bend axis) three independent solutions:

* the 2-D rotary draw with die contact (models.fe.draw2d: clamp, die, wiper, pressure die, then
  unloading), plane strain: its springback against the die angle; per die, at two or three
  angles, the line springback = slope * theta + intercept, whose slope is the arc's share and
  whose intercept is what the ends add, as a free length L_fe = intercept / (slope / rho) (the
  FMU's own form: springback = theta rho kb + L kb);
* the 3-D pure bend (models.fe.bend): the arc springback of the real section;
* the FMU (ideal machine) at free lengths 0, 0.25, 0.5 and 1.0 mm.

The FE estimate of the drawn bend's springback is the 3-D arc springback times
(1 + L_fe / (rho theta)); ``L_fmu`` is the FMU free length that gives it. The draws run
through models.executor, one stored result per sample in --out (a restart skips what is done).
Prints the table and a summary, writes models/fe/data/fe_draw.csv and benchmarks/fe_draw.png.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DATA = REPO / "models" / "fe" / "data"
FREE_LENGTHS_MM = (0.0, 0.25, 0.5, 1.0)
WIRE = {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7}
MATERIAL = {"youngs_modulus_gpa": 88.0, "swift_k_mpa": 441.0}
#: the draw's mesh: C3D8I slab, 0.3 mm elements, 8 across; the guide 0.02 mm clear
DRAW = {"element": "C3D8I", "element_mm": 0.3, "across_elements": 8, "gap_mm": 0.02}


def samples() -> list[dict]:
    """What converges (the load stops at 86 to 96 % of a 30 deg draw at R 4, 47 % at R 8: at
    about 2.3 to 2.7 mm of wire drawn onto the die, see README). Per die two or three angles, so
    that the springback's line in the angle gives the arc's share (slope) and the ends' (the
    intercept): height direction R 4 mm (10, 15, 20 deg) and R 8 mm (8, 12 deg), width
    direction R 4 mm (10, 15 deg), and R 4 mm without the guide's clearance (15, 20 deg)."""
    out = []
    for axis, radius, angles, gap in (
        ("h", 4.0, (10.0, 15.0, 20.0), DRAW["gap_mm"]),
        ("h", 8.0, (8.0, 12.0), DRAW["gap_mm"]),
        ("w", 4.0, (10.0, 15.0), DRAW["gap_mm"]),
        ("h", 4.0, (15.0, 20.0), 0.0),
    ):
        for angle in angles:
            sid = f"{axis}-R{radius:g}-{angle:g}" + (
                "" if gap == DRAW["gap_mm"] else f"-gap{gap:g}"
            )
            out.append(_sample(sid, axis, radius, angle, gap_mm=gap))
    return out


def _sample(sid: str, axis: str, radius: float, angle: float, **draw) -> dict:
    return {
        "id": sid,
        **WIRE,
        **MATERIAL,
        "axis": axis,
        "die_radius_mm": radius,
        "bend_deg": angle,
        **{**DRAW, **draw},
    }


def fmu_springbacks(points: list[dict]) -> dict[str, list[float]]:
    """FMU springback (ideal machine) per point at each of FREE_LENGTHS_MM."""
    from plant_fmu.driver import Bender

    out = {}
    with Bender() as bender:
        bender.set_wire(**WIRE, coating_mm=0.1, **MATERIAL, swift_eps0=0.002, swift_n=0.33)
        for s in points:
            op = {"bend_deg": s["bend_deg"], "die_radius_mm": s["die_radius_mm"], "axis": s["axis"]}
            row = []
            for free in FREE_LENGTHS_MM:
                bender.set_machine(True, free_length_mm=free)
                row.append(bender.bend_part([op])[0]["springback_deg"])
            out[s["id"]] = row
    return out


def pure_arcs(points: list[dict]) -> dict[str, float]:
    """3-D pure-bend arc springback per point (models.fe.bend, default mesh)."""
    from models.fe.bend import Wire, pure_bend

    wire = Wire(**WIRE, **MATERIAL)
    cache: dict[tuple, float] = {}
    out = {}
    for s in points:
        key = (s["axis"], s["die_radius_mm"], s["bend_deg"])
        if key not in cache:
            cache[key] = pure_bend(wire, s["die_radius_mm"], s["bend_deg"], s["axis"])[
                "springback_deg"
            ]
        out[s["id"]] = cache[key]
    return out


def lines_in_angle(points: list[dict], draws: dict) -> dict[tuple, dict]:
    """Per die (axis, radius, gap) the 2-D draw's springback as a line in the angle: slope (the
    arc's share, deg per deg), intercept (deg, what the ends add) and L_fe = intercept / the
    recovered curvature (the FMU's own form: springback = theta rho kb + L kb)."""
    import math

    import numpy as np

    from models.fe.bend import Wire, bend_geometry

    groups: dict[tuple, list] = {}
    for s in points:
        if s["id"] in draws:
            groups.setdefault((s["axis"], s["die_radius_mm"], s["gap_mm"]), []).append(s)
    out = {}
    for key, sel in groups.items():
        if len(sel) < 2:
            continue
        sel = sorted(sel, key=lambda s: s["bend_deg"])
        theta = np.array([s["bend_deg"] for s in sel])
        sb = np.array([draws[s["id"]]["springback_deg"] for s in sel])
        slope, intercept = np.polyfit(theta, sb, 1)
        rho = bend_geometry(Wire(**WIRE), key[1], key[0])[2]
        pairs = [  # the free length from neighbouring angles: how it moves as the arc grows
            math.radians(sb[i] - theta[i] * (sb[i + 1] - sb[i]) / (theta[i + 1] - theta[i]))
            * rho
            / ((sb[i + 1] - sb[i]) / (theta[i + 1] - theta[i]))
            for i in range(len(sel) - 1)
        ]
        out[key] = {
            "pairs_mm": pairs,
            "slope": float(slope),
            "intercept_deg": float(intercept),
            "free_length_fe_mm": math.radians(intercept) * rho / slope,
            "rho_mm": rho,
            "line_residual_deg": float(np.abs(sb - (slope * theta + intercept)).max()),
        }
    return out


def table(points: list[dict], draws: dict, arcs: dict, fmu: dict) -> list[dict]:
    import math

    lines = lines_in_angle(points, draws)
    rows = []
    for s in points:
        d, line = draws.get(s["id"]), lines.get((s["axis"], s["die_radius_mm"], s["gap_mm"]))
        if d is None or line is None:
            continue
        sb = fmu[s["id"]]
        slope = (sb[-1] - sb[0]) / FREE_LENGTHS_MM[-1]  # FMU deg per mm of free length
        arc_mm = line["rho_mm"] * math.radians(s["bend_deg"])
        estimate = arcs[s["id"]] * (1.0 + line["free_length_fe_mm"] / arc_mm)
        rows.append(
            {
                "id": s["id"],
                "axis": s["axis"],
                "die_radius_mm": s["die_radius_mm"],
                "bend_deg": s["bend_deg"],
                "gap_mm": s["gap_mm"],
                "draw_springback_deg": d["springback_deg"],
                "loaded_angle_deg": d["loaded_angle_deg"],
                "line_slope": line["slope"],
                "line_intercept_deg": line["intercept_deg"],
                "line_residual_deg": line["line_residual_deg"],
                "free_length_fe_mm": line["free_length_fe_mm"],
                "free_length_pairs_mm": " ".join(f"{v:.2f}" for v in line["pairs_mm"]),
                "pure_arc_springback_deg": arcs[s["id"]],
                "fe_estimate_deg": estimate,
                **{f"fmu_L{free:g}_deg": v for free, v in zip(FREE_LENGTHS_MM, sb)},
                "fmu_L0.5_vs_fe_pct": 100 * (sb[2] / estimate - 1),
                "free_length_fmu_mm": (estimate - sb[0]) / slope,
                "draw_run_s": d["run_s"],
            }
        )
    return rows


def report(rows: list[dict]) -> None:
    head = " ".join(f"{'L' + format(v, 'g'):>6}" for v in FREE_LENGTHS_MM)
    print(
        f"{'point':<16} {'draw':>6} {'loaded':>7} {'slope':>7} {'icpt':>6} {'L_fe':>6} "
        f"{'3D arc':>6} {'FE est':>6} {head} {'L_fmu':>6} {'s':>4}"
    )
    for r in rows:
        fmu = " ".join(f"{r[f'fmu_L{v:g}_deg']:6.3f}" for v in FREE_LENGTHS_MM)
        print(
            f"{r['id']:<16} {r['draw_springback_deg']:6.3f} {r['loaded_angle_deg']:7.3f} "
            f"{r['line_slope']:7.4f} {r['line_intercept_deg']:+6.3f} "
            f"{r['free_length_fe_mm']:6.3f} {r['pure_arc_springback_deg']:6.3f} "
            f"{r['fe_estimate_deg']:6.3f} {fmu} {r['free_length_fmu_mm']:6.3f} "
            f"{r['draw_run_s']:4.0f}"
        )
    seen = {}
    for r in rows:
        seen[(r["axis"], r["die_radius_mm"], r["gap_mm"])] = r
    for (axis, radius, gap), r in seen.items():
        print(
            f"die {axis} R {radius:g} guide gap {gap:g} mm: springback = {r['line_slope']:.4f} "
            f"theta {r['line_intercept_deg']:+.3f} deg (line residual "
            f"{r['line_residual_deg']:.3f}), ends as a free length {r['free_length_fe_mm']:.2f} mm"
            f" (from neighbouring angles: {r['free_length_pairs_mm']} mm)"
        )
    main = [r for r in rows if r["gap_mm"] == DRAW["gap_mm"]]
    err = [r["fmu_L0.5_vs_fe_pct"] for r in main]
    fit = [r["free_length_fmu_mm"] for r in main]
    print(
        f"FMU as shipped (0.5 mm) vs the FE estimate: {min(err):+.1f} to {max(err):+.1f} %; "
        f"the FMU free length that matches: {min(fit):.2f} to {max(fit):.2f} mm"
    )


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5))
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["axis"], r["die_radius_mm"], r["gap_mm"]), []).append(r)
    for i, ((axis, radius, gap), sel) in enumerate(groups.items()):
        colour = f"C{i}"
        ang = np.array([r["bend_deg"] for r in sel])
        label = f"{axis} R {radius:g}, gap {gap:g}"
        a.plot(ang, [r["draw_springback_deg"] for r in sel], "o", color=colour, label=label)
        t = np.linspace(0, ang.max() * 1.1, 20)
        a.plot(t, sel[0]["line_slope"] * t + sel[0]["line_intercept_deg"], "-", color=colour)
        a.plot(t, sel[0]["line_slope"] * t, ":", color=colour, lw=0.8)
        b.bar(i, sel[0]["free_length_fe_mm"], color=colour, alpha=0.8)
        b.plot([i] * len(sel), [r["free_length_fmu_mm"] for r in sel], "kD", ms=4)
    a.axhline(0, color="k", lw=0.5)
    a.set_xlabel("bend angle (die), deg")
    a.set_ylabel("springback, deg (2-D draw, plane strain)")
    a.set_title("drawn bend: line in the angle (dotted: the arc alone)")
    a.legend(fontsize=7)
    b.axhline(0.5, color="r", lw=1, label="FMU as shipped, 0.5 mm")
    b.set_xticks(range(len(groups)))
    b.set_xticklabels([f"{k[0]} R{k[1]:g}\ngap {k[2]:g}" for k in groups], fontsize=7)
    b.set_ylabel("free length, mm")
    b.set_title("the ends as a free length: bars FE, diamonds FMU match")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    from fe_compare import write_csv

    from models.executor import read_results, run_doe
    from models.fe.doe import DrawTask

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "fe_draw"))
    args = ap.parse_args(argv)
    points = samples()
    rep = run_doe(DrawTask(), points, Path(args.out), workers=args.workers, desc="FE draw")
    print(rep.summary())
    for sid, err in rep.failed.items():
        print(f"  FAILED {sid}: {err}")
    draws = read_results(Path(args.out))
    rows = table(points, draws, pure_arcs(points), fmu_springbacks(points))
    report(rows)
    write_csv(DATA / "fe_draw.csv", rows)
    plot(rows, REPO / "benchmarks" / "fe_draw.png")
    print(f"wrote {DATA / 'fe_draw.csv'} and benchmarks/fe_draw.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What the ends of a bend add: 2-D rotary draw with die contact (CalculiX) vs the FMU's free length.

    nice -n 10 .venv/bin/python benchmarks/fe_draw.py [--workers 2] [--out DIR] [--stored]
        [--only ID,...]

Per point (reference wire, die radius, angle, bend axis) two independent solutions:

* the 2-D rotary draw with die contact (models.fe.draw2d: clamp and die turning together, wiper,
  pressure die, the tail held on the wiper, node-to-surface contact, then unloading), plane
  strain: its springback against the die angle, drawn at load increments of at most STEP_DEG
  and half of it (the REFINE points also at a quarter): converged when halving moves it by less
  than 3 %;
* the FMU (ideal machine) at free lengths 0, 0.25, 0.5 and 1.0 mm: its springback is linear in
  the free length (theta rho kb + L kb), so ``L_fmu``, the free length at which the FMU gives the
  draw's springback, is read off the line.

Per die the line of springback in the angle through its draws gives the arc's share per degree
(against the 3-D pure bend's, models/fe/data/fe_vs_fmu.csv, and the FMU's) and the ends as its
intercept, as a free length. At the reference point (R 4 mm, height direction, 30 deg) the
CHECKS change one thing each: mesh, guide, penalty, a fixed die, friction on it; at 60 deg a
longer clamp. The draws run through models.executor, one stored result per sample in --out (a
restart skips what is done; ``--only ID,...`` draws those samples alone and prints what is stored,
writing neither file). Prints the table and a summary, writes models/fe/data/fe_draw.csv and
benchmarks/fe_draw.png.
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
#: the draw's mesh: C3D8I slab, 8 elements across, 0.45 mm along the wire (0.3 mm: +2 % of
#: springback at 10 and 20 deg, but the contact stalls at 26 to 29 deg; 0.9 mm: the coarse
#: check); the guide 0.02 mm clear
DRAW = {"element": "C3D8I", "element_mm": 0.45, "across_elements": 8, "gap_mm": 0.02}
#: the load increment, at most this many degrees of die, and half of it: a draw counts as
#: converged when halving it moves the springback by less than CONVERGED_PCT
STEP_DEG = 0.8
CONVERGED_PCT = 3.0
#: per die (axis, radius): the angles drawn at both increments (width direction: plane strain
#: is the wrong limit for a section narrower across the bending plane than in it, not drawn)
DIES = {("h", 4.0): (30.0, 60.0, 90.0), ("h", 8.0): (20.0, 30.0, 60.0)}
#: at a quarter of STEP_DEG too (60 deg at R 4 stops with cutbacks there at 70 % of the load)
REFINE = (("h", 4.0, 30.0), ("h", 8.0, 30.0))
#: at h R 4 (STEP_DEG / 2) one change at a time, as (angle, change), against the same angle's
#: draw: the mesh along the wire, the tail guided by the wiper and the pressure die only (no
#: roller), the penalty, a fixed die (the wrapped arc slides round it) and Coulomb friction 0.1
#: on it; at 60 deg the clamp's jaws 10 mm long instead of 3
CHECKS = {
    "fixed-die": (30.0, {"die_turns": False}),
    "fixed-die-f0.1": (30.0, {"die_turns": False, "die_friction": 0.1}),
    "m0.3": (30.0, {"element_mm": 0.3}),
    "m0.9": (30.0, {"element_mm": 0.9}),
    "guide": (30.0, {"roller_mm": None}),
    "guide-gap0": (30.0, {"roller_mm": None, "gap_mm": 0.0}),
    "p0.03": (30.0, {"penalty_per_e": 0.03}),
    "p0.3": (30.0, {"penalty_per_e": 0.3}),
    "clamp10": (60.0, {"clamp_mm": 10.0}),
}


def samples() -> list[dict]:
    """Per die (height direction R 4 and 8 mm) its angles at STEP_DEG and half of it; at the
    reference point the CHECKS. The longest draws (each die's largest angle) come last."""

    def pair(axis: str, radius: float, angle: float) -> list[dict]:
        sid = f"{axis}-R{radius:g}-{angle:g}-i"
        return [
            _sample(f"{sid}{step:g}", axis, radius, angle, max_step_deg=step)
            for step in (STEP_DEG, STEP_DEG / 2)
        ]

    out = [s for (axis, r), angles in DIES.items() for t in angles[:-1] for s in pair(axis, r, t)]
    for name, (angle, change) in CHECKS.items():
        sid = f"h-R4-{angle:g}-{name}"
        out.append(_sample(sid, "h", 4.0, angle, max_step_deg=STEP_DEG / 2, **change))
    return out + [s for (axis, r), angles in DIES.items() for s in pair(axis, r, angles[-1])]


def refinements() -> list[dict]:
    """The REFINE points once more at a quarter of STEP_DEG (ccx's automatic stepping takes
    less than STEP_DEG, so 0.4 against 0.2 is the halving that shows); their own DoE folder."""
    return [
        _sample(f"{a}-R{r:g}-{t:g}-i{STEP_DEG / 4:g}", a, r, t, max_step_deg=STEP_DEG / 4)
        for a, r, t in REFINE
    ]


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
    """3-D pure-bend arc springback per degree, per point: the 60 deg check points of the FE
    comparison (benchmarks/fe_compare.py, default mesh; a pure bend's springback is
    proportional to its angle)."""
    import csv

    with open(DATA / "fe_vs_fmu.csv") as fh:
        checks = {r["id"]: float(r["fe_springback_deg"]) for r in csv.DictReader(fh)}
    return {s["id"]: checks[f"check-{s['axis']}-R{s['die_radius_mm']:g}"] / 60.0 for s in points}


def _base(sid: str) -> tuple[str, float | None]:
    """A sample id as (point, increment): "h-R4-30-i0.4" -> ("h-R4-30", 0.4); a check's
    increment is None."""
    head, _, tail = sid.rpartition("-i")
    return (head, float(tail)) if head and tail.replace(".", "").isdigit() else (sid, None)


def converged_pairs(draws: dict) -> dict[str, dict]:
    """Per point drawn at two or more increments: the springback at the two smallest and the
    change on halving."""
    by_point: dict[str, dict] = {}
    for sid, d in draws.items():
        point, step = _base(sid)
        if step is not None:
            by_point.setdefault(point, {})[step] = d["springback_deg"]
    out = {}
    for point, runs in by_point.items():
        if len(runs) >= 2:
            coarse, fine = (runs[step] for step in sorted(runs)[1::-1])
            out[point] = {"coarse": coarse, "fine": fine, "change_pct": 100 * (fine / coarse - 1)}
    return out


def ends_in_angle(rows: list[dict]) -> dict[tuple, dict]:
    """Per die: the least-squares line springback = slope theta + intercept through its finer
    draws, the largest residual (deg) and the intercept, the ends, as a free length: in the
    draw's own arc (the FMU's form springback = theta rho kb + L kb, so L = intercept rho /
    slope) and in the FMU's (L = intercept / the FMU's deg per mm of free length)."""
    import math

    import numpy as np

    from models.fe.bend import Wire, bend_geometry

    dies: dict[tuple, list] = {}
    for r in rows:
        if r["increment"] == STEP_DEG / 2:
            dies.setdefault((r["axis"], r["die_radius_mm"]), []).append(r)
    out = {}
    for (axis, radius), sel in dies.items():
        if len(sel) < 2:
            continue
        theta = np.array([r["bend_deg"] for r in sel])
        sb = np.array([r["draw_springback_deg"] for r in sel])
        slope, intercept = np.polyfit(theta, sb, 1)
        rho = bend_geometry(Wire(**WIRE), radius, axis)[2]
        out[(axis, radius)] = {
            "slope": float(slope),
            "intercept_deg": float(intercept),
            "ends_mm": math.radians(intercept) * rho / slope,
            "ends_fmu_mm": float(intercept) / sel[0]["fmu_deg_per_mm"],
            "residual_deg": float(np.max(np.abs(sb - (slope * theta + intercept)))),
            "angles": "/".join(f"{t:g}" for t in theta),
            "pure_slope": sel[0]["pure_arc_slope"],
            "fmu_slope": sel[0]["fmu_arc_slope"],
        }
    return out


def table(points: list[dict], draws: dict, arcs: dict, fmu: dict) -> list[dict]:
    import math

    from models.fe.bend import Wire, bend_geometry

    pairs = converged_pairs(draws)
    rows = []
    for s in points:
        d = draws.get(s["id"])
        if d is None:
            continue
        point, step = _base(s["id"])
        sb = fmu[s["id"]]
        per_mm = (sb[-1] - sb[0]) / FREE_LENGTHS_MM[-1]  # FMU deg per mm of free length
        _, extent, rho = bend_geometry(Wire(**WIRE), s["die_radius_mm"], s["axis"])
        pair = pairs.get(point, {})
        rows.append(
            {
                "id": s["id"],
                "axis": s["axis"],
                "die_radius_mm": s["die_radius_mm"],
                "bend_deg": s["bend_deg"],
                "increment": step,
                "gap_mm": s["gap_mm"],
                "element_mm": s["element_mm"],
                "roller_mm": s.get("roller_mm", "default"),
                "penalty_per_e": s.get("penalty_per_e", "default"),
                "max_step_deg": s.get("max_step_deg"),
                "increment_deg_median": d["increment_deg_median"],
                "arc_over_extent": rho * math.radians(s["bend_deg"]) / extent,
                "draw_springback_deg": d["springback_deg"],
                "loaded_angle_deg": d["loaded_angle_deg"],
                "recovered_deg": d["loaded_angle_deg"] - d["final_angle_deg"],
                "halved_change_pct": pair.get("change_pct", math.nan) if step else math.nan,
                "pure_arc_slope": arcs[s["id"]],
                "fmu_arc_slope": sb[0] / s["bend_deg"],
                **{f"fmu_L{free:g}_deg": v for free, v in zip(FREE_LENGTHS_MM, sb)},
                "fmu_deg_per_mm": per_mm,
                "fmu_L0.5_vs_draw_pct": 100 * (sb[2] / d["springback_deg"] - 1),
                "free_length_fmu_mm": (d["springback_deg"] - sb[0]) / per_mm,
                "draw_run_s": d["run_s"],
            }
        )
    return rows


def report(rows: list[dict]) -> None:
    head = " ".join(f"{'L' + format(v, 'g'):>6}" for v in FREE_LENGTHS_MM)
    print(
        f"{'point':<18} {'arc/t':>5} {'inc':>5} {'draw':>6} {'halved':>7} {'loaded':>7} "
        f"{'recov':>6} {head} {'L_fmu':>6} {'s':>4}"
    )
    for r in rows:
        fmu = " ".join(f"{r[f'fmu_L{v:g}_deg']:6.3f}" for v in FREE_LENGTHS_MM)
        print(
            f"{r['id']:<18} {r['arc_over_extent']:5.2f} {r['increment_deg_median']:5.2f} "
            f"{r['draw_springback_deg']:6.3f} {r['halved_change_pct']:+6.2f}% "
            f"{r['loaded_angle_deg']:7.3f} {r['recovered_deg']:6.3f} {fmu} "
            f"{r['free_length_fmu_mm']:6.3f} {r['draw_run_s']:4.0f}"
        )
    ref = [r for r in rows if r["increment"] is not None]
    for axis, radius in DIES:
        sel = [r for r in ref if (r["axis"], r["die_radius_mm"]) == (axis, radius)]
        fine = [r for r in sel if r["increment"] == STEP_DEG / 2]
        if not fine:
            print(f"die {axis} R {radius:g}: no draw finished")
            continue
        change = [abs(r["halved_change_pct"]) for r in sel if r["increment"] == STEP_DEG]
        fit = [r["free_length_fmu_mm"] for r in fine]
        err = [r["fmu_L0.5_vs_draw_pct"] for r in fine]
        angles = "/".join(f"{r['bend_deg']:g}" for r in fine)
        worst = f"{max(change):.2f}" if change else "nan"
        print(
            f"die {axis} R {radius:g}, {angles} deg: halving the increment moves the springback "
            f"by at most {worst} % (converged: < {CONVERGED_PCT:g} %); FMU free length matching "
            f"the draw {min(fit):.2f} to {max(fit):.2f} mm (mean {sum(fit) / len(fit):.2f}); "
            f"FMU at 0.5 mm {min(err):+.1f} to {max(err):+.1f} %"
        )
    for (axis, radius), e in ends_in_angle(rows).items():
        print(
            f"die {axis} R {radius:g}, line through {e['angles']} deg: {e['slope']:.4f} deg/deg "
            f"+ {e['intercept_deg']:.3f} deg (residual {e['residual_deg']:.3f}; pure bend 3-D "
            f"{e['pure_slope']:.4f}, FMU {e['fmu_slope']:.4f}): the ends as a free length "
            f"{e['ends_mm']:.2f} mm on the draw's arc, {e['ends_fmu_mm']:.2f} mm on the FMU's"
        )
    by_id = {r["id"]: r for r in rows}
    for r in rows:
        base = by_id.get(f"h-R4-{r['bend_deg']:g}-i{STEP_DEG / 2:g}")
        if r["increment"] is None and base is not None:
            d = 100 * (r["draw_springback_deg"] / base["draw_springback_deg"] - 1)
            print(
                f"check {r['id']}: springback {r['draw_springback_deg']:.3f} deg ({d:+.1f} % vs "
                f"{base['id']}), recovered against the loaded legs {r['recovered_deg']:.3f}, "
                f"L_fmu {r['free_length_fmu_mm']:.2f} mm"
            )


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    for k, (axis, radius) in enumerate(DIES):
        colour = f"C{k}"
        for step, style in ((STEP_DEG, "o-"), (STEP_DEG / 2, "x--")):
            sel = [
                r
                for r in rows
                if (r["axis"], r["die_radius_mm"]) == (axis, radius) and r["increment"] == step
            ]
            if not sel:
                continue
            ang = [r["bend_deg"] for r in sel]
            label = f"draw {axis} R {radius:g}, increments <= {step:g} deg"
            a.plot(ang, [r["draw_springback_deg"] for r in sel], style, color=colour, label=label)
            x = [r["arc_over_extent"] for r in sel]
            b.plot(x, [r["free_length_fmu_mm"] for r in sel], style, color=colour, label=label)
            if step == STEP_DEG:
                fmu = [r["fmu_L0.5_deg"] for r in sel]
                a.plot(ang, fmu, "s:", color=colour, mfc="none", label="FMU as shipped, 0.5 mm")
    a.set_xlabel("bend angle (die), deg")
    a.set_ylabel("springback, deg")
    a.set_title("FE, CalculiX 2.20, 2-D plane strain: rotary draw with die contact")
    a.legend(fontsize=7)
    b.axhline(0.5, color="r", lw=1, label="FMU as shipped, 0.5 mm")
    b.set_xlabel("drawn arc / section extent in the bending plane")
    b.set_ylabel("FMU free length that gives the draw's springback, mm")
    b.set_title("the ends as the FMU's free length")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    from fe_compare import write_csv

    from models.executor import read_results, run_doe
    from models.fe.doe import DrawTask

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "fe_draw_n2s"))
    ap.add_argument(
        "--stored", action="store_true", help="no draws: table and plot of what --out holds"
    )
    ap.add_argument("--only", default="", metavar="ID,...", help="draw only these samples")
    args = ap.parse_args(argv)
    only = {sid for sid in args.only.split(",") if sid}
    unknown = only - {s["id"] for s in samples() + refinements()}
    if unknown:
        ap.error(f"--only: no sample {', '.join(sorted(unknown))}")
    points, draws = [], {}
    for sel, out in ((samples(), Path(args.out)), (refinements(), Path(args.out + "-refine"))):
        todo = [s for s in sel if s["id"] in only] if only else sel
        if not args.stored and todo:  # a draw that stops with cutbacks stops again: no retry
            rep = run_doe(DrawTask(), todo, out, workers=args.workers, desc="FE draw", retries=0)
            print(rep.summary())
            for sid, err in rep.failed.items():
                print(f"  FAILED {sid}: {err}")
        points += sel
        draws |= read_results(out)
    missing = [s["id"] for s in points if s["id"] not in draws]
    print(f"{len(draws)} of {len(points)} draws stored; none for {', '.join(missing) or '-'}")
    rows = table(points, draws, pure_arcs(points), fmu_springbacks(points))
    report(rows)
    if only:  # a subset's table would replace the whole one
        print(f"--only: {DATA / 'fe_draw.csv'} and benchmarks/fe_draw.png left as they are")
        return 0
    write_csv(DATA / "fe_draw.csv", rows)
    plot(rows, REPO / "benchmarks" / "fe_draw.png")
    print(f"wrote {DATA / 'fe_draw.csv'} and benchmarks/fe_draw.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

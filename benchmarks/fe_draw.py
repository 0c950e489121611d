"""What the ends of a bend add: 2-D rotary draw with die contact (CalculiX) vs the FMU's free length.

    nice -n 10 .venv/bin/python benchmarks/fe_draw.py [--workers 2] [--out DIR]

Per point (reference wire, die radius, angle, bend axis) two independent solutions:

* the 2-D rotary draw with die contact (models.fe.draw2d: clamp, die, wiper, pressure die, then
  unloading), plane strain: its springback against the die angle;
* the FMU (ideal machine) at free lengths 0, 0.25, 0.5 and 1.0 mm: its springback is linear in
  the free length (theta rho kb + L kb), so ``L_fmu``, the free length at which the FMU gives the
  draw's springback, is read off the line.

Per die and mesh the springback between neighbouring angles also gives the arc's share per
degree (``slope``, against the 3-D pure bend's, models/fe/data/fe_vs_fmu.csv, and the FMU's) and
the ends as the intercept's free length (``L_pair``): while the slope still moves, the arc and the
ends are not apart. The draws run through models.executor, one stored result per sample in --out
(a restart skips what is done). Prints the table and a summary, writes models/fe/data/fe_draw.csv
and benchmarks/fe_draw.png.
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
COARSE_MM = 0.9
#: per die (axis, radius): the angles that converge on DRAW's mesh and on COARSE_MM's (beyond,
#: the load stops with cutbacks at the tangent point: 45 and 60 deg at R 4 h, 30 deg at R 8 h,
#: 45 deg in width direction on 0.9 mm, 30 deg there on 0.45 mm: README)
DIES = {
    ("h", 4.0): ((10.0, 20.0, 30.0), (10.0, 20.0, 30.0)),
    ("h", 8.0): ((10.0, 20.0), (10.0, 20.0)),
    ("w", 4.0): ((10.0, 20.0), (10.0, 20.0, 30.0)),
}


def samples() -> list[dict]:
    """Per die (height direction R 4 and 8 mm, width direction R 4 mm) the draws that converge
    on the 0.45 mm mesh and on the coarse one; at the reference die (h R 4) the guide without
    its clearance and smaller load increments."""
    out = []
    for (axis, radius), (angles, coarse) in DIES.items():
        sid = f"{axis}-R{radius:g}"
        out += [_sample(f"{sid}-{t:g}", axis, radius, t) for t in angles]
        out += [
            _sample(f"{sid}-{t:g}-m{COARSE_MM:g}", axis, radius, t, element_mm=COARSE_MM)
            for t in coarse
        ]
    out += [_sample(f"h-R4-{t:g}-gap0", "h", 4.0, t, gap_mm=0.0) for t in DIES[("h", 4.0)][0]]
    # the load increment's share: at most 1 and 0.5 deg of die per increment (5 % of 30 deg is
    # 1.5 deg); at 0.5 deg the draw runs to 60 deg (45 deg stops at 98 %, 20 deg fails)
    for t, step in ((30.0, 1.0), (30.0, 0.5), (60.0, 0.5)):
        out.append(_sample(f"h-R4-{t:g}-s{step:g}", "h", 4.0, t, max_step_deg=step))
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
    """3-D pure-bend arc springback per degree, per point: the 60 deg check points of the FE
    comparison (benchmarks/fe_compare.py, default mesh; a pure bend's springback is
    proportional to its angle)."""
    import csv

    with open(DATA / "fe_vs_fmu.csv") as fh:
        checks = {r["id"]: float(r["fe_springback_deg"]) for r in csv.DictReader(fh)}
    return {s["id"]: checks[f"check-{s['axis']}-R{s['die_radius_mm']:g}"] / 60.0 for s in points}


def _group(s: dict) -> tuple:
    return (
        s["axis"],
        s["die_radius_mm"],
        s["gap_mm"],
        s["element_mm"],
        s.get("max_step_deg") or None,
    )


def pairs_in_angle(points: list[dict], draws: dict) -> dict[str, dict]:
    """Per point after the first of its die and mesh: the line through it and the previous
    angle's point, slope (deg per deg, the arc's share) and its intercept as a free length
    (the FMU's own form: springback = theta rho kb + L kb, so L = intercept rho / slope)."""
    import math

    from models.fe.bend import Wire, bend_geometry

    groups: dict[tuple, list] = {}
    for s in points:
        if s["id"] in draws:
            groups.setdefault(_group(s), []).append(s)
    out = {}
    for key, sel in groups.items():
        sel = sorted(sel, key=lambda s: s["bend_deg"])
        rho = bend_geometry(Wire(**WIRE), key[1], key[0])[2]
        for a, b in zip(sel, sel[1:]):
            sa, sb = draws[a["id"]]["springback_deg"], draws[b["id"]]["springback_deg"]
            slope = (sb - sa) / (b["bend_deg"] - a["bend_deg"])
            intercept = sb - slope * b["bend_deg"]
            out[b["id"]] = {"slope": slope, "pair_mm": math.radians(intercept) * rho / slope}
    return out


def table(points: list[dict], draws: dict, arcs: dict, fmu: dict) -> list[dict]:
    import math

    from models.fe.bend import Wire, bend_geometry

    pairs = pairs_in_angle(points, draws)
    rows = []
    for s in points:
        d = draws.get(s["id"])
        if d is None:
            continue
        sb = fmu[s["id"]]
        per_mm = (sb[-1] - sb[0]) / FREE_LENGTHS_MM[-1]  # FMU deg per mm of free length
        _, extent, rho = bend_geometry(Wire(**WIRE), s["die_radius_mm"], s["axis"])
        pair = pairs.get(s["id"], {"slope": math.nan, "pair_mm": math.nan})
        rows.append(
            {
                "id": s["id"],
                "axis": s["axis"],
                "die_radius_mm": s["die_radius_mm"],
                "bend_deg": s["bend_deg"],
                "gap_mm": s["gap_mm"],
                "element_mm": s["element_mm"],
                "max_step_deg": s.get("max_step_deg"),
                "arc_over_extent": rho * math.radians(s["bend_deg"]) / extent,
                "draw_springback_deg": d["springback_deg"],
                "loaded_angle_deg": d["loaded_angle_deg"],
                "pair_slope": pair["slope"],
                "pure_arc_slope": arcs[s["id"]],
                "fmu_arc_slope": sb[0] / s["bend_deg"],
                "free_length_pair_mm": pair["pair_mm"],
                **{f"fmu_L{free:g}_deg": v for free, v in zip(FREE_LENGTHS_MM, sb)},
                "fmu_L0.5_vs_draw_pct": 100 * (sb[2] / d["springback_deg"] - 1),
                "free_length_fmu_mm": (d["springback_deg"] - sb[0]) / per_mm,
                "draw_run_s": d["run_s"],
            }
        )
    return rows


def report(rows: list[dict]) -> None:
    head = " ".join(f"{'L' + format(v, 'g'):>6}" for v in FREE_LENGTHS_MM)
    print(
        f"{'point':<14} {'arc/t':>5} {'draw':>6} {'loaded':>7} {'slope':>7} {'3D':>7} "
        f"{'FMU':>7} {'L_pair':>6} {head} {'L_fmu':>6} {'s':>4}"
    )
    for r in rows:
        fmu = " ".join(f"{r[f'fmu_L{v:g}_deg']:6.3f}" for v in FREE_LENGTHS_MM)
        print(
            f"{r['id']:<14} {r['arc_over_extent']:5.2f} {r['draw_springback_deg']:6.3f} "
            f"{r['loaded_angle_deg']:7.3f} {r['pair_slope']:7.4f} {r['pure_arc_slope']:7.4f} "
            f"{r['fmu_arc_slope']:7.4f} {r['free_length_pair_mm']:6.2f} {fmu} "
            f"{r['free_length_fmu_mm']:6.3f} {r['draw_run_s']:4.0f}"
        )
    seen: dict[tuple, list] = {}
    for r in rows:
        seen.setdefault(_group(r), []).append(r)
    for (axis, radius, gap, mesh, step), sel in seen.items():
        fit = [r["free_length_fmu_mm"] for r in sel]
        err = [r["fmu_L0.5_vs_draw_pct"] for r in sel]
        angles = "/".join(f"{r['bend_deg']:g}" for r in sel)
        pairs = " ".join(f"{r['free_length_pair_mm']:.2f}" for r in sel[1:])
        print(
            f"die {axis} R {radius:g}, gap {gap:g} mm, mesh {mesh:g} mm"
            f"{'' if step is None else f', increments {step:g} deg'}, {angles} deg: FMU free "
            f"length matching the draw {min(fit):.2f} to {max(fit):.2f} mm (mean "
            f"{sum(fit) / len(fit):.2f}); FMU at 0.5 mm {min(err):+.1f} to {max(err):+.1f} %; "
            f"ends from neighbouring angles: {pairs} mm"
        )


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(_group(r), []).append(r)
    styles = {DRAW["element_mm"]: "o-", COARSE_MM: "s:"}
    dies = sorted({(k[0], k[1]) for k in groups})
    for (axis, radius, gap, mesh, step), sel in groups.items():
        colour = f"C{dies.index((axis, radius))}"
        style = styles.get(mesh, "o-") if gap == DRAW["gap_mm"] else "^--"
        style = "D-." if step is not None else style
        label = f"{axis} R {radius:g}, gap {gap:g}, mesh {mesh:g}"
        label += "" if step is None else f", inc {step:g} deg"
        ang = [r["bend_deg"] for r in sel]
        a.plot(ang, [r["draw_springback_deg"] for r in sel], style, color=colour, label=label)
        if gap == DRAW["gap_mm"] and mesh == DRAW["element_mm"] and step is None:
            a.plot(ang, [r["fmu_L0.5_deg"] for r in sel], "x", color=colour, ms=8)
        x = [r["arc_over_extent"] for r in sel]
        b.plot(x, [r["free_length_fmu_mm"] for r in sel], style, color=colour, label=label)
    a.set_xlabel("bend angle (die), deg")
    a.set_ylabel("springback, deg")
    a.set_title("2-D draw with die contact (x: FMU as shipped, 0.5 mm)")
    a.legend(fontsize=7)
    b.axhline(0.5, color="r", lw=1, label="FMU as shipped, 0.5 mm")
    b.axvline(1.0, color="k", lw=0.5)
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
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "fe_draw_contact"))
    args = ap.parse_args(argv)
    points = samples()
    # a draw that stops with cutbacks stops again: no retry
    rep = run_doe(
        DrawTask(), points, Path(args.out), workers=args.workers, desc="FE draw", retries=0
    )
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

"""What a shallow bend's radius off its faces can be read to (issue 9): the Cramer-Rao bound of
the 3-D part's bend 4 (30 deg, R 3) against the face fit's own standard error and its error.

    .venv/bin/python benchmarks/face_radius_bound.py [--cases 4.50x2.36:406,3.20x2.80:402]
        [--worlds realistic,noise-only,no-noise,seams-only,section-only]

Scans: plant_fmu.scanning's realistic profile (independent scan generators, mesh), or the same
scan (same seed, pose, views, holes) with parts of it turned off for tracing: "noise-only" (no
seams, the nominal section), "no-noise", "seams-only" (no noise, the nominal section),
"section-only" (the bent section alone). Per scan: which faces the bend's face fit read and on
how many points, the fit's own standard error, the bound from the same points (noise 0.01 mm;
the axis, every bin's distance and the thinning free), the bound over the whole arc, the bound
with the arc held tangent to the straights' lines pinned exactly (the section's thinning
free), the reported radius_se_mm and the error of the bend's radius and of its faces' reading
(truth: the design).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the scanner's noise, mm (plant_fmu.scanning's realistic profile)
SIGMA_MM = 0.01
#: the generator's options per world (ScannerProfile fields)
WORLDS = {
    "realistic": {},
    "noise-only": {"seam_mm": 0.0, "deformed": False},
    "no-noise": {"sigma_mm": 0.0},
    "seams-only": {"sigma_mm": 0.0, "deformed": False},
    "section-only": {"sigma_mm": 0.0, "seam_mm": 0.0},
}
DEFAULT_CASES = "4.50x2.36:406,4.50x2.36:414,3.20x2.80:402,5.00x2.00:400,4.50x2.36:412"


def read_bend4(wire_name: str, seed: int, world: str) -> dict[str, Any]:
    """The 3-D part's scan in world, analyzed with the nominal wire: bend 4's record as its face
    fit saw it (the last second round of a 30 deg bend) and its measured element."""
    from geometry_sweep import WIRES, true_candidates

    from geometry import accuracy, face_radius, features, scanner, sweep
    from geometry.analyze import analyze_file
    from geometry.wire import scanned_wire
    from plant_fmu.scanning import part_deformation, profile

    seen: list[dict[str, Any]] = []
    original = features.radius_keys

    def recording(cl, bi, points, seams=True):
        if points is not None and abs(math.degrees(bi["theta"]) - 30.0) < 5.0:
            across = cl.height_mm if bi["axis"] == "w" else cl.width_mm
            pts = face_radius.near(points, bi["center"], 12.0)
            seen.append({"bi": dict(bi), "pts": pts, "across": across, "edge": cl.edge_radius_mm})
        return original(cl, bi, points, seams)

    els = accuracy.CASES["spatial_4bend"][0]
    wire = WIRES[wire_name]
    p = replace(profile("realistic"), **WORLDS[world])
    section_map = part_deformation(els, wire, p.stripped_mm) if p.deformed else None
    mesh = sweep.sweep_mesh(els, scanned_wire(wire), section_map=section_map)
    res = scanner.scan(
        mesh, seed=seed, sigma_mm=p.sigma_mm, holes=p.holes, random_pose=True, views=p.views,
        spikes=p.spikes, seam_mm=p.seam_mm,
    )  # fmt: skip
    features.radius_keys = recording
    try:
        with tempfile.TemporaryDirectory() as tmp:
            a = analyze_file(scanner.write_scan(res, Path(tmp) / "scan.stl"), wire=wire)
    finally:
        features.radius_keys = original
    fwd, cands = true_candidates(a.elements, els, wire)
    k = 7 if not cands or cands[0] is fwd else len(a.elements) - 8
    return {**seen[-1], "measured": a.elements[k], "true_mm": float(fwd[7]["radius_mm"])}


def _arc_points(rec: dict[str, Any], margin_share: float) -> tuple:
    """The face fit's points of the arc less margin_share of its angle at each end about the
    bend's fillet: q (m, 2) mm in the bend plane, z (m,) across it, their bins and normals."""
    from geometry import face_radius as fr

    bi = rec["bi"]
    x_ax, y_ax, b_ax = fr.bend_frame(bi["center"], bi["d1"], bi["t_in"])
    rel = rec["pts"] - bi["center"]
    x, y, z = rel @ x_ax, rel @ y_ax, rel @ b_ax
    phi = np.arctan2(x, y)
    arc = (phi > margin_share * bi["theta"]) & (phi < (1.0 - margin_share) * bi["theta"])
    q, z = np.stack([x[arc], y[arc]], 1), z[arc]
    r = np.linalg.norm(q, axis=1)
    col, normal = np.full(len(q), -1), np.zeros((len(q), 2))
    half, er = 0.5 * rec["across"], rec["edge"]
    for k, s in enumerate((-1.0, 1.0)):
        fr._face_bins(r, z, bi["rho"] + s * 0.5 * bi["extent"], s, half - er, er, col, normal, k)
    keep = col >= 0
    return q[keep], z[keep], col[keep], normal[keep]


def bound_mm(rec: dict[str, Any], margin_share: float, tangent: bool) -> float:
    """The Cramer-Rao bound (mm) of the bend's inner radius from the face points of its arc
    less margin_share at each end, noise SIGMA_MM along the section's normal, every edge bin's
    distance free: about a free axis with the seen flats' radii free (the face fit's model),
    or (tangent) with the arc's centerline tangent to the straights' lines pinned exactly, its
    radius and the section's thinning free."""
    from geometry import face_radius as fr

    q, z, col, normal = _arc_points(rec, margin_share)
    bi = rec["bi"]
    theta, rho0, t = float(bi["theta"]), float(bi["rho"]), float(bi["extent"])
    inner, outer = fr._flat_bin(0), fr._flat_bin(1)
    flat = (col == inner) | (col == outer)
    seen = [f for f in (inner, outer) if (col == f).sum() >= fr.MIN_FLAT_POINTS]
    sign = np.where(col == inner, -1.0, 1.0)
    n2 = np.array([math.sin(theta), math.cos(theta)])

    def residual(p: np.ndarray) -> np.ndarray:
        if tangent:  # the center at the fillet's distance rho from both lines
            rho, e = p[0], p[1]
            c = np.linalg.solve(np.stack([[0.0, 1.0], n2]), np.full(2, rho0 - rho))
            face_r = rho + sign * e * 0.5 * t
        else:
            c, face_r = p[:2], np.where(col == inner, p[2], p[3])
        val = normal[:, 0] * np.linalg.norm(q - c, axis=1) + normal[:, 1] * z
        return np.where(flat, val - normal[:, 0] * face_r, val)

    p0 = np.array([rho0, 1.0]) if tangent else np.array([0.0, 0.0, rho0 - t / 2, rho0 + t / 2])
    jac = np.stack(
        [(residual(p0 + dp) - residual(p0 - dp)) / 2e-6 for dp in np.eye(len(p0)) * 1e-6], 1
    )
    use = ~flat | np.isin(col, seen)
    jac, c_use, f_use = jac[use], col[use], flat[use]
    count = np.maximum(np.bincount(c_use), 1)
    for j in range(jac.shape[1]):  # every edge bin's distance free: about its own mean
        mean = np.bincount(c_use, jac[:, j]) / count
        jac[:, j] = np.where(f_use, jac[:, j], jac[:, j] - mean[c_use])
    if tangent:
        cov = np.linalg.inv(jac.T @ jac) * SIGMA_MM**2
        return math.sqrt(cov[0, 0])
    cols = [0, 1] + [2 + k for k, f in enumerate((inner, outer)) if f in seen]
    cov = np.linalg.inv(jac[:, cols].T @ jac[:, cols]) * SIGMA_MM**2
    g = np.r_[0.0, 0.0, np.full(len(cols) - 2, 1.0 / (len(cols) - 2))]
    return math.sqrt(g @ cov @ g)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=DEFAULT_CASES)
    ap.add_argument("--worlds", default="realistic")
    args = ap.parse_args()
    from stamp import environment  # benchmarks/ is on sys.path as the script's folder

    from geometry import face_radius as fr

    print(environment(ROOT), flush=True)
    print("bend 4 of the 3-D part (30 deg, R 3), independent scan generators, mesh; mm")
    for case in args.cases.split(","):
        wire_name, seed = case.split(":")
        for world in args.worlds.split(","):
            rec = read_bend4(wire_name, int(seed), world)
            m, bi = rec["measured"], rec["bi"]
            frame = fr.bend_frame(bi["center"], bi["d1"], bi["t_in"])
            sizes = (bi["extent"], 0.5 * rec["across"], rec["edge"])
            face = fr.face_radius(rec["pts"], bi["center"], frame, bi["theta"], bi["rho"], *sizes)
            err = "None" if m["radius_mm"] is None else f"{m['radius_mm'] - rec['true_mm']:+.4f}"
            se = "None" if m["radius_se_mm"] is None else f"{m['radius_se_mm']:.4f}"
            face_text = (
                "no face read"
                if face is None
                else f"{face.faces} on {face.points}, its fit's se {face.se_mm:.4f}"
            )
            print(
                f"{wire_name} seed {seed} {world}: {face_text}; bound "
                f"{bound_mm(rec, fr.ARC_MARGIN, False):.4f}, whole arc "
                f"{bound_mm(rec, 0.0, False):.4f}, tangent to the lines "
                f"{bound_mm(rec, 0.0, True):.4f}; radius_se_mm {se}, error {err} "
                f"(face {m.get('face_radius_mm', float('nan')) - rec['true_mm']:+.4f})",
                flush=True,
            )


if __name__ == "__main__":
    main()

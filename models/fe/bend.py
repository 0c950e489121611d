"""Pure bending of one rounded-rectangle conductor in CalculiX: load to the die curvature, unload.

The model is a slice of the bent zone: uniform bending makes every cross-section a plane of mirror
symmetry, so a slice between two section planes is exact. The plane z = 0 is held (u_z = 0), the
plane z = L is tied to a reference node by a kinematic coupling on the axial displacement only
(the face stays plane but its section deforms freely: anticlastic and keystone shape, thinning),
and the reference node turns by +phi about x, until the loaded centerline lies at rho = die radius +
coating + extent / 2 (the beam model's centerline radius; or the inner face on the die, load_to).
The reference node is free along z, so the axial force is zero: pure moment. Symmetry x = 0
keeps half the section. NLGEOM (finite strain J2 plasticity,
ccx's multiplicative model), Swift hardening as a *PLASTIC table, then the rotation is released:
elastic unloading.

Outputs are measured on the deformed mesh: the angle of the end plane (loaded, unloaded), so the
arc springback of a bend of angle theta is theta (1 - phi_unloaded / phi_loaded); the moment from
the reaction forces on z = 0; the curvature axis where the two planes meet, hence the radii; the
section (inner width, outer width, height) from the landmark nodes.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from models.fe import ccx, deck
from models.fe.errors import FeError
from models.fe.mesh import Bar, extrude, section_mesh

AXES = ("h", "w")


@dataclass(frozen=True)
class Wire:
    """Conductor and material (the metamodel's wire spec plus the coating and Poisson ratio)."""

    width_mm: float = 4.5
    height_mm: float = 2.36
    edge_radius_mm: float = 0.7
    coating_mm: float = 0.1
    youngs_modulus_gpa: float = 88.0
    swift_k_mpa: float = 441.0
    swift_eps0: float = 0.002
    swift_n: float = 0.33
    poisson: float = deck.POISSON_COPPER


@dataclass(frozen=True)
class MeshSpec:
    """size_mm: element edge in the section; slice_mm: slice length; layers: elements along it;
    element: C3D20R (default), C3D20, C3D8I or C3D8."""

    size_mm: float = 0.3
    slice_mm: float = 0.3
    layers: int = 1
    element: str = "C3D20R"


def bend_geometry(wire: Wire, die_radius_mm: float, axis: str) -> tuple[float, float, float]:
    """(across_mm, extent_mm, rho_mm): the section sides across and in the bending plane and the
    centerline radius under load, rho = R + coating + extent / 2 (as the FMU)."""
    if axis not in AXES:
        raise FeError(f"bend axis must be 'h' or 'w', got {axis!r}")
    across, extent = (
        (wire.width_mm, wire.height_mm) if axis == "h" else (wire.height_mm, wire.width_mm)
    )
    if not die_radius_mm > 0:
        raise FeError(f"die radius must be > 0 mm, got {die_radius_mm}")
    return across, extent, die_radius_mm + wire.coating_mm + 0.5 * extent


def slice_deck(wire: Wire, phi_rad: float, bar: Bar, element: str) -> tuple[str, dict]:
    """The ccx deck of the slice turned by phi_rad at z = L, and the node ids the reader needs
    (0-based into bar.nodes)."""
    nodes, conn = bar.nodes, bar.hexes
    if element in ("C3D8I", "C3D8"):
        conn = deck.hex20_to_hex8(conn)
    length = float(bar.z_mm[-1])
    z0, z1 = bar.layer_nodes[0], bar.layer_nodes[-1]
    used = np.unique(conn)
    z0, z1 = np.intersect1d(z0, used), np.intersect1d(z1, used)
    xsym = np.intersect1d(np.where(nodes[:, 0] == 0.0)[0], used)
    fix = bar.layer_nodes[0][bar.section.points["centroid"]]
    ref = len(nodes)  # 0-based id of the reference node
    phi = phi_rad
    table = deck.swift_table(wire.swift_k_mpa, wire.swift_eps0, wire.swift_n)
    fixed = ["ZLO, 3, 3", "XSYM, 1, 1", "FIX, 2, 2", "REF, 1, 2", "REF, 5, 6"]
    lines = ["** pure bending slice, hairpin-watch models.fe.bend"]
    lines += deck.nodes_block(np.vstack([nodes, [[0.0, 0.0, length]]]))
    lines += deck.elements_block(conn, element, "EALL")
    lines += deck.nset_block("ZLO", z0) + deck.nset_block("ZHI", z1)
    lines += deck.nset_block("XSYM", xsym) + deck.nset_block("FIX", [fix])
    lines += deck.nset_block("REF", [ref])
    lines += ["*SURFACE, NAME=SHI, TYPE=NODE", "ZHI"]
    lines += [f"*COUPLING, REF NODE={ref + 1}, SURFACE=SHI, CONSTRAINT NAME=PLANE"]
    lines += ["*KINEMATIC", "3, 3"]
    lines += deck.material("CU", wire.youngs_modulus_gpa, wire.poisson, table)
    lines += ["*SOLID SECTION, ELSET=EALL, MATERIAL=CU"]
    lines += ["*BOUNDARY", *fixed]
    outputs = [
        "*NODE PRINT, NSET=ZLO, FREQUENCY=100000",
        "RF",
        "*NODE PRINT, NSET=NALL, FREQUENCY=100000",
        "U",
    ]
    # load: turn the end plane by phi (increments capped: the plastic zone moves fast at first)
    lines += ["*STEP, NLGEOM, INC=1000", "*STATIC", "0.02, 1.0, 1e-6, 0.05"]
    lines += ["*BOUNDARY", f"REF, 4, 4, {phi:.12g}", *outputs, "*END STEP"]
    # unload: release the rotation; the slice springs back elastically
    lines += ["*STEP, NLGEOM, INC=1000", "*STATIC", "0.25, 1.0, 1e-6, 0.5"]
    lines += ["*BOUNDARY, OP=NEW", *fixed, *outputs, "*END STEP"]
    return "\n".join(lines) + "\n", {"z0": z0, "z1": z1, "phi": phi}


def _plane_angle_rad(points: np.ndarray) -> tuple[float, float]:
    """Fit z = a x + b y + c to the end face (n, 3) -> (angle of the plane about x, rad; y where it
    meets the plane z = 0, i.e. the curvature axis; inf for a face parallel to it: a bar that
    sprang back straight)."""
    design = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
    _, b, c = (float(v) for v in np.linalg.lstsq(design, points[:, 2], rcond=None)[0])
    return math.atan(b), -c / b if b else math.copysign(math.inf, -c)


def _section_measures(bar: Bar, pos: np.ndarray, axis_y_mm: float) -> dict:
    """Deformed section in the plane z = 0: widths at the ends of the straight sides, height,
    radii of the inner face and the centroid from the curvature axis."""
    layer = bar.layer_nodes[0]
    p = {name: pos[layer[i]] for name, i in bar.section.points.items()}
    inner_w = 2.0 * p["inner_side"][0]
    outer_w = 2.0 * p["outer_side"][0]
    return {
        "inner_width_mm": inner_w,
        "outer_width_mm": outer_w,
        "height_mm": p["outer_centre"][1] - p["inner_centre"][1],
        "keystone_ratio": inner_w / outer_w,
        "inner_face_radius_mm": p["inner_centre"][1] - axis_y_mm,
        "centroid_radius_mm": p["centroid"][1] - axis_y_mm,
    }


def read_slice(dat: Path, bar: Bar, ids: dict) -> dict:
    """Springback, moment, radii and section from the .dat of a slice run."""
    tables = ccx.read_dat(dat)
    loaded_u = ccx.last(tables, "displacements", "NALL", before_s=1.0)
    final_u = ccx.last(tables, "displacements", "NALL")
    forces = ccx.last(tables, "forces", "ZLO", before_s=1.0)
    if final_u.time_s < 2.0 - 1e-9:
        raise FeError("ccx output has no converged unloading step")
    n = len(bar.nodes)
    out: dict = {}
    for label, table in (("loaded", loaded_u), ("final", final_u)):
        pos = bar.nodes.copy()
        ok = table.ids <= n
        pos[table.ids[ok] - 1] += table.values[ok]
        phi, axis_y = _plane_angle_rad(pos[ids["z1"]])
        out[label] = {"phi_rad": phi, **_section_measures(bar, pos, axis_y)}
        if label == "loaded":
            # M = sum F_z y over the held face (axial force ~ 0, so y needs no origin); x2: half section
            y = pos[forces.ids - 1, 1]
            out["moment_nm"] = abs(2.0 * float(np.sum(forces.values[:, 2] * y))) * 1e-3
            out["axial_force_n"] = 2.0 * float(np.sum(forces.values[:, 2]))
    return out


#: what the load step holds at the die: the centerline at radius rho (the beam model's
#: kinematics) or the inner face on the die (R + coating); "slice": phi = L / rho, no correction
LOADS = ("centroid", "die", "slice")
RADIUS_TOLERANCE = 2e-3  # relative, on the held radius
MAX_RUNS = 4


def pure_bend(
    wire: Wire,
    die_radius_mm: float,
    bend_deg: float,
    axis: str = "h",
    mesh: MeshSpec = MeshSpec(),
    *,
    load_to: str = "centroid",
    work_dir: Path | None = None,
    threads: int = 1,
    timeout_s: float = 1800,
) -> dict:
    """One pure bend in FE. Returns a flat dict (angles deg, lengths mm, moment N m):
    springback_deg (arc springback of a bend of bend_deg at the die), final_angle_deg,
    springback_ratio (phi lost / phi loaded), final_radius_mm and loaded_radius_mm (centroid),
    inner_face_radius_mm (loaded, from the curvature axis), moment_nm, the section after unloading
    (inner_width_mm, outer_width_mm, height_mm, keystone_ratio = inner / outer width), the same
    under load with the prefix loaded_, and the run's size, count and time.

    load_to: "centroid" turns the end plane until the loaded centerline radius is rho (the FMU's
    definition of the die curvature); "die" until the loaded inner face lies at R + coating;
    each is a secant iteration on the end rotation, a run per step (2 to 3 runs)."""
    across, extent, rho = bend_geometry(wire, die_radius_mm, axis)
    if not 0 < bend_deg <= 180:
        raise FeError(f"bend angle must lie in (0, 180] deg, got {bend_deg}")
    if load_to not in LOADS:
        raise FeError(f"load_to must be one of {', '.join(LOADS)}, got {load_to!r}")
    section = section_mesh(across, extent, wire.edge_radius_mm, mesh.size_mm)
    bar = extrude(section, np.linspace(0.0, mesh.slice_mm, mesh.layers + 1))
    target = rho if load_to != "die" else die_radius_mm + wire.coating_mm
    key = "inner_face_radius_mm" if load_to == "die" else "centroid_radius_mm"
    t0 = time.perf_counter()
    phi = mesh.slice_mm / rho
    runs = 0
    for runs in range(1, MAX_RUNS + 1):  # noqa: B007 (runs is reported)
        res = _run_slice(wire, phi, bar, mesh.element, work_dir, threads, timeout_s)
        held = res["loaded"][key]
        if load_to == "slice" or abs(held / target - 1.0) < RADIUS_TOLERANCE:
            break
        # radius ~ fibre length / phi and the fibre length changes slowly with phi
        phi *= held / target
    else:
        raise FeError(f"{load_to} radius {held:.4f} mm not within tolerance of {target:.4f} mm")
    run_s = time.perf_counter() - t0
    return _bend_result(res, bend_deg, rho, bar, mesh, runs, run_s)


def _run_slice(wire, phi, bar, element, work_dir, threads, timeout_s) -> dict:
    text, ids = slice_deck(wire, phi, bar, element)
    with tempfile.TemporaryDirectory(prefix="fe-bend-") as tmp:
        run_dir = Path(work_dir) if work_dir is not None else Path(tmp)
        dat = ccx.run(text, run_dir, name="bend", threads=threads, timeout_s=timeout_s)
        return read_slice(dat, bar, ids)


def _bend_result(res, bend_deg, rho, bar, mesh, runs, run_s) -> dict:
    loaded, final = res["loaded"], res["final"]
    ratio = 1.0 - final["phi_rad"] / loaded["phi_rad"]
    out = {
        "springback_deg": bend_deg * ratio,
        "final_angle_deg": bend_deg * (1.0 - ratio),
        "springback_ratio": ratio,
        "loaded_radius_mm": loaded["centroid_radius_mm"],
        "final_radius_mm": final["centroid_radius_mm"],
        "inner_face_radius_mm": loaded["inner_face_radius_mm"],
        "rho_mm": rho,
        "moment_nm": res["moment_nm"],
        "axial_force_n": res["axial_force_n"],
    }
    for key in ("inner_width_mm", "outer_width_mm", "height_mm", "keystone_ratio"):
        out[key] = float(final[key])
        out[f"loaded_{key}"] = float(loaded[key])
    out.update(
        {
            "elements": len(bar.hexes),
            "runs": runs,
            "run_s": run_s,
            "mesh": asdict(mesh),
        }
    )
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in out.items()}

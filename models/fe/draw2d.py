"""Rotary draw bending in 2-D (plane strain or plane stress): what the ends of a bend add.

The 3-D draw (models.fe.draw) takes minutes and converges on few cases; the end effect, the
springback the wire beside the bent arc adds, is a question of the section's extent in the bending
plane, not of its shape across it. So the wire here is a strip of 8-node quadrilaterals in the
bending plane (x along the wire, y across its extent t), drawn as the machine draws it:

* the bending die, the circle of radius R + coating about (0, -t/2 - R - coating), and the
  wiper: from the die's top point x = 0 on, the straight face y = -t/2 under the tail (fixed);
* the clamp: the wire's first ``clamp_mm`` (x < 0) held by its faces and turned with the die
  about its axis by the bend angle (one *RIGID BODY: clamp and die turn together, as on the
  machine, so the wrapped arc rides the die), drawing the tail over the wiper onto the die;
* the pressure die: a rigid face on the tail's outer side, y = t/2 + gap, fixed while bending;
  the tail slides between wiper and pressure die (frictionless, node-to-surface penalty
  contact), and the inner face of the tail that stays on the wiper is held on it (slides in x
  only) from ``roller_mm`` beyond the tangent point: the guide keeps the tail straight;
* unloading: the tools let go (contacts and the tail's hold removed), the clamp holds its
  angle, the tail springs back.

Outputs: the total springback (bend angle minus the final angle between the clamped leg and the
tail's straight part beyond the ends' reach, x >= 2.5 t), the loaded angle, the arc's own
springback (the curvature lost in the middle of the arc, times the arc: what the FMU computes
with a free length 0) and the effective free length

    L_eff = total / dk - theta / k   (mm),

the straight-wire length that, bent by the recovered curvature dk of the arc, recovers what the
ends add: the quantity the FMU's ``free_length_mm`` stands for. That split of one run needs an arc
well beyond the ends' reach (the extent t); benchmarks/fe_draw.py reads the ends off the FMU
instead (the free length at which the FMU gives the draw's springback) and off the line of
springback in the angle. With node-to-surface contact the springback is converged in the load
increment (halving it moves it by < 0.1 %); surface-to-surface contact was not (README).
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from models.fe import ccx, deck
from models.fe.bend import AXES, Wire
from models.fe.draw2d_parts import draw_geometry, draw_parts
from models.fe.errors import FeError

#: penalty stiffness of the contact, MPa per mm of overclosure, in multiples of E
PENALTY_PER_E = 0.1  # 1 E chattered at the tangent point (cutbacks at 7 to 26 % of the load)
#: node to surface: surface-to-surface contact lost springback with every load increment (30 deg
#: at R 4: 0.79, 0.65, 0.42 deg in increments of 1.5, 0.75, 0.375 deg); node to surface gives
#: 0.8777 and 0.8780 deg in increments of 0.36 and 0.18 deg
CONTACT = "NODE TO SURFACE"
#: the tail's inner face held on the wiper from this far beyond the tangent point (mm, at the
#: end of the load; None: only the wiper and the pressure die guide it)
ROLLER_MM = 1.0
MAX_INCREMENT = 0.05  # of the load step (max_step_deg caps it in degrees of die)


def _surface(name: str, faces: list, first_elem: int) -> list[str]:
    if not faces:
        raise FeError(f"contact surface {name} is empty")
    return [f"*SURFACE, NAME={name}, TYPE=ELEMENT"] + [f"{first_elem + e}, {f}" for e, f in faces]


def _3d(nodes: np.ndarray) -> np.ndarray:
    return np.column_stack([nodes, np.zeros(len(nodes))])


def _layers(nodes: np.ndarray, thickness_mm: float = 1.0) -> np.ndarray:
    """The 2-D nodes (n, 2) at z = 0 and z = thickness: (2n, 3)."""
    return np.vstack([_3d(nodes), _3d(nodes) + [0.0, 0.0, thickness_mm]])


def draw2d_deck(
    wire: Wire,
    geo: dict,
    bend_deg: float,
    element: str,
    *,
    max_step_deg: float | None = None,
    penalty_per_e: float = PENALTY_PER_E,
    contact: str = CONTACT,
    die_friction: float | None = None,
    **parts: Any,
) -> tuple[str, dict]:
    """The ccx deck of the 2-D rotary draw and what the reader needs (the strip mesh); parts:
    the keywords of models.fe.draw2d_parts.draw_parts (mesh, guide, clamp, die)."""
    p = draw_parts(geo, bend_deg, element, **{"roller_mm": ROLLER_MM, "wiper": True, **parts})
    slab = p["layers"] == 2
    lines, first, ref = _mesh_blocks(p, element, geo["axis_y"])
    wiped = "WIPER" in first
    lines += deck.nset_block("CLAMP", p["clamp"])
    if p["die_turns"]:  # the die is part of the clamp's rigid body
        die_ids = np.arange(*first["DIE"]) - 1
        lines += deck.nset_block("TURNING", np.concatenate([p["clamp"], die_ids]))
    if len(p["roller"]):
        lines += deck.nset_block("ROLLER", p["roller"])
    if slab:
        lines += deck.nset_block("PSTRAIN", np.setdiff1d(np.unique(p["quads"]), p["clamp"]))
    lines += _surface("WIN", p["win"], 1) + _surface("WOUT", p["wout"], 1)
    table = deck.swift_table(wire.swift_k_mpa, wire.swift_eps0, wire.swift_n)
    lines += deck.material("CU", wire.youngs_modulus_gpa, wire.poisson, table)
    lines += ["*MATERIAL, NAME=TOOL", "*ELASTIC", "210000, 0.3"]
    for elset, mat in [("EWIRE", "CU")] + [(f"E{name}", "TOOL") for name in first]:
        lines += [f"*SOLID SECTION, ELSET={elset}, MATERIAL={mat}", "1."]
    body = "TURNING" if p["die_turns"] else "CLAMP"
    lines += [f"*RIGID BODY, NSET={body}, REF NODE={ref}, ROT NODE={ref + 1}"]
    stiff = penalty_per_e * 1000.0 * wire.youngs_modulus_gpa
    lines += _interaction("SI", stiff)
    die_si = "SI"
    if die_friction is not None:  # Coulomb friction on the die and the wiper
        lines += _interaction("SIF", stiff, die_friction)
        die_si = "SIF"
    pairs = {"WIN, DIE": die_si, "WOUT, PLATE": "SI"} | ({"WIN, WIPER": die_si} if wiped else {})
    for pair, si in pairs.items():
        lines += [f"*CONTACT PAIR, INTERACTION={si}, TYPE={contact}", pair]
    tools = ["NPLATE"] + (["NWIPER"] if wiped else []) + ([] if p["die_turns"] else ["NDIE"])
    fixed = [f"{n}, 1, 3" for n in tools] + [f"{ref}, 1, 3", f"{ref + 1}, 1, 2"]
    fixed = fixed + ["PSTRAIN, 3, 3"] if slab else [f[:-1] + "2" for f in fixed]
    lines += ["*BOUNDARY", *fixed]
    theta = math.radians(bend_deg)
    lines += _steps(ref + 1, theta, max_step_deg, fixed if len(p["roller"]) else None, list(pairs))
    ids = {"nodes": p["nodes"], "centre": p["centre"], "theta": theta}
    return "\n".join(lines) + "\n", {**ids, "elements": len(p["quads"])}


#: the rigid tools: deck name, key of their parts (nodes _n, quads _q, faces _f)
TOOLS = (("DIE", "die"), ("PLATE", "plate"), ("WIPER", "wipe"))


def _mesh_blocks(p: dict, element: str, axis_y_mm: float) -> tuple[list[str], dict, int]:
    """Nodes, elements and the tools' contact surfaces of the parts, numbered for ccx: the wire
    first (NWIRE, EWIRE), then each tool that has elements (N<name>, E<name>, surface <name>),
    then the clamp's reference and rotation nodes on the die axis (NREF). Returns the lines, the
    tools' node id ranges {name: (first, last + 1)} and the reference node's id."""
    k = p["layers"]
    xyz = _layers if k == 2 else _3d
    lines = ["** 2-D rotary draw bending, hairpin-watch models.fe.draw2d"]
    lines += deck.nodes_block(xyz(p["nodes"]), nset="NWIRE")
    lines += _elements(p["quads"], element, "EWIRE", 1, 1)
    node0, elem0, first = k * len(p["nodes"]) + 1, len(p["quads"]) + 1, {}
    for name, key in TOOLS:
        tool_n, tool_q = p[f"{key}_n"], p[f"{key}_q"]
        if not len(tool_q):
            continue
        lines += deck.nodes_block(xyz(tool_n), first_id=node0, nset=f"N{name}")
        lines += _elements(tool_q, p["rigid"], f"E{name}", elem0, node0)
        lines += _surface(name, p[f"{key}_f"], elem0)
        first[name] = (node0, node0 + k * len(tool_n))
        node0, elem0 = node0 + k * len(tool_n), elem0 + len(tool_q)
    lines += deck.nodes_block(np.array([[0.0, axis_y_mm, 0.0]] * 2), first_id=node0, nset="NREF")
    return lines, first, node0


def _interaction(name: str, stiff_mpa_per_mm: float, friction: float | None = None) -> list[str]:
    """A penalty contact interaction (linear pressure-overclosure), optionally with Coulomb
    friction whose stick slope is the same penalty."""
    lines = [f"*SURFACE INTERACTION, NAME={name}", "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR"]
    lines.append(f"{stiff_mpa_per_mm:.6g}")
    if friction is not None:
        lines += ["*FRICTION", f"{friction:g}, {stiff_mpa_per_mm:.6g}"]
    return lines


def _steps(
    rot_node: int,
    theta_rad: float,
    max_step_deg: float | None = None,
    roller_fixed: list[str] | None = None,
    pairs: tuple | list = ("WIN, DIE", "WOUT, PLATE"),
) -> list[str]:
    """Load: the clamp turns by theta; unload: the tools let go (the contact pairs removed:
    springback opens the bend away from the die, and a pressure die backed off chattered on
    the separating tail), the clamp holds its angle."""
    out = ["*NODE PRINT, NSET=NWIRE, FREQUENCY=100000", "U"]
    out += ["*NODE PRINT, NSET=NREF, FREQUENCY=100000", "RF"]
    most = MAX_INCREMENT
    if max_step_deg is not None:
        most = min(most, max_step_deg / math.degrees(theta_rad))
    lines = [
        "*STEP, NLGEOM, INC=20000",
        "*STATIC",
        f"{min(0.005, most):.6g}, 1.0, 1e-8, {most:.6g}",
    ]
    lines += ["*BOUNDARY", f"{rot_node}, 3, 3, {theta_rad:.12g}"]
    if roller_fixed is not None:
        lines += ["ROLLER, 2, 2"]
    lines += [*out, "*END STEP"]
    lines += ["*STEP, NLGEOM, INC=20000", "*STATIC", "0.1, 1.0, 1e-8, 0.25"]
    if roller_fixed is not None:  # the guide lets go of the tail with the contacts
        lines += ["*BOUNDARY, OP=NEW", *roller_fixed, f"{rot_node}, 3, 3, {theta_rad:.12g}"]
    for pair in pairs:
        lines += ["*MODEL CHANGE, TYPE=CONTACT PAIR, REMOVE", pair]
    return [*lines, *out, "*END STEP"]


def _elements(conn: np.ndarray, element: str, elset: str, first: int, offset: int) -> list[str]:
    rows = np.asarray(conn, int) + offset
    body = [", ".join(map(str, [first + e, *r])) for e, r in enumerate(rows)]
    return [f"*ELEMENT, TYPE={element}, ELSET={elset}", *body]


def _direction(points: np.ndarray) -> np.ndarray:
    """The unit direction (2,) of the line through points (n, 2), pointing along +x of the fit."""
    d = np.linalg.svd(points - points.mean(axis=0))[2][0]
    return d if d @ (points[-1] - points[0]) > 0 else -d


def _turn_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Signed angle (deg) from direction a to direction b, anticlockwise positive."""
    return math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], a @ b))


def _curvature(centre: np.ndarray, x0: np.ndarray, lo: float, hi: float) -> float:
    """Mean curvature (1/mm) of the centerline (n, 2) between the material points x0 in [lo, hi]
    (the turn of its tangent over its length, clockwise positive: the bend's sense)."""
    sel = np.flatnonzero((x0 >= lo) & (x0 <= hi))
    if len(sel) < 3:  # a short arc: the three points nearest its middle
        sel = np.sort(np.argsort(np.abs(x0 - 0.5 * (lo + hi)))[:3])
    p = centre[sel[0] : sel[-1] + 1]
    seg = np.diff(p, axis=0)
    ds = np.hypot(seg[:, 0], seg[:, 1])
    # the first and last segments' directions are those at their midpoints
    length = float(np.sum(ds) - 0.5 * (ds[0] + ds[-1]))
    return -math.radians(_turn_deg(seg[0], seg[-1])) / length


def draw_measures(
    nodes: np.ndarray, centre: np.ndarray, pos: np.ndarray, geo: dict, theta_rad: float
) -> dict:
    """Angles and the arc's curvature of one state (pos (n, 2) mm: nodes displaced). The clamped
    leg's direction is the clamp's rotation (its jaws are rigid; a fit to its centerline would
    bend with the hinge at its edge)."""
    x0 = nodes[centre, 0]
    c = pos[centre]
    clamp = np.array([math.cos(theta_rad), math.sin(theta_rad)])
    tail = _direction(c[x0 >= geo["arc"] + 2.5 * geo["extent"]])
    return {
        "angle_deg": -_turn_deg(clamp, tail),  # the clamped leg turns anticlockwise
        "curvature_per_mm": _curvature(c, x0, 0.25 * geo["arc"], 0.75 * geo["arc"]),
    }


def read_draw(dat: Path, ids: dict, geo: dict) -> dict:
    """Springback, the arc's share and the effective free length from a 2-D draw's .dat."""
    tables = ccx.read_dat(dat)
    nodes = ids["nodes"]
    states = {}
    for label, before in (("loaded", 1.0), ("final", None)):
        table = ccx.last(tables, "displacements", "NWIRE", before_s=before)
        if label == "final" and table.time_s < 2.0 - 1e-9:
            raise FeError("ccx output has no converged unloading step")
        pos = nodes.copy()
        ok = table.ids <= len(nodes)
        pos[table.ids[ok] - 1] += table.values[ok, :2]
        states[label] = draw_measures(nodes, ids["centre"], pos, geo, ids["theta"])
    theta_deg = math.degrees(ids["theta"])
    k_l, k_f = states["loaded"]["curvature_per_mm"], states["final"]["curvature_per_mm"]
    dk = k_l - k_f
    total_deg = theta_deg - states["final"]["angle_deg"]
    return {
        "springback_deg": total_deg,
        "arc_springback_deg": theta_deg * dk / k_l,
        "free_length_mm": math.radians(total_deg) / dk - ids["theta"] / k_l,
        "loaded_angle_deg": states["loaded"]["angle_deg"],
        "final_angle_deg": states["final"]["angle_deg"],
        "loaded_radius_mm": 1.0 / k_l,
        "recovered_curvature_per_mm": dk,
    }


def load_increments(sta: Path, bend_deg: float) -> dict:
    """The load step's converged increments from ccx's .sta file: how many, and their median
    and largest size in degrees of die (what the automatic stepping actually took)."""
    inc = []
    for line in Path(sta).read_text().splitlines():
        cols = line.split()
        if len(cols) == 7 and cols[0] == "1" and cols[2].isdigit():  # "3U": a cut back attempt
            inc.append(float(cols[6]) * bend_deg)
    if not inc:
        return {"increments": 0, "increment_deg_median": math.nan, "increment_deg_max": math.nan}
    return {
        "increments": len(inc),
        "increment_deg_median": float(np.median(inc)),
        "increment_deg_max": float(max(inc)),
    }


def rotary_draw_2d(
    wire: Wire,
    die_radius_mm: float,
    bend_deg: float,
    axis: str = "h",
    element: str = "C3D8I",
    *,
    clamp_mm: float = 3.0,
    element_mm: float = 0.3,
    across_elements: int = 8,
    gap_mm: float = 0.02,
    wiper: bool = True,
    max_step_deg: float | None = None,
    roller_mm: float | None = ROLLER_MM,
    penalty_per_e: float = PENALTY_PER_E,
    contact: str = CONTACT,
    die_friction: float | None = None,
    die_turns: bool = True,
    work_dir: Path | None = None,
    timeout_s: float = 3600,
) -> dict:
    """One 2-D rotary draw bend (module docstring). element: CPE8 / CPE8R (plane strain, a wide
    section) or CPS8 / CPS8R (plane stress, a narrow one); the rest of the mesh and the guide's
    gap as named; max_step_deg: the most degrees of die per load increment (None: 5 % of the
    load; ccx's automatic stepping may take less); roller_mm: where the tail's hold on the wiper
    begins (None: the wiper and the pressure die alone); penalty_per_e, contact: the contact
    (surface-to-surface is not converged in the increment); die_friction: Coulomb friction on
    the die and wiper (None: frictionless); die_turns: the die turns with the clamp (False: a
    fixed die the wrapped arc slides round). Returns springback_deg, arc_springback_deg,
    free_length_mm, the loaded and final angles between the legs, the loaded radius of the arc's
    centerline, the load increments taken (increments, increment_deg_median, _max), the run's
    time. FeError when ccx does not converge."""
    if axis not in AXES:
        raise FeError(f"bend axis must be 'h' or 'w', got {axis!r}")
    if not 0 < bend_deg <= 120:
        raise FeError(f"bend angle must lie in (0, 120] deg, got {bend_deg}")
    geo = draw_geometry(wire, die_radius_mm, bend_deg, axis)
    text, ids = draw2d_deck(
        wire,
        geo,
        bend_deg,
        element,
        clamp_mm=clamp_mm,
        element_mm=element_mm,
        across_elements=across_elements,
        gap_mm=gap_mm,
        wiper=wiper,
        max_step_deg=max_step_deg,
        roller_mm=roller_mm,
        penalty_per_e=penalty_per_e,
        contact=contact,
        die_friction=die_friction,
        die_turns=die_turns,
    )
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fe-draw2d-") as tmp:
        run_dir = Path(work_dir) if work_dir is not None else Path(tmp)
        dat = ccx.run(text, run_dir, name="draw2d", threads=1, timeout_s=timeout_s)
        out = read_draw(dat, ids, geo)
        out.update(load_increments(dat.with_suffix(".sta"), bend_deg))
    out.update({"elements": int(ids["elements"]), "run_s": time.perf_counter() - t0})
    return out

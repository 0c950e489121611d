"""The parts of the 2-D rotary draw (models.fe.draw2d): the wire as a strip of quadrilaterals, the
rigid tools (the die, turning with the clamp or fixed, the wiper, the pressure die) as rows of
quads under their faces, the clamp's and the guide's nodes and the contact faces. Pure numpy:
nodes (n, 2) mm in the bending plane, 0-based connectivity; models.fe.draw2d numbers them for ccx.
"""

from __future__ import annotations

import math

import numpy as np

from models.fe.bend import Wire, bend_geometry
from models.fe.errors import FeError

ELEMENTS_2D = ("CPE8R", "CPS8R", "CPE8", "CPS8")
#: the strip as one layer of 3-D elements, 1 mm thick, held in plane strain (u_z = 0)
SLAB_ELEMENTS = ("C3D8I",)
#: rigid facets: degrees of die arc per facet, mm of straight face per facet
DIE_FACET_DEG = 1.5
FACE_FACET_MM = 0.25


def strip_mesh(x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """A structured mesh of 8-node quadrilaterals over the grid x (m+1,) by y (k+1,), mm.

    Returns nodes (n, 2) mm, quads (m k, 8) 0-based in ccx's order (corners anticlockwise,
    then the midsides 1-2, 2-3, 3-4, 4-1) and the node ids of the grid lines: "centre" the
    middle line y = (y0 + yk) / 2 (k even) as (2m+1,) ordered by x."""
    m, k = len(x_mm) - 1, len(y_mm) - 1
    if k % 2:
        raise FeError("the strip needs an even number of elements across")
    xs = np.empty(2 * m + 1)
    xs[0::2], xs[1::2] = x_mm, 0.5 * (x_mm[:-1] + x_mm[1:])
    ys = np.empty(2 * k + 1)
    ys[0::2], ys[1::2] = y_mm, 0.5 * (y_mm[:-1] + y_mm[1:])
    ii, jj = np.meshgrid(np.arange(2 * m + 1), np.arange(2 * k + 1), indexing="ij")
    keep = ~((ii % 2 == 1) & (jj % 2 == 1))  # serendipity: no centre node
    ids = -np.ones(ii.shape, int)
    ids[keep] = np.arange(int(keep.sum()))
    nodes = np.column_stack([xs[ii[keep]], ys[jj[keep]]])
    quads = []
    for a in range(m):
        for b in range(k):
            i, j = 2 * a, 2 * b
            quads.append(
                [
                    ids[i, j],
                    ids[i + 2, j],
                    ids[i + 2, j + 2],
                    ids[i, j + 2],
                    ids[i + 1, j],
                    ids[i + 2, j + 1],
                    ids[i + 1, j + 2],
                    ids[i, j + 1],
                ]
            )
    return nodes, np.array(quads), {"centre": ids[:, k]}


def _rigid_strip(curve: np.ndarray, normal: np.ndarray, depth_mm: float) -> tuple:
    """A row of 4-node quads under a polyline curve (p, 2) (its nodes first), the normal (p, 2)
    pointing out of the rigid body: nodes (2p, 2) and quads (p-1, 4) anticlockwise."""
    nodes = np.vstack([curve, curve - depth_mm * normal])
    p = len(curve)
    quads = np.array([[i, i + 1, p + i + 1, p + i] for i in range(p - 1)])
    a = nodes[quads]
    u, v = a[:, 1] - a[:, 0], a[:, 3] - a[:, 0]
    area = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    quads[area < 0] = quads[area < 0][:, ::-1]
    return nodes, quads


def die_and_wiper(geo: dict, bend_deg: float, x_end_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The die circle from beyond the clamp's final angle to its top, then the wiper face to
    x_end_mm, as one rigid strip (nodes (n, 2), quads (m, 4))."""
    r, cy = geo["die_r"], geo["axis_y"]
    span = bend_deg + 15.0
    phi = np.radians(np.linspace(span, 0.0, max(8, math.ceil(span / DIE_FACET_DEG)) + 1))
    arc = np.column_stack([-r * np.sin(phi), cy + r * np.cos(phi)])
    arc_n = np.column_stack([-np.sin(phi), np.cos(phi)])
    if x_end_mm <= 0:  # no wiper: the circle goes on past the top, away from the tail
        phi = np.radians(
            np.linspace(span, -20.0, max(8, math.ceil((span + 20) / DIE_FACET_DEG)) + 1)
        )
        arc = np.column_stack([-r * np.sin(phi), cy + r * np.cos(phi)])
        return _rigid_strip(arc, np.column_stack([-np.sin(phi), np.cos(phi)]), 0.5)
    xs = np.linspace(0.0, x_end_mm, max(2, math.ceil(x_end_mm / FACE_FACET_MM)) + 1)[1:]
    line = np.column_stack([xs, np.full_like(xs, -0.5 * geo["extent"])])
    curve = np.vstack([arc, line])
    normal = np.vstack([arc_n, np.tile([0.0, 1.0], (len(xs), 1))])
    return _rigid_strip(curve, normal, 0.5)


def turning_die(geo: dict, bend_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The die circle as a rigid strip that turns with the clamp: from beyond the clamp's final
    angle over the top to bend_deg + 10 deg past it, so that its turned arc still reaches past
    the tangent point at the end of the load."""
    r, cy = geo["die_r"], geo["axis_y"]
    span = bend_deg + 15.0
    phi = np.radians(
        np.linspace(span, -bend_deg - 10.0, math.ceil((2 * bend_deg + 25) / DIE_FACET_DEG) + 1)
    )
    arc = np.column_stack([-r * np.sin(phi), cy + r * np.cos(phi)])
    return _rigid_strip(arc, np.column_stack([-np.sin(phi), np.cos(phi)]), 0.5)


def wiper_face(geo: dict, x_end_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The fixed wiper face y = -t/2 under the tail, x in [0, x_end_mm] (rigid strip)."""
    xs = np.linspace(0.0, x_end_mm, max(2, math.ceil(x_end_mm / FACE_FACET_MM)) + 1)
    line = np.column_stack([xs, np.full_like(xs, -0.5 * geo["extent"])])
    return _rigid_strip(line, np.tile([0.0, 1.0], (len(xs), 1)), 0.5)


def pressure_die(geo: dict, gap_mm: float, x_end_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The pressure die's face y = t/2 + gap over x in [-t, x_end_mm] (rigid strip): it reaches
    back past the tangent point, so that the wire drawn onto the die leaves it by opening a gap,
    never by sliding off its edge (contact chatter that stopped the load at 6 deg)."""
    x0 = -geo["extent"]
    xs = np.linspace(x0, x_end_mm, max(2, math.ceil((x_end_mm - x0) / FACE_FACET_MM)) + 1)
    curve = np.column_stack([xs, np.full_like(xs, 0.5 * geo["extent"] + gap_mm)])
    return _rigid_strip(curve, np.tile([0.0, -1.0], (len(xs), 1)), 0.5)


def _edge_faces(quads: np.ndarray, nodes: np.ndarray, y_mm: float, x_min_mm: float) -> list:
    """(element, face) of the strip's boundary edges on y = y_mm with x >= x_min_mm."""
    out = []
    for e, q in enumerate(quads):
        for f in range(4):
            a, b = nodes[q[f]], nodes[q[(f + 1) % 4]]
            if abs(a[1] - y_mm) < 1e-9 and abs(b[1] - y_mm) < 1e-9 and min(a[0], b[0]) >= x_min_mm:
                out.append((e, f"S{f + 1}"))
    return out


def _faces_facing(nodes: np.ndarray, quads: np.ndarray, n_curve: int) -> list:
    """(element, face) of a rigid strip's edges between two curve nodes (ids < n_curve)."""
    out = []
    for e, q in enumerate(quads):
        for f in range(4):
            if q[f] < n_curve and q[(f + 1) % 4] < n_curve:
                out.append((e, f"S{f + 1}"))
    return out


def _extrude(quads: np.ndarray, n_nodes: int) -> np.ndarray:
    """4-node quads (m, 4), anticlockwise in x-y, as 8-node hexahedra (m, 8) over two layers."""
    return np.hstack([quads, quads + n_nodes])


def draw_geometry(wire: Wire, die_radius_mm: float, bend_deg: float, axis: str) -> dict:
    """The strip's extent t, the centerline radius rho, the drawn arc and tail lengths, the die."""
    _, extent, rho = bend_geometry(wire, die_radius_mm, axis)
    arc_mm = rho * math.radians(bend_deg)
    return {
        "extent": extent,
        "rho": rho,
        "arc": arc_mm,
        "tail": arc_mm + 4.0 * extent + 2.0,  # drawn length + a straight part to measure
        "die_r": die_radius_mm + wire.coating_mm,
        "axis_y": -0.5 * extent - (die_radius_mm + wire.coating_mm),
    }


def draw_parts(
    geo: dict,
    bend_deg: float,
    element: str,
    *,
    clamp_mm: float,
    element_mm: float,
    across_elements: int,
    gap_mm: float,
    wiper: bool,
    roller_mm: float | None = None,
    die_turns: bool = True,
) -> dict:
    """The meshes (wire, die and wiper, pressure die), node ids (1-based starts), the clamp's
    nodes, the contact faces and the centerline of the 2-D draw."""
    if element not in ELEMENTS_2D + SLAB_ELEMENTS:
        known = ", ".join(ELEMENTS_2D + SLAB_ELEMENTS)
        raise FeError(f"2-D element must be one of {known}, got {element!r}")
    t = geo["extent"]
    # the clamp and the drawn wire meshed apart, so that an element edge lies on the clamp's edge
    n_clamp = max(2, math.ceil(clamp_mm / element_mm))
    n_wire = max(4, math.ceil(geo["tail"] / element_mm))
    x = np.concatenate(
        [np.linspace(-clamp_mm, 0.0, n_clamp + 1), np.linspace(0.0, geo["tail"], n_wire + 1)[1:]]
    )
    nodes, quads, grid = strip_mesh(x, np.linspace(-0.5 * t, 0.5 * t, across_elements + 1))
    if die_turns:  # as on the machine: the wrapped arc rides the die, it does not slide on it
        die_n, die_q = turning_die(geo, bend_deg)
        wipe_n, wipe_q = wiper_face(geo, geo["tail"] + 1.0) if wiper else (np.zeros((0, 2)), None)
    else:  # a fixed die: the wrapped arc slides round it with the clamp
        die_n, die_q = die_and_wiper(geo, bend_deg, geo["tail"] + 1.0 if wiper else 0.0)
        wipe_n, wipe_q = np.zeros((0, 2)), None
    wipe_q = np.zeros((0, 4), int) if wipe_q is None else wipe_q
    plate_n, plate_q = pressure_die(geo, gap_mm, geo["tail"] + 1.0)
    # the clamp's jaws hold the faces (the whole section held: the same springback within
    # 1.5 %, but the load stops with cutbacks at 21 % in 1.5 deg increments)
    faces = np.isclose(np.abs(nodes[:, 1]), 0.5 * t)
    clamp = np.flatnonzero((nodes[:, 0] <= 1e-9) & (faces | np.isclose(nodes[:, 0], -clamp_mm)))
    # the guide holds the tail straight: the inner face's nodes that stay on the wiper (they end
    # at x >= roller_mm) slide in x only while bending (no reverse bend of the tail in the guide)
    inner = np.isclose(nodes[:, 1], -0.5 * t)
    far = nodes[:, 0] >= geo["arc"] + (roller_mm or 0.0) - 1e-9
    roller = np.flatnonzero(inner & far) if roller_mm is not None else np.zeros(0, int)
    parts = {
        "nodes": nodes, "quads": quads, "die_n": die_n, "die_q": die_q, "plate_n": plate_n,
        "plate_q": plate_q, "clamp": clamp, "roller": roller, "centre": grid["centre"], "layers": 1,
        "wipe_n": wipe_n, "wipe_q": wipe_q, "die_turns": die_turns,
        "wipe_f": _faces_facing(wipe_n, wipe_q, len(wipe_n) // 2),
        "win": _edge_faces(quads, nodes, -0.5 * t, 0.0),
        "wout": _edge_faces(quads, nodes, 0.5 * t, 0.0),
        "die_f": _faces_facing(die_n, die_q, len(die_n) // 2),
        "plate_f": _faces_facing(plate_n, plate_q, len(plate_n) // 2),
        "rigid": "CPE4" if element.startswith("CPE") else "CPS4",
    }  # fmt: skip
    return _as_slab(parts) if element in SLAB_ELEMENTS else parts


def _as_slab(parts: dict) -> dict:
    """The 2-D parts as one layer of hexahedra (corners only, two node layers): a quad's edge
    f is the hexahedron's face f + 2."""
    n_w, n_d, n_p = len(parts["nodes"]), len(parts["die_n"]), len(parts["plate_n"])
    out = dict(parts, layers=2, rigid="C3D8", centre=parts["centre"][0::2])
    tools = (("quads", n_w), ("die_q", n_d), ("plate_q", n_p), ("wipe_q", len(parts["wipe_n"])))
    for key, n in tools:
        out[key] = _extrude(parts[key][:, :4], n)
    for key in ("win", "wout", "die_f", "plate_f", "wipe_f"):
        out[key] = [(e, f"S{int(f[1:]) + 2}") for e, f in parts[key]]
    for key in ("clamp", "roller"):
        out[key] = np.concatenate([parts[key], parts[key] + n_w])
    return out

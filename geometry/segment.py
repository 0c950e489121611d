"""Segmentation of the centerline into straights and bends, and torsions inside straights (4.3.2).

Bends are where the curvature magnitude exceeds a threshold normalized to the global extremum
(the paper's first filter); regions closer than MERGE_MM are merged (second filter), regions
whose enclosed turning is below MIN_BEND_DEG are dropped (third filter). A straight between two
bends may hold a torsion: its ramp of the section angle is :mod:`geometry.torsion_ramp`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.centerline import WireCenterline

KAPPA_FLOOR = 0.015  # 1/mm: below this no bend (rho > 67 mm)
KAPPA_REL = 0.12  # of the global curvature maximum
MERGE_MM = 0.6
SAME_BEND_MM = 2.0
KINK_DEG = 5.0
#: two opposite curvature bumps closer than this are a jog of the centerline (a section that
#: changes, as at a stripped end seen from one side), not two bends, unless the wire turns
JOG_MM = 2.0
MIN_BEND_DEG = 1.5
END_GUARD_MM = 3.0
#: the course before and after a curvature region is a line fitted over this length, mm
CHORD_MM = 2.0


@dataclass
class Region:
    kind: str  # "S" or "B"
    i0: int  # first sample index (inclusive)
    i1: int  # last sample index (inclusive)


def bend_regions(cl: WireCenterline) -> list[tuple[int, int]]:
    """Index ranges [(i0, i1)] of the bends along the centerline, in order."""
    kap = np.linalg.norm(cl.curvature, axis=1)
    inner = kap[cl.valid] if cl.valid.any() else kap
    thr = max(KAPPA_FLOOR, KAPPA_REL * float(np.percentile(inner, 99.5)))
    on = kap > thr
    # only the rebuilt leg ends are no measurement; gaps inside are bridged by the spline
    iv = np.flatnonzero(cl.valid)
    if len(iv):
        on[: iv[0]] = False
        on[iv[-1] + 1 :] = False
    edges = np.diff(np.r_[0, on.astype(int), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    regions: list[list[int]] = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        if regions and _one_bend(cl, regions[-1], a, b):
            regions[-1][1] = b
        else:
            regions.append([a, b])
    regions = _without_jogs(cl, regions)
    bounds = [0] + [i for r in regions for i in r] + [len(cl.arc_mm) - 1]
    out = []
    lo_mm = cl.arc_mm[iv[0]] + END_GUARD_MM if len(iv) else 0.0
    hi_mm = cl.arc_mm[iv[-1]] - END_GUARD_MM if len(iv) else cl.arc_mm[-1]
    for k, (a, b) in enumerate(regions):
        if cl.arc_mm[b] < lo_mm or cl.arc_mm[a] > hi_mm:
            continue  # a leg end: its last cuts see the end face, no bend can be there
        # the net turn across the region (its tangent before against after): a jog, curving one
        # way and back, turns by nothing however curved it is
        turn = min(_turn_deg(cl, a, b), _net_turn_deg(cl, a, b, bounds[2 * k], bounds[2 * k + 3]))
        # a slight turn where the sections were not measured is the spline's, not the wire's
        bridged = cl.valid[a : b + 1].mean() < 0.5 and turn < KINK_DEG
        if turn >= MIN_BEND_DEG and not bridged:
            out.append((int(a), int(b)))
    return out


def _net_turn_deg(cl: WireCenterline, i0: int, i1: int, lo: int, hi: int) -> float:
    """The angle (deg) between the wire's course before sample i0 and after i1: lines fitted
    over up to CHORD_MM outside the region, not past samples lo and hi (the neighbouring
    regions). Such a line's direction is steady where a tangent is not: noise of a few
    micrometres turns the tangents of a straight by a degree or two, a 2 mm line by a tenth."""
    arc = cl.arc_mm
    j0 = max(int(np.searchsorted(arc, arc[i0] - CHORD_MM)), lo)
    j1 = min(int(np.searchsorted(arc, arc[i1] + CHORD_MM, side="right")) - 1, hi)
    if j0 >= i0 or j1 <= i1:  # no room outside: the tangents at the region's ends
        t0, t1 = cl.tangents[i0], cl.tangents[i1]
    else:
        t0, t1 = _course(cl.points_mm[j0 : i0 + 1]), _course(cl.points_mm[i1 : j1 + 1])
    cos = float(t0 @ t1) / max(float(np.linalg.norm(t0) * np.linalg.norm(t1)), 1e-12)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _course(points: np.ndarray) -> np.ndarray:
    """The direction (3,) of the line fitted to the ordered points (k, 3), from first to last."""
    d = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)[2][0]
    return d if float(d @ (points[-1] - points[0])) >= 0 else -d


def _one_bend(cl: WireCenterline, prev: list[int], a: int, b: int) -> bool:
    """Whether the curvature region [a, b] continues prev [i0, i1]: closer than MERGE_MM, or
    closer than SAME_BEND_MM and curving the same way or one of them a mere kink (turning less
    than KINK_DEG): a bend whose middle or edge a scan saw poorly dips below the threshold, and
    no die leaves so short a straight between two bends."""
    gap = cl.arc_mm[a] - cl.arc_mm[prev[1]]
    if gap < MERGE_MM:
        return True
    if gap >= SAME_BEND_MM:
        return False
    k0 = cl.curvature[prev[0] : prev[1] + 1].sum(axis=0)
    k1 = cl.curvature[a : b + 1].sum(axis=0)
    cos = float(k0 @ k1) / max(float(np.linalg.norm(k0) * np.linalg.norm(k1)), 1e-12)
    return bool(cos > 0.9 or min(_turn_deg(cl, *prev), _turn_deg(cl, a, b)) < KINK_DEG)


def _turn_deg(cl: WireCenterline, i0: int, i1: int) -> float:
    """The turning (deg) of the centerline's tangent over samples i0..i1."""
    ds = np.gradient(cl.arc_mm)[i0 : i1 + 1]
    return float(np.degrees(np.sum(np.linalg.norm(cl.curvature[i0 : i1 + 1], axis=1) * ds)))


def _without_jogs(cl: WireCenterline, regs: list[list[int]]) -> list[list[int]]:
    """Curvature regions [[i0, i1], ...] with every jog (two neighbours closer than JOG_MM whose
    curvature points opposite ways and across which the tangent turns by less than
    MIN_BEND_DEG) removed."""
    out: list[list[int]] = []
    for a, b in regs:
        if out and cl.arc_mm[a] - cl.arc_mm[out[-1][1]] < JOG_MM:
            pa, pb = out[-1]
            k_prev = cl.curvature[pa : pb + 1].sum(axis=0)
            k_this = cl.curvature[a : b + 1].sum(axis=0)
            t0, t1 = cl.tangents[max(pa - 2, 0)], cl.tangents[min(b + 2, len(cl.arc_mm) - 1)]
            turn = np.degrees(np.arccos(np.clip(float(t0 @ t1), -1.0, 1.0)))
            if float(k_prev @ k_this) < 0 and turn < MIN_BEND_DEG:
                out.pop()
                continue
        out.append([a, b])
    return out


def regions(cl: WireCenterline) -> list[Region]:
    """Alternating S and B regions covering the centerline, starting and ending with S."""
    bends = bend_regions(cl)
    out: list[Region] = []
    prev = 0
    for a, b in bends:
        out.append(Region("S", prev, a - 1))
        out.append(Region("B", a, b))
        prev = b + 1
    out.append(Region("S", prev, len(cl.arc_mm) - 1))
    return out

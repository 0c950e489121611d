"""Which end of a scanned part comes first: the canonical direction of its elements.

A scan does not say which end is first, and the centerline comes out from either. The
traversal starts at the end of the longer end leg (legs within LEG_TIE_MM tie: then at the end
point with the smaller x, then y, then z, to 0.1 mm): :func:`orient` reads it off the elements
along the centerline's order. Extracting the elements costs a tenth of an analysis and, when
the centerline came out from the other end, the rule needed them twice (along its order, then
along the reverse); :func:`oriented_elements` guesses the direction first from the curvature's
regions and extracts once when the guess is right, with the same elements bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from geometry.centerline import WireCenterline
from geometry.elements import Element
from geometry.segment import regions

#: end legs within this of each other tie (mm): the end points decide the direction
LEG_TIE_MM = 0.5
#: a tie of the legs' regions is called within this (mm): they end where the curvature's
#: threshold does, up to 2.9 mm off the elements' tangent points on the 73 reference scans
GUESS_TIE_MM = 3.0
#: how far from the tie a reading from the other end must be to say what the centerline's own
#: order reads (the two directions' leg lengths agreed within 0.0062 mm on the reference scans)
ORIENT_MARGIN_MM = 0.1

#: the elements along a centerline and, per straight, the measured sections of its line
Extract = Callable[[WireCenterline], tuple[list[Element], list[int]]]


def length_mm(e: Element) -> float:
    """A straight's or a torsion's length, mm; 0 for a bend (and for a length the coverage
    contract left unmeasured, which comes after every use of this)."""
    return 0.0 if e["kind"] == "B" else (e["length_mm"] or 0.0)


def orient(cl: WireCenterline, elems_fwd: list[Element]) -> bool:
    """True when the canonical direction is the reverse of the centerline's order (elems_fwd:
    its elements along that order)."""
    first, last = length_mm(elems_fwd[0]), length_mm(elems_fwd[-1])
    if abs(first - last) > LEG_TIE_MM:
        return last > first
    return _ends_reversed(cl)


def _ends_reversed(cl: WireCenterline) -> bool:
    """The tie's rule: True when the end point with the smaller x, then y, then z (to 0.1 mm)
    is the centerline's last."""
    a, b = np.round(cl.points_mm[0], 1), np.round(cl.points_mm[-1], 1)
    return tuple(b) < tuple(a)


def oriented_elements(
    cl: WireCenterline, extract: Extract, reverse: bool
) -> tuple[WireCenterline, list[Element], list[int]]:
    """The centerline in the canonical direction (reverse: in the other) and what extract gives
    along it, the same as extracting along cl's order and then, when :func:`orient` says so,
    along its reverse; the direction guessed first (:func:`guessed_orient`), so that a right
    guess extracts once. Going against cl's order, the reverse's own legs say what cl's order
    reads, unless within ORIENT_MARGIN_MM of the tie (then cl's order is extracted too)."""
    if guessed_orient(cl) == reverse:
        elems, line_sections = extract(cl)
        if orient(cl, elems) == reverse:
            return cl, elems, line_sections
        back = cl.reversed()
        return back, *extract(back)
    back = cl.reversed()
    elems_back, sections_back = extract(back)
    if _orient_from_back(back, elems_back) not in (None, reverse):
        return back, elems_back, sections_back
    elems, line_sections = extract(cl)
    if orient(cl, elems) == reverse:
        return cl, elems, line_sections
    return back, elems_back, sections_back


def guessed_orient(cl: WireCenterline) -> bool:
    """:func:`orient` guessed before the elements: from the curvature's first and last straight
    regions when they differ by more than GUESS_TIE_MM, else from the end points."""
    regs, s = regions(cl), cl.arc_mm
    first, last = (float(s[r.i1] - s[r.i0]) for r in (regs[0], regs[-1]))
    if abs(first - last) > GUESS_TIE_MM:
        return last > first
    return _ends_reversed(cl)


def _orient_from_back(back: WireCenterline, elems_back: list[Element]) -> bool | None:
    """What :func:`orient` reads along the reverse of back, from back's own elements
    elems_back: None when its legs are within ORIENT_MARGIN_MM of the tie, or tie and its end
    points round to one."""
    first, last = length_mm(elems_back[-1]), length_mm(elems_back[0])
    gap = abs(first - last)
    if gap > LEG_TIE_MM + ORIENT_MARGIN_MM:
        return last > first
    a, b = np.round(back.points_mm[-1], 1), np.round(back.points_mm[0], 1)
    if gap < LEG_TIE_MM - ORIENT_MARGIN_MM and tuple(a) != tuple(b):
        return tuple(b) < tuple(a)
    return None

"""The paper's classification of design elements (its Fig. 3) and the element table of an analysis.

Straights ``S`` and torsions ``T`` are their own classes; a bend is ``B_h`` or ``B_w`` (its axis)
with a small or large radius (relative to the section extent in its bending plane), an angle
class (acute, right, obtuse, U) and ``R`` when it is a reverse bend (its plane turned by 180 deg
from the previous bend's).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, cast

from geometry.elements import Element

#: a bend's radius is "small" below this multiple of the section extent in its bending plane
SMALL_RADIUS_FACTOR = 2.0


def angle_class(angle_deg: float) -> str:
    """acute (< 89.5 deg), right (89.5..90.5), obtuse (< 179.5) or U."""
    if angle_deg < 89.5:
        return "acute"
    if angle_deg <= 90.5:
        return "right"
    if angle_deg < 179.5:
        return "obtuse"
    return "U"


def classify(e: Element, wire: Mapping[str, float]) -> str:
    """The paper's class of one element: S, T, B_h/B_w with radius and angle class, R = reverse.

    wire: the section as scanned (``width_mm``, ``height_mm``), mm.
    """
    if e["kind"] != "B":
        return e["kind"]
    extent = wire["height_mm"] if e["axis"] == "h" else wire["width_mm"]
    size = "small R" if e["radius_mm"] < SMALL_RADIUS_FACTOR * extent else "large R"
    rev = ", R" if abs(abs(e.get("rotation_deg", 0.0)) - 180.0) < 5.0 else ""
    return f"B_{e['axis']} {size}, {angle_class(e['angle_deg'])}{rev}"


def element_table(analysis: Mapping[str, Any]) -> str:
    """The text table of an analysis in its JSON shape (:meth:`geometry.analyze.Analysis.to_dict`):
    a header line (file, wire, element count, seconds), then one row per element with its class
    and its length, angle, radius, rotation and twist where it has them, and a bend's section
    as bent (inner and outer width across its bending plane, keystone ratio); "-" for a
    quantity the scan did not measure, and below the rows each reason once."""
    w = analysis["wire"]
    lines = [
        f"{analysis['file']}: wire {w['width_mm']:.3f} x {w['height_mm']:.3f} mm, edge radius "
        f"{w['edge_radius_mm']:.3f} mm (as scanned), {len(analysis['elements'])} elements, "
        f"{analysis['seconds']:.2f} s",
        f"{'#':>2}  {'class':<28} {'length mm':>10} {'angle deg':>10} {'radius mm':>10} "
        f"{'rotation':>9} {'twist deg':>10} {'inner mm':>9} {'outer mm':>9} {'keystone':>9}",
    ]
    for i, e in enumerate(analysis["elements"]):

        def f(key: str, fmt: str = "10.3f", e: Mapping[str, Any] = e) -> str:
            width = int(fmt.split(".")[0])
            if key in e and e[key] is None:  # not measured
                return format("-", f">{width}")
            return format(e[key], fmt) if key in e else " " * width

        lines.append(
            f"{i:>2}  {classify(cast(Element, e), w):<28} {f('length_mm')} {f('angle_deg')} "
            f"{f('radius_mm')} {f('rotation_deg', '9.2f')} {f('twist_deg')} "
            f"{f('inner_width_mm', '9.3f')} {f('outer_width_mm', '9.3f')} "
            f"{f('keystone_ratio', '9.4f')}"
        )
    reasons = dict.fromkeys(
        u["reason"] for e in analysis["elements"] for u in e.get("unmeasured", ())
    )
    lines += [f"not measured: {r}" for r in reasons]
    return "\n".join(lines)

"""Design files: the reference part ``w`` as wire + ordered design elements.

A design file is JSON in the element shape that ``hairpin-watch analyze --json`` prints::

    {"name": "paper-3x60",
     "wire": {"width_mm": 4.5, "height_mm": 2.36, "edge_radius_mm": 0.7, "coating_mm": 0.1},
     "material": {"youngs_modulus_gpa": 88, "swift_k_mpa": 441, "swift_eps0": 0.002, "swift_n": 0.33},
     "elements": [{"kind": "S", "length_mm": 60.0},
                  {"kind": "B", "angle_deg": 60.0, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
                  {"kind": "T", "twist_deg": 90.0, "length_mm": 12.0}, ...]}

Conventions (shared with ``geometry`` and ``plant_fmu``):

- ``wire`` holds the copper conductor's sizes; ``coating_mm`` (default 0.1) comes on top. A scan
  shows conductor + 2 x coating; ``analyze`` reports what the scan shows.
- A bend's ``radius_mm`` is the die radius (the inner radius of the bent surface).
- ``axis`` ``h``: bend in height direction (the height lies in the bending plane); ``w``: in width
  direction, where the metamodel sees width and height swapped.
- ``rotation_deg`` of a bend: signed angle, about the wire axis along the straight before it, from
  the previous bend's plane (its curvature direction) to this bend's; 0 for the first bend. 0 or 180
  keeps a part planar.
- ``material`` is optional; the cell's config may override it.
- A bend may carry ``tolerance_deg`` and a straight ``tolerance_mm`` (the +- tolerance of its
  angle and length); without them the defaults +-0.1 deg and +-0.2 mm hold
  (:mod:`hairpin_watch.tolerance`; cell.toml [tolerance] overrides both).

This module is pure: it parses and checks dicts; reading the file is :func:`load_design`.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from hairpin_watch.errors import UserError
from plant_fmu.variables import REFERENCE_MATERIAL, REFERENCE_WIRE

if TYPE_CHECKING:
    from geometry.elements import Element

DEFAULT_COATING_MM = REFERENCE_WIRE["coating_mm"]
DEFAULT_MATERIAL = dict(REFERENCE_MATERIAL)
ELEMENT_KINDS = ("S", "B", "T")


@dataclass(frozen=True)
class Bend:
    """One bend of a design, as the machine makes it (one bending operation)."""

    index: int  # position of the bend among the bends, 0-based
    element_index: int  # position in the design's element list
    angle_deg: float  # reference angle w_k (after springback)
    radius_mm: float  # die radius
    axis: str  # "h" or "w"
    rotation_deg: float  # bend plane rotation from the previous bend
    feed_mm: float  # straight (and torsion) length fed before this bend
    twist_deg: float  # torsion in that feed
    tolerance_deg: float | None = None  # +- tolerance of the angle (None: the default)


@dataclass
class Design:
    name: str
    wire: dict[str, float]
    material: dict[str, float]
    elements: list[Element]
    source: str = ""
    bends: list[Bend] = field(init=False)

    def __post_init__(self) -> None:
        self.bends = bends_of(self.elements)

    @property
    def tail_feed_mm(self) -> float:
        """Length after the last bend (the second leg)."""
        tail: list[Mapping[str, Any]] = list(
            self.elements[self.bends[-1].element_index + 1 :] if self.bends else self.elements
        )
        return float(sum(e.get("length_mm", 0.0) for e in tail))

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "wire": dict(self.wire),
            "material": dict(self.material),
            "elements": [dict(e) for e in self.elements],
        }


def _number(
    value: Any,
    what: str,
    *,
    positive: bool = False,
    low: float | None = None,
    high: float | None = None,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"{what} must be a finite number, got {value!r}")
    value = float(value)
    if positive and value <= 0:
        raise UserError(f"{what} must be positive, got {value:g}")
    if low is not None and value < low:
        raise UserError(f"{what} must be at least {low:g}, got {value:g}")
    if high is not None and value > high:
        raise UserError(f"{what} must be at most {high:g}, got {value:g}")
    return value


def check_wire(wire: Any) -> dict[str, float]:
    """Validate a wire dict (conductor sizes + coating); return it with floats and defaults."""
    if not isinstance(wire, dict):
        raise UserError("design: 'wire' must be an object with width_mm, height_mm, edge_radius_mm")
    out = {}
    for key in ("width_mm", "height_mm", "edge_radius_mm"):
        if key not in wire:
            raise UserError(f"design: wire.{key} is missing")
        out[key] = _number(wire[key], f"wire.{key}", positive=key != "edge_radius_mm", low=0.0)
    out["coating_mm"] = _number(
        wire.get("coating_mm", DEFAULT_COATING_MM), "wire.coating_mm", low=0.0
    )
    if out["edge_radius_mm"] >= 0.5 * min(out["width_mm"], out["height_mm"]):
        raise UserError(
            f"wire.edge_radius_mm {out['edge_radius_mm']:g} must be below half the "
            f"smaller side ({0.5 * min(out['width_mm'], out['height_mm']):g})"
        )
    return out


_WIRE_SPEC = re.compile(
    r"^\s*(?P<w>\d+(?:\.\d*)?)\s*x\s*(?P<h>\d+(?:\.\d*)?)\s*r\s*(?P<r>\d+(?:\.\d*)?)"
    r"(?:\s*c\s*(?P<c>\d+(?:\.\d*)?))?\s*$",
    re.IGNORECASE,
)


def wire_from_spec(text: str) -> dict[str, float]:
    """``"4.5x2.36r0.7"`` (conductor width x height, edge radius; ``c0.12`` for a coating other
    than the default) -> a checked wire dict; UserError for another form."""
    m = _WIRE_SPEC.match(str(text))
    if m is None:
        raise UserError(
            f"wire {text!r}: expected WIDTHxHEIGHTrRADIUS in mm, e.g. 4.5x2.36r0.7 "
            "(and cCOATING for a coating other than 0.1 mm)"
        )
    wire: dict[str, Any] = {
        "width_mm": float(m["w"]),
        "height_mm": float(m["h"]),
        "edge_radius_mm": float(m["r"]),
    }
    if m["c"] is not None:
        wire["coating_mm"] = float(m["c"])
    return check_wire(wire)


def check_material(material: Any) -> dict[str, float]:
    if material is None:
        return dict(DEFAULT_MATERIAL)
    if not isinstance(material, dict):
        raise UserError("design: 'material' must be an object")
    out = dict(DEFAULT_MATERIAL)
    for key in DEFAULT_MATERIAL:
        if key in material:
            out[key] = _number(material[key], f"material.{key}", positive=True)
    return out


def check_elements(elements: Any) -> list[Element]:
    """Validate an element list; return normalized copies (floats, defaults filled in)."""
    if not isinstance(elements, list) or not elements:
        raise UserError("design: 'elements' must be a non-empty list")
    out = []
    for i, element in enumerate(elements):
        if not isinstance(element, dict) or element.get("kind") not in ELEMENT_KINDS:
            raise UserError(f"design: element {i} must have kind S, B or T, got {element!r:.60}")
        e = dict(element)
        kind = e["kind"]
        where = f"element {i} ({kind})"
        if kind == "S":
            e["length_mm"] = _number(e.get("length_mm"), f"{where} length_mm", positive=True)
            if "tolerance_mm" in e:
                e["tolerance_mm"] = _number(
                    e["tolerance_mm"], f"{where} tolerance_mm", positive=True
                )
        elif kind == "T":
            e["length_mm"] = _number(e.get("length_mm"), f"{where} length_mm", positive=True)
            e["twist_deg"] = _number(e.get("twist_deg"), f"{where} twist_deg", low=-360, high=360)
        else:
            e["angle_deg"] = _number(
                e.get("angle_deg"), f"{where} angle_deg", positive=True, high=180.0
            )
            e["radius_mm"] = _number(e.get("radius_mm"), f"{where} radius_mm", positive=True)
            if e.get("axis", "h") not in ("h", "w"):
                raise UserError(f"{where} axis must be 'h' or 'w', got {e.get('axis')!r}")
            e["axis"] = e.get("axis", "h")
            e["rotation_deg"] = _number(
                e.get("rotation_deg", 0.0), f"{where} rotation_deg", low=-360, high=360
            )
            if "tolerance_deg" in e:
                e["tolerance_deg"] = _number(
                    e["tolerance_deg"], f"{where} tolerance_deg", positive=True
                )
        out.append(e)
    if out[0]["kind"] == "B" or out[-1]["kind"] == "B":
        raise UserError("design: a hairpin starts and ends with a straight leg (S or T)")
    for a, b in zip(out, out[1:]):
        if a["kind"] == "B" and b["kind"] == "B":
            raise UserError("design: two bends follow each other without a straight between them")
    return cast("list[Element]", out)


def bends_of(elements: list[Element]) -> list[Bend]:
    """The bends of a (checked) element list with the feed before each one."""
    bends: list[Bend] = []
    feed_mm = 0.0
    twist_deg = 0.0
    for i, e in enumerate(elements):
        if e["kind"] == "B":
            bends.append(
                Bend(
                    index=len(bends),
                    element_index=i,
                    angle_deg=e["angle_deg"],
                    radius_mm=cast(float, e["radius_mm"]),  # a number: checked above
                    axis=e["axis"],
                    rotation_deg=e.get("rotation_deg", 0.0) if bends else 0.0,
                    feed_mm=feed_mm,
                    twist_deg=twist_deg,
                    tolerance_deg=cast(Mapping[str, Any], e).get("tolerance_deg"),
                )
            )
            feed_mm = twist_deg = 0.0
        else:
            leg: Mapping[str, Any] = e
            feed_mm += leg["length_mm"]
            twist_deg += leg.get("twist_deg", 0.0)
    return bends


def design_from_dict(data: Any, source: str = "") -> Design:
    if not isinstance(data, dict):
        raise UserError(f"{source or 'design'}: expected a JSON object")
    design = Design(
        name=str(data.get("name") or Path(source).stem or "part"),
        wire=check_wire(data.get("wire")),
        material=check_material(data.get("material")),
        elements=check_elements(data.get("elements")),
        source=source,
    )
    if not design.bends:
        raise UserError(f"{source or 'design'}: the design has no bend")
    return design


def load_design(path: str | Path) -> Design:
    """Read a design file (JSON). A CAD STL of the part goes through the geometry model instead
    (see :func:`hairpin_watch.reference.design_from_cad`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"design file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read design file {path}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return design_from_dict(data, source=str(path))

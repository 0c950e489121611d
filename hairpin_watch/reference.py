"""The reference part w from a CAD STL, analyzed by the same geometry model as the scans
(the paper's way: reference and measured contour go through one model)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from geometry.elements import DESIGN_KEYS
from hairpin_watch.design import DEFAULT_COATING_MM, Design, design_from_dict
from hairpin_watch.errors import UserError


def design_dict_from_analysis(
    analysis: dict[str, Any],
    *,
    name: str,
    wire: dict[str, float] | None = None,
    material: dict[str, float] | None = None,
    coating_mm: float = DEFAULT_COATING_MM,
) -> dict[str, Any]:
    """A design dict from an ``analyze --json`` dict.

    The CAD model shows the wire as made (conductor + 2 x coating), like a scan; without an explicit
    ``wire`` the conductor is the analyzed section minus the coating. A bend's analyzed inner
    radius is the die radius (the die touches the inner surface).
    """
    if wire is None:
        seen = analysis["wire"]
        wire = {
            "width_mm": round(seen["width_mm"] - 2 * coating_mm, 3),
            "height_mm": round(seen["height_mm"] - 2 * coating_mm, 3),
            "edge_radius_mm": round(max(seen.get("edge_radius_mm", 0.0) - coating_mm, 0.0), 3),
            "coating_mm": coating_mm,
        }
    elements = []
    for e in analysis["elements"]:
        keys = DESIGN_KEYS.get(e.get("kind", ""))
        if keys is None:
            raise UserError(f"CAD model: unknown element kind {e.get('kind')!r}")
        for gap in e.get("unmeasured", ()):  # a design needs every number
            raise UserError(f"CAD model: {gap['quantity']} not measured: {gap['reason']}")
        elements.append({k: e[k] for k in keys if k in e})
    out = {
        "name": name,
        "wire": wire,
        "elements": elements,
        "source": "CAD STL analyzed by the geometry model",
    }
    if material is not None:
        out["material"] = material
    return out


def design_from_cad(
    path: str | Path,
    *,
    wire: dict[str, float] | None = None,
    material: dict[str, float] | None = None,
) -> Design:
    """Analyze a CAD STL of the part into a Design (UserError / ScanError on a bad file)."""
    from geometry.analyze import analyze_file
    from geometry.errors import NominalWireNeeded

    path = Path(path)
    if not path.is_file():
        raise UserError(f"design file not found: {path}")
    try:
        analysis = analyze_file(path).to_dict()
    except NominalWireNeeded as exc:
        raise UserError(
            f"{exc}, and a design is measured off the whole part: give a CAD export, or a scan "
            "seen from all around"
        ) from None
    data = design_dict_from_analysis(analysis, name=path.stem, wire=wire, material=material)
    return design_from_dict(data, source=str(path))


def load_any_design(path: str | Path) -> Design:
    """A design from a JSON design file or a CAD STL (by suffix)."""
    from hairpin_watch.design import load_design

    path = Path(path)
    if path.suffix.lower() == ".stl":
        return design_from_cad(path)
    return load_design(path)

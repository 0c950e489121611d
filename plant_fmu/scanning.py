"""The virtual cell's scanner: profiles of what a scan of a bent part looks like.

``ideal``: the part as designed in section (the nominal rounded rectangle everywhere), seen from
all around, noise 0.01 mm, holes, partial end faces, a random pose (the scanner before issue 9).
``realistic`` (the default): the section as the bend leaves it (keystone, mean width and thinning
of every bend from the plant's relation, :mod:`plant_fmu.bent_section`; stripped leg ends
without coating), the part on a table seen from three views above it (ray casting: the face on
the table and whatever faces down is never seen), registration seams between the views, spikes,
noise 0.01 mm, holes, partial end faces, a random pose. The scans are made by
:mod:`geometry.sweep`, :mod:`geometry.deformed_wire` and :mod:`geometry.scanner`; the daemon
that reads them knows only the design and its nominal wire.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from plant_fmu.bent_section import bent_section
from plant_fmu.errors import PlantError

#: the virtual cell's scanner by default (cell and demo say which in their first line)
DEFAULT_PROFILE = "realistic"


@dataclass(frozen=True)
class ScannerProfile:
    """What a scan shows: deformed sections, stripped leg ends (mm, each end), views from above
    (0: from all around), noise sd, holes, spikes and the registration seam size, mm."""

    deformed: bool
    stripped_mm: float
    views: int
    sigma_mm: float = 0.01
    holes: int = 6
    spikes: int = 0
    seam_mm: float = 0.0

    def describe(self) -> str:
        """One line for a log: what this profile puts into a scan."""
        if not self.deformed and not self.views:
            return f"nominal sections, all around, noise {self.sigma_mm:g} mm, {self.holes} holes"
        return (
            f"bent sections (FE keystone), stripped ends {self.stripped_mm:g} mm, {self.views} "
            f"views from above, seams {self.seam_mm:g} mm, {self.spikes} spikes, noise "
            f"{self.sigma_mm:g} mm, {self.holes} holes"
        )


PROFILES = {
    "ideal": ScannerProfile(deformed=False, stripped_mm=0.0, views=0),
    "realistic": ScannerProfile(deformed=True, stripped_mm=8.0, views=3, spikes=150, seam_mm=0.01),
}


def profile(name: str) -> ScannerProfile:
    """The profile called name; PlantError names the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise PlantError(
            f"scanner profile {name!r}: use one of {', '.join(sorted(PROFILES))}"
        ) from None


def part_deformation(elements: list[dict[str, Any]], wire: dict[str, float], stripped_mm: float):
    """The bent part's sections for :func:`geometry.sweep.sweep_mesh`: per bend the plant's
    keystone, mean width and thinning of the conductor (wire: sizes and coating_mm; a bend's
    radius_mm is the inner radius of the coated wire, on the die) -> a
    :class:`geometry.deformed_wire.Deformation`."""
    from geometry.deformed_wire import BendSection, Deformation

    coating = float(wire.get("coating_mm", 0.1))
    sections = []
    for e in elements:
        if e["kind"] != "B":
            continue
        h_bend = e.get("axis", "h") == "h"
        across, extent = (
            (wire["width_mm"], wire["height_mm"])
            if h_bend
            else (wire["height_mm"], wire["width_mm"])
        )
        s = bent_section(across, extent, wire["edge_radius_mm"], e["radius_mm"], coating)
        sections.append(
            BendSection.from_keystone(
                s["keystone_ratio"], s["flank_half_mm"], s["mean_width_factor"], s["extent_factor"]
            )
        )
    return Deformation(tuple(sections), stripped_mm=stripped_mm, coating_mm=coating)


def scan_result(
    elements: list[dict[str, Any]],
    wire: dict[str, float],
    *,
    seed: int,
    name: str = DEFAULT_PROFILE,
    sigma_mm: float | None = None,
    holes: int | None = None,
    point_cloud: bool = False,
):
    """A scan of the bent part (its elements as bent; wire: the true conductor with coating_mm)
    under the profile called name (its noise and holes overridden when given): a mesh, or with
    point_cloud a cloud of the same views -> (:class:`geometry.scanner.ScanResult`, the
    :class:`geometry.deformed_wire.Deformation` it was bent with or None); deterministic for a
    seed."""
    from dataclasses import replace

    from geometry import scanner, sweep
    from geometry.wire import scanned_wire

    p = profile(name)
    p = replace(
        p,
        sigma_mm=p.sigma_mm if sigma_mm is None else sigma_mm,
        holes=p.holes if holes is None else holes,
    )
    section_map = part_deformation(elements, wire, p.stripped_mm) if p.deformed else None
    mesh = sweep.sweep_mesh(elements, scanned_wire(wire), section_map=section_map)
    result = scanner.scan(
        mesh,
        seed=seed,
        sigma_mm=p.sigma_mm,
        holes=p.holes,
        random_pose=True,
        views=p.views,
        spikes=p.spikes,
        seam_mm=p.seam_mm,
        point_cloud=point_cloud,
    )
    return result, section_map


def scan_part(
    elements: list[dict[str, Any]],
    wire: dict[str, float],
    *,
    seed: int,
    name: str = DEFAULT_PROFILE,
    sigma_mm: float | None = None,
    holes: int | None = None,
) -> bytes:
    """:func:`scan_result`'s mesh as binary STL bytes (what the virtual cell writes)."""
    from geometry import scanner

    result, _ = scan_result(elements, wire, seed=seed, name=name, sigma_mm=sigma_mm, holes=holes)
    return scanner.to_bytes(result, "stl")

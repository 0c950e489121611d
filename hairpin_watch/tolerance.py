"""Tolerances and verdicts: is a part in tolerance, and which element fails.

A design's bends carry a +- tolerance of their angle and its straights one of their length
(``tolerance_deg`` / ``tolerance_mm`` in the design file, else :data:`DEFAULT_ANGLE_TOL_DEG` and
:data:`DEFAULT_LENGTH_TOL_MM`); cell.toml ``[tolerance]`` overrides them for every element. A part
is in tolerance when every bend angle and every straight length is within its tolerance of the
design; a length the scan did not measure (None: the coverage contract) is not judged. Bends are
judged as measured, each physical bend on its own (not the mirror average a symmetric part's
control uses), in the design's order the match found.

Pure functions: element lists in, a :class:`Verdict` out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hairpin_watch.design import Design

DEFAULT_ANGLE_TOL_DEG = 0.1
DEFAULT_LENGTH_TOL_MM = 0.2


@dataclass(frozen=True)
class Tolerances:
    """Per bend (n,) the angle tolerance, deg; per straight (s,) the length tolerance, mm, and
    where the straights are in the element list."""

    angle_deg: np.ndarray
    length_mm: np.ndarray
    straights: tuple[int, ...]


@dataclass
class Verdict:
    """A part's verdict: in tolerance or not, the failing elements (one line each), the errors
    per bend (deg) and per straight (mm)."""

    ok: bool
    failures: list[str] = field(default_factory=list)
    bend_error_deg: list[float] = field(default_factory=list)
    length_error_mm: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "in_tolerance": self.ok,
            "failures": list(self.failures),
            "bend_error_deg": [round(v, 4) for v in self.bend_error_deg],
            # null: a length the scan did not measure (not judged)
            "length_error_mm": [
                None if math.isnan(v) else round(v, 4) for v in self.length_error_mm
            ],
        }

    @property
    def text(self) -> str:
        return "in tolerance" if self.ok else "OUT of tolerance: " + "; ".join(self.failures)


def tolerances(design: Design, angle_deg: float = 0.0, length_mm: float = 0.0) -> Tolerances:
    """A design's tolerances; ``angle_deg`` / ``length_mm`` > 0 override every element's."""
    elements: Sequence[Mapping[str, Any]] = design.elements
    straights = tuple(i for i, e in enumerate(elements) if e["kind"] == "S")
    bend_tol = [
        angle_deg or (b.tolerance_deg if b.tolerance_deg is not None else DEFAULT_ANGLE_TOL_DEG)
        for b in design.bends
    ]
    length_tol = [
        length_mm or float(elements[i].get("tolerance_mm", DEFAULT_LENGTH_TOL_MM))
        for i in straights
    ]
    return Tolerances(np.array(bend_tol, float), np.array(length_tol, float), straights)


def verdict(
    bend_error_deg: np.ndarray,
    length_error_mm: np.ndarray,
    tol: Tolerances,
) -> Verdict:
    """The verdict from the errors (measured - design) per bend (n,) deg and per straight (s,)
    mm (an empty array: straights not judged)."""
    bend_err = np.asarray(bend_error_deg, float)
    length_err = np.asarray(length_error_mm, float)
    failures = [
        f"BOP {k + 1} {bend_err[k]:+.3f} deg (tolerance +-{tol.angle_deg[k]:g})"
        for k in np.flatnonzero(~(np.abs(bend_err) <= tol.angle_deg))
    ]
    if length_err.size:  # (nan: a length the scan did not measure, not judged)
        failures += [
            f"straight {tol.straights[j]} {length_err[j]:+.3f} mm (tolerance +-{tol.length_mm[j]:g})"
            for j in np.flatnonzero(np.abs(length_err) > tol.length_mm)
        ]
    return Verdict(not failures, failures, bend_err.tolist(), length_err.tolist())


def part_verdict(measured: Sequence[Mapping[str, Any]], design: Design, tol: Tolerances) -> Verdict:
    """The verdict of a measured part whose elements (in the design's order, as matched) are
    ``measured``: every bend's angle and every straight's length against the design."""
    reference: Sequence[Mapping[str, Any]] = design.elements
    bends = [i for i, e in enumerate(reference) if e["kind"] == "B"]
    bend_err = [float(measured[i]["angle_deg"]) - float(reference[i]["angle_deg"]) for i in bends]
    length_err = [  # a length the scan did not measure (None): nan, not judged
        _number(measured[i].get("length_mm")) - float(reference[i]["length_mm"])
        for i in tol.straights
    ]
    return verdict(np.array(bend_err), np.array(length_err), tol)


def _number(value: Any) -> float:
    """A measured value as a float; nan for None (not measured) or absent."""
    return float("nan") if value is None else float(value)

"""Matching a measured part to its design (a run's outlier parts: :mod:`hairpin_watch.runstats`).

A scanner does not know which end of the hairpin is the first leg, so the measured element list
may run in either direction. Both directions are tried; the one whose bend angles, straight lengths
and rotations are closest to the design is taken. Reversing a part reverses its element list; a
bend's ``rotation_deg`` (from the previous bend's plane to its own) then belongs to the bend that
comes before it in the original order (the value itself is invariant under reversal, see
:func:`geometry.elements.reverse_elements`).

A design that is its own reverse (the paper's S60 B60 S25 B60 S25 B60 S60) gives a scan no way to
tell its first bend from its last: which one the geometry model calls "first" depends on the pose
on the scanner. For such a design the measured angles of mirror bends (k and n-1-k) are averaged
(direction "symmetric"), so a part's deviations do not depend on how it lay on the scanner; a
difference between mirror bends cannot be attributed and is not corrected.

Straights and torsions are both "legs" here (a torsion with a small twist may be measured as a
straight); the pattern of legs and bends and the number of elements must match the design.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from geometry.elements import Element, bends, reverse_elements, wrap_deg


class MatchError(ValueError):
    """The measured part is not the design's part (element count, kinds or bend axes differ)."""


@dataclass
class Match:
    """Measured bends, in the design's order (n bends)."""

    direction: str  # "forward" or "reverse"
    elements: list[Element]  # measured elements, reordered to the design's direction
    measured_deg: np.ndarray  # (n,) measured bend angles, deg
    reference_deg: np.ndarray  # (n,) design bend angles, deg
    deviation_deg: np.ndarray  # (n,) measured - reference, deg
    radius_mm: np.ndarray  # (n,) measured inner bend radii, mm (nan: not measured)
    rotation_deg: np.ndarray  # (n,) measured bend plane rotations, deg
    as_scanned_deg: np.ndarray  # (n,) bend angles in the order the geometry model gave them

    def features(self) -> dict[str, Any]:
        """The journal's 'features' (JSON); ``section`` holds per bend (design order) its section
        as bent (the :func:`section_keys` the geometry model measured)."""
        return {
            "section": self.sections(),
            "direction": self.direction,
            "measured_deg": self.measured_deg.tolist(),
            "reference_deg": self.reference_deg.tolist(),
            "deviation_deg": self.deviation_deg.tolist(),
            # a radius the scan did not measure: null (JSON has no NaN)
            "radius_mm": [None if np.isnan(r) else r for r in self.radius_mm.tolist()],
            "rotation_deg": self.rotation_deg.tolist(),
            "as_scanned_deg": self.as_scanned_deg.tolist(),
            "elements": self.elements,
        }

    def sections(self) -> list[dict[str, float | None]]:
        """Per bend, in the design's order, the keys of :func:`section_keys` it has (None: not
        measured)."""
        keys = section_keys()
        return [
            {k: cast(dict[str, float | None], b)[k] for k in keys if k in b}
            for b in bends(self.elements)
        ]


def section_keys() -> tuple[str, ...]:
    """A bend's section as bent, as the geometry model reports it (a quantity it did not
    measure: None, JSON null). Imported when asked: geometry.bent_section brings the geometry
    model and scipy (0.7 s or more of start-up), which a process that reads no scan (``init``,
    ``status``, the CLI's checks) does without."""
    from geometry.bent_section import SECTION_KEYS

    return (*SECTION_KEYS, "section_coverage")


def _pattern(elements: Sequence[Element]) -> str:
    return "".join("B" if e.get("kind") == "B" else "L" for e in elements)


def is_symmetric(design: Sequence[Element], tol: float = 1e-6) -> bool:
    """The design reads the same from both ends (element by element)."""
    pairs: Iterable[tuple[Mapping[str, Any], Mapping[str, Any]]] = zip(
        design, reverse_elements(design)
    )
    for a, b in pairs:
        if a["kind"] != b["kind"] or a.get("axis", "h") != b.get("axis", "h"):
            return False
        for key in ("length_mm", "angle_deg", "radius_mm", "twist_deg"):
            if abs(float(a.get(key, 0.0)) - float(b.get(key, 0.0))) > tol:
                return False
        rotation_deg = float(a.get("rotation_deg", 0.0)) - float(b.get("rotation_deg", 0.0))
        if abs(wrap_deg(rotation_deg)) > tol:
            return False
    return True


def _score(measured: Sequence[Element], design: Sequence[Element]) -> tuple[float, list[str]]:
    """Distance between two element lists of the same pattern, and the axis mismatches."""
    score = 0.0
    mismatches = []
    nb = 0
    pairs: Iterable[tuple[Mapping[str, Any], Mapping[str, Any]]] = zip(measured, design)
    for m, d in pairs:
        if d["kind"] == "B":
            score += abs(m["angle_deg"] - d["angle_deg"])
            score += 0.1 * abs(wrap_deg(m.get("rotation_deg", 0.0) - d.get("rotation_deg", 0.0)))
            if m.get("axis", "h") != d.get("axis", "h"):
                mismatches.append(f"BOP {nb + 1} axis {m.get('axis')} (design {d.get('axis')})")
            nb += 1
        elif m.get("length_mm") is not None:  # (None: a length the scan did not measure)
            score += 0.2 * abs(m["length_mm"] - d.get("length_mm", 0.0))
    return score + 1000.0 * len(mismatches), mismatches


def score_match(measured: Sequence[Element], design: Sequence[Element]) -> float:
    """The distance of a measured part (in the design's direction) from a design of its pattern:
    deg of bend angle, plus 0.1 per deg of rotation and 0.2 per mm of straight; +1000 per axis
    that differs."""
    return _score(measured, design)[0]


def match_design(
    measured: Sequence[Element], design: Sequence[Element], *, symmetric: str = "average"
) -> Match:
    """Match measured elements to the design's in the better direction; MatchError otherwise.
    ``symmetric``: "average" mirror bends of a design that is its own reverse, or keep the
    order the geometry model gave ("as-scanned")."""
    want = _pattern(design)
    got = _pattern(measured)
    if len(measured) != len(design) or got not in (want, want[::-1]):
        raise MatchError(
            f"another part: measured {len(measured)} elements {got.count('B')} bends "
            f"({'-'.join(e.get('kind', '?') for e in measured)}), design has "
            f"{len(design)} elements {want.count('B')} bends "
            f"({'-'.join(e['kind'] for e in design)})"
        )
    candidates: list[tuple[str, list[Element]]] = []
    if got == want:
        candidates.append(("forward", [cast(Element, dict(e)) for e in measured]))
    if got[::-1] == want:
        candidates.append(("reverse", reverse_elements(measured)))
    scored = [(_score(els, design), direction, els) for direction, els in candidates]
    scored.sort(key=lambda s: s[0][0])
    (_, mismatches), direction, els = scored[0]
    if mismatches:
        raise MatchError("another part: " + ", ".join(mismatches))
    bends_m: list[Mapping[str, Any]] = list(bends(els))
    measured_deg = np.array([e["angle_deg"] for e in bends_m], dtype=float)
    reference_deg = np.array([e["angle_deg"] for e in bends(design)], dtype=float)
    if len(candidates) == 2 and symmetric == "average" and is_symmetric(design):
        # mirror bends cannot be told apart: average them (independent of the scan's pose)
        measured_deg = 0.5 * (measured_deg + measured_deg[::-1])
        direction = "symmetric"
    return Match(
        direction=direction,
        elements=els,
        measured_deg=measured_deg,
        reference_deg=reference_deg,
        deviation_deg=measured_deg - reference_deg,
        radius_mm=np.array(  # nan: not measured (None in the elements)
            [np.nan if e.get("radius_mm") is None else e["radius_mm"] for e in bends_m], float
        ),
        rotation_deg=np.array([e.get("rotation_deg", 0.0) for e in bends_m], dtype=float),
        as_scanned_deg=np.array([e["angle_deg"] for e in bends(measured)], dtype=float),
    )

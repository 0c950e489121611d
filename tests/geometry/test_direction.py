"""The canonical direction of a scanned part's elements (geometry.direction): the elements
extracted once along the direction guessed beforehand are the ones the rule gives when they are
extracted along the centerline's order and then along its reverse, bit for bit.

Scans: the independent scan generators (geometry.artifacts, the realistic profile's combined
artifacts); the centerline comes out from whichever end it does.
"""

from __future__ import annotations

import numpy as np
import pytest

from geometry import accuracy, artifacts, io
from geometry.analyze import _elements_of, _nominal
from geometry.centerline import WireCenterline, centerline_from_points
from geometry.direction import LEG_TIE_MM, orient, oriented_elements
from geometry.elements import Element

_CENTERLINES: dict[str, tuple[WireCenterline, np.ndarray]] = {}


def _centerline(case: str) -> tuple[WireCenterline, np.ndarray]:
    """The centerline and surface samples of a combined-artifacts cloud of the case."""
    if case not in _CENTERLINES:
        els, wire = accuracy.CASES[case]
        scan = artifacts.make_scan(
            els, wire, artifacts.ARTIFACTS["combined"], seed=3, point_cloud=True, n_points=150_000
        )
        pts = io.point_budget(io.check_points(scan.result.points, case))
        _CENTERLINES[case] = (centerline_from_points(pts, nominal=_nominal(wire)), pts)
    return _CENTERLINES[case]


def _rule(cl: WireCenterline, extract, reverse: bool):
    """The rule as it reads: the elements along cl's order, and along its reverse when
    :func:`orient` says so."""
    elems, sections = extract(cl)
    if orient(cl, elems) != reverse:
        cl = cl.reversed()
        elems, sections = extract(cl)
    return cl, elems, sections


# the paper's part: legs of one length (the end points decide); the 3-D part: 50 and 40 mm
@pytest.mark.parametrize("case", ["paper_3x60", "spatial_4bend"])
@pytest.mark.parametrize("reverse", [False, True])
def test_the_guessed_direction_gives_the_elements_of_the_rule(case, reverse):
    cl, pts = _centerline(case)
    calls = []

    def extract(c):
        calls.append(c)
        return _elements_of(c, pts)

    got_cl, got, got_sections = oriented_elements(cl, extract, reverse)
    assert len(calls) == 1  # the guess was right: one extraction, whichever end came first
    want_cl, want, want_sections = _rule(cl, extract, reverse)
    assert got == want and got_sections == want_sections
    assert np.array_equal(got_cl.points_mm, want_cl.points_mm)


def _legs(first_mm: float, last_mm: float) -> list[Element]:
    return [
        {"kind": "S", "length_mm": first_mm},
        {"kind": "B", "angle_deg": 90.0, "radius_mm": 4.0, "axis": "h", "rotation_deg": 0.0},
        {"kind": "S", "length_mm": last_mm},
    ]


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("gap_mm", [0.0, 0.45, 0.5, 0.55, 3.0])
def test_a_reading_near_the_tie_extracts_both_directions_and_follows_the_rule(reverse, gap_mm):
    """A reading from the other end whose legs lie near the 0.5 mm tie says nothing of what the
    centerline's own order reads (here that one reads a leg 0.08 mm longer): both directions
    are extracted and the rule picks; away from the tie the other end's reading is kept. Either
    way the rule's elements."""
    cl, _ = _centerline("spatial_4bend")
    start = cl.points_mm[0].copy()
    calls = []

    def extract(c):
        calls.append(c)
        along = np.array_equal(c.points_mm[0], start)
        elems = _legs(50.0, 50.0 + gap_mm + (0.08 if along else 0.0))
        return (elems if along else elems[::-1]), [9, 9]

    got_cl, got, _ = oriented_elements(cl, extract, reverse)
    against = not np.array_equal(calls[0].points_mm[0], start)
    n_calls = len(calls)
    want_cl, want, _ = _rule(cl, extract, reverse)
    assert got == want and np.array_equal(got_cl.points_mm, want_cl.points_mm)
    if against and abs(gap_mm - LEG_TIE_MM) < 0.1:  # the other end's reading says nothing
        assert n_calls == 2
    elif against and got_cl is calls[0]:  # ... it confirmed the guess
        assert n_calls == 1

"""How a one-sided station borrows its size from stations nearby (geometry.faces)."""

from __future__ import annotations

import numpy as np

from geometry.faces import MIN_POOLED, WINDOW_MM, _running_nanmedian


def test_one_station_seeing_both_faces_sets_no_size_for_its_neighbours():
    """A station that takes a hole's rim for the far face reads a size 0.2 mm short; alone in
    its window it must not move the one-sided stations around it in the last pass (it moved a
    3-D part's centerline by 0.29 mm over 5 mm)."""
    spacing = 0.25
    grown = np.full(60, np.nan)
    grown[30] = -0.213
    assert np.isnan(_running_nanmedian(grown, spacing, MIN_POOLED)).all()
    assert np.isfinite(_running_nanmedian(grown, spacing)[30])  # earlier passes take it
    # stations that see both faces in numbers do set it (a stripped end's step)
    grown[28 : 28 + MIN_POOLED] = -0.1
    out = _running_nanmedian(grown, spacing, MIN_POOLED)
    near = np.abs(np.arange(60) - 29) * spacing <= 0.5 * WINDOW_MM - spacing
    assert np.allclose(out[near & np.isfinite(out)], -0.1)
    assert np.isfinite(out[29])

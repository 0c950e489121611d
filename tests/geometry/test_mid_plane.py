"""The mid-width plane of a bend seen from one side (geometry.mid_plane): the mirror image of
the seen upper edge arcs about it lies on the seen start of the lower ones.

Truth: a stretched keystone made here, apart from the fit's arc template: the nominal rounded
rectangle (geometry.wire.rounded_rectangle, exact arcs) with every fibre layer across the
bending plane scaled by its own factor, as a bent wire's are (the arcs stretch, no circles).
"""

from __future__ import annotations

import numpy as np
import pytest

from geometry.mid_plane import mid_plane
from geometry.wire import rounded_rectangle

WIRE = {"width_mm": 4.7, "height_mm": 2.56, "edge_radius_mm": 0.78}


def _bent_section_points(offset_mm: float, lowest_mm: float, stations: int, seed: int):
    """Points of a keystone (across: the wire's width, toward the curvature center: its
    height; 4 % wider at the inner side), its mid-width plane at offset_mm across, seen from
    above down to lowest_mm below that plane, noise 0.005 mm -> (station, toward, across)."""
    rng = np.random.default_rng(seed)
    ring = rounded_rectangle(WIRE, segments_per_corner=64, equal_area=False)
    # densify the polygon (its flats are single edges) and bend it
    t = np.linspace(0.0, 1.0, 20, endpoint=False)
    nxt = np.roll(ring, -1, axis=0)
    dense = (ring[:, None] + t[None, :, None] * (nxt - ring)[:, None]).reshape(-1, 2)
    across, toward = dense[:, 0], dense[:, 1]
    across = across * 0.985 * (1.0 + 0.016 * toward)  # narrower on average, wider inside
    seen = across > -lowest_mm
    st, tw, ac = [], [], []
    for k in range(stations):
        pick = rng.random(int(seen.sum())) < 0.4
        n = int(pick.sum())
        st.append(np.full(n, k))
        tw.append(toward[seen][pick] + rng.normal(0.0, 0.005, n))
        ac.append(across[seen][pick] + offset_mm + rng.normal(0.0, 0.005, n))
    return np.concatenate(st), np.concatenate(tw), np.concatenate(ac)


@pytest.mark.parametrize("offset_mm", [-0.03, 0.0, 0.04])
def test_the_plane_is_found_from_the_lower_arcs_start(offset_mm):
    # the lower arcs begin (2.35 - 0.78) * 0.985 = 1.55 mm below the plane: seen to 1.7 mm
    station, toward, across = _bent_section_points(offset_mm, 1.7, 12, seed=1)
    plane = mid_plane(station, toward, across, 4.7, 2.56, 0.78)
    assert plane is not None and plane.n_points >= 10
    assert plane.d_mm == pytest.approx(offset_mm, abs=0.006)


def test_no_plane_where_the_lower_arcs_are_unseen():
    station, toward, across = _bent_section_points(0.02, 1.2, 12, seed=2)
    assert mid_plane(station, toward, across, 4.7, 2.56, 0.78) is None

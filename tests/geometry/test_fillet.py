"""The fillet fit of a bend (geometry.features.fillet_fit) on centerlines made here, by hand:
line - arc - line in the plane, with the step a bend seen from one face leaves in its arc.

A bend's section thins in its plane; a centerline placed from one face of that pair then sits
off by half the thinning across the arc, fading over about a millimetre into the straights (the
issue's blend), while the straights lie right. The truth is the fillet the points were made on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from geometry.features import fillet_fit


def _stepped_fillet(
    angle_deg: float, rho_mm: float, step_mm: float, blend_mm: float = 1.0, spacing_mm: float = 0.27
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (m, 2) mm of a fillet tangent to the x axis at x = 0, turning left by angle_deg
    with centerline radius rho_mm, 1.5 mm of straight either side; the arc moved outward by
    step_mm, fading linearly over blend_mm into the straights. Returns (points, p2, u2): a
    point and the direction of the second line, as fillet_fit takes them."""
    theta = math.radians(angle_deg)
    arc_len = rho_mm * theta
    s = np.arange(-1.5, arc_len + 1.5 + 1e-9, spacing_mm)
    center = np.array([0.0, rho_mm])
    u2 = np.array([math.cos(theta), math.sin(theta)])
    n2 = np.array([-u2[1], u2[0]])
    t2 = center - rho_mm * n2
    pts = np.empty((len(s), 2))
    outward = np.empty((len(s), 2))
    for k, sk in enumerate(s):
        if sk < 0.0:
            pts[k], outward[k] = [sk, 0.0], [0.0, -1.0]
        elif sk > arc_len:
            pts[k], outward[k] = t2 + (sk - arc_len) * u2, -n2
        else:
            phi = sk / rho_mm
            radial = np.array([math.sin(phi), -math.cos(phi)])
            pts[k], outward[k] = center + rho_mm * radial, radial
    past = np.maximum(np.maximum(-s, s - arc_len), 0.0)
    carry = np.clip(1.0 - past / blend_mm, 0.0, 1.0)
    return pts + (step_mm * carry)[:, None] * outward, t2, u2


@pytest.mark.parametrize("angle_deg, rho_mm", [(30.0, 5.35), (75.0, 4.35)])
def test_a_stepped_arc_keeps_its_radius_when_the_shift_is_free(angle_deg, rho_mm):
    """A 0.02 mm step (the thinning of a w bend at R 3 mm, seen from one flank) reads the
    30 deg bend's radius 0.5 mm off when the arc is held to the lines; with the arc free to sit
    off its circle, within 0.02 mm (both signs of the step)."""
    for step in (0.02, -0.02):
        pts, p2, u2 = _stepped_fillet(angle_deg, rho_mm, step)
        held = fillet_fit(pts, p2, u2)[1]
        free = fillet_fit(pts, p2, u2, shifted=True)[1]
        assert abs(free - rho_mm) < 0.02, (step, free)
        if angle_deg < 45.0:
            assert abs(held - rho_mm) > 0.3, (step, held)  # the step would matter


def test_an_unshifted_fillet_reads_the_same_either_way():
    pts, p2, u2 = _stepped_fillet(60.0, 5.28, 0.0)
    rng = np.random.default_rng(3)
    pts = pts + rng.normal(0.0, 0.003, pts.shape)
    held = fillet_fit(pts, p2, u2)[1]
    free = fillet_fit(pts, p2, u2, shifted=True)[1]
    assert abs(held - 5.28) < 0.03 and abs(free - 5.28) < 0.05


@pytest.mark.parametrize("shifted", [False, True])
def test_the_grid_of_tangent_points_costs_in_one_batch_what_each_costs_alone(shifted):
    """The fillet's grid search costs its tangent points in one batch (_minimize_s1): each
    cost is the float the point costs alone, so the search picks the same tangent point."""
    from geometry.features import _fillet_cost

    pts, p2, u2 = _stepped_fillet(40.0, 4.8, 0.015)
    pts = pts + np.random.default_rng(5).normal(0.0, 0.004, pts.shape)
    n2 = np.array([-u2[1], u2[0]])

    def rho_of(s1):
        return (n2[0] * s1 - float(n2 @ p2)) / (1.0 - n2[1])

    cost = _fillet_cost(pts, p2, u2, rho_of, shifted)
    # from no positive radius (cost 1e9), through the minimum, to far past the arc
    grid = np.linspace(-25.0, 30.0, 233)
    batch = cost(grid)
    alone = [cost(float(s1)) for s1 in grid]
    assert batch.tolist() == alone
    assert np.sum(batch == 1e9) > 10 and np.sum(batch < 1e9) > 100

"""Cutting surface samples into sections: each point goes to its nearest centerline sample.

Truth: scipy's KD-tree asked for every point in the points' own order.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from geometry.cuts import nearest_sample


def test_nearest_sample_is_each_points_own_whatever_the_order_it_is_asked_in():
    """The query runs in the points' order along the cloud's longest extent; every answer comes
    back to its own point: the same distances and samples as asked one by one, inf and n beyond
    the bound."""
    rng = np.random.default_rng(3)
    arc = np.linspace(0.0, 3.0, 400)
    samples = np.stack([30.0 * np.cos(arc), 10.0 * np.sin(arc), 2.0 * arc], 1)
    points = samples[rng.integers(0, len(samples), 5000)] + rng.normal(0.0, 1.5, (5000, 3))
    dist, near = nearest_sample(samples, points, 2.5)
    ref_dist, ref_near = cKDTree(samples).query(points, k=1, distance_upper_bound=2.5)
    assert np.array_equal(dist, ref_dist) and np.array_equal(near, ref_near)
    beyond = ~np.isfinite(dist)
    assert beyond.any() and np.all(near[beyond] == len(samples))

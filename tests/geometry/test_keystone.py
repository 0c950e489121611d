"""The keystone section model alone: its distance is exact, its Jacobian right, and a fit of
sections made by another shape (the deformed polygon of geometry.deformed_wire, whose edges are
stretched arcs, not circles) finds their mid-width, mid-height centers, with a side missing too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from geometry.contour import inner_vertices, keystone_distance
from geometry.contour_coverage import coverage
from geometry.keystone import Keystones, fit_keystones, frame_points, taper_sd
from geometry.section import rr_distance
from geometry.wire import rounded_rectangle

HW, HH, R = 2.35, 1.28, 0.8


def _dense_contour(shape: np.ndarray, r: float) -> np.ndarray:
    """The rounded quadrilateral's boundary sampled densely (points (k, 2) mm), built from its
    inner polygon (offset edges and arcs), to measure distances by brute force."""
    v = inner_vertices(shape[None], r)[0]
    pts = []
    for k in range(4):
        a, b = v[k - 1], v[k]
        t = (b - a) / np.linalg.norm(b - a)
        n = np.array([t[1], -t[0]])
        pts.append(a + np.linspace(0, 1, 600)[:, None] * (b - a) + r * n)
        tn = v[(k + 1) % 4] - v[k]
        tn /= np.linalg.norm(tn)
        a0, a1 = math.atan2(n[1], n[0]), math.atan2(-tn[0], tn[1])
        a1 += 2 * math.pi if a1 < a0 else 0.0
        ang = np.linspace(a0, a1, 600)
        pts.append(v[k] + r * np.stack([np.cos(ang), np.sin(ang)], 1))
    return np.concatenate(pts)


def test_distance_is_the_rounded_rectangles_without_taper_and_exact_with_it():
    rng = np.random.default_rng(0)
    q = rng.uniform(-3.5, 3.5, (20_000, 2))
    sec = np.zeros(len(q), int)
    d = keystone_distance(q, np.array([[HW, HH, 0.0, 0.0]]), sec, R)
    sd, g = rr_distance(q, HW, HH, R)
    assert np.allclose(d.sd, sd, atol=1e-12) and np.allclose(d.grad, g, atol=1e-12)
    shape = np.array([HW, HH, 0.08, 0.2])
    d = keystone_distance(q, shape[None], sec, R)
    brute = cKDTree(_dense_contour(shape, R)).query(q)[0]
    assert np.abs(np.abs(d.sd) - brute).max() < 0.004  # the brute force's own spacing


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    q = rng.uniform(-3.0, 3.0, (5000, 2))
    sec = np.zeros(len(q), int)
    shape = np.array([[HW, HH, -0.05, 0.15]])
    d = keystone_distance(q, shape, sec, R)
    near = np.abs(d.sd) < 0.5
    for p in range(5):
        lo, hi, r_lo, r_hi = shape.copy(), shape.copy(), R, R
        if p < 4:
            lo[0, p] -= 1e-6
            hi[0, p] += 1e-6
        else:
            r_lo, r_hi = R - 1e-6, R + 1e-6
        num = (
            keystone_distance(q, hi, sec, r_hi).sd - keystone_distance(q, lo, sec, r_lo).sd
        ) / 2e-6
        assert np.abs(num - d.jac[:, p])[near].max() < 1e-6, p


def _keystone_sections(n_sec, rng, g=0.5 / 5.28, drop=None):
    """Sections of the wire as the generator bends it: the nominal polygon with every fibre
    layer's width scaled by (1 - g y) (not the fit's shape: its edges become stretched arcs),
    noise 0.01 mm, known poses; drop(i, polygon) removes what a view does not see."""
    poly = rounded_rectangle(
        {"width_mm": 2 * HW, "height_mm": 2 * HH, "edge_radius_mm": R}, 16, 0.03, False
    )
    centers = rng.uniform(-0.3, 0.3, (n_sec, 2))
    thetas = rng.uniform(-0.2, 0.2, n_sec)
    uv, sec = [], []
    for i in range(n_sec):
        p = poly.copy()
        p[:, 0] *= 1.0 - g * p[:, 1]
        if drop is not None:
            p = drop(i, p)
        p = p + rng.normal(0, 0.01, p.shape)
        c, s = math.cos(thetas[i]), math.sin(thetas[i])
        uv.append(p @ np.array([[c, s], [-s, c]]) + centers[i])
        sec.append(np.full(len(p), i))
    return np.concatenate(uv), np.concatenate(sec), centers, thetas


def _fit(uv, sec, n_sec, curvature_h):
    ref = np.array([HW, HH, 0.0, 0.0])
    start = Keystones(np.zeros((n_sec, 2)), np.zeros(n_sec), np.tile(ref, (n_sec, 1)), None, None)
    a_w = np.tile([0.0, 1.0, 0.0], (n_sec, 1))  # any frame: only the curvature's direction counts
    a_h = np.tile([0.0, 0.0, 1.0], (n_sec, 1))
    sd = taper_sd(curvature_h * a_h, a_w, a_h, (HW, HH), 0.25)
    return fit_keystones(uv, sec, n_sec, R, start, ref, sd, (0.5, 0.3, 0.15, 0.08, 0.06, 0.06))


@pytest.mark.parametrize("one_flank", [False, True])
def test_fit_finds_the_center_of_a_bent_section(one_flank):
    """With a flank missing the prior (the nominal width) places the mid-width."""
    rng = np.random.default_rng(2)
    drop = (lambda i, p: p[p[:, 0] < 1.0]) if one_flank else None
    uv, sec, centers, thetas = _keystone_sections(60, rng, drop=drop)
    fit = _fit(uv, sec, 60, 1 / 5.28)
    err = np.linalg.norm(fit.stations.center - centers, axis=1)
    assert err.max() < (0.02 if one_flank else 0.01)
    assert np.degrees(np.abs(fit.stations.theta - thetas)).max() < 0.6
    # the flanks lean as the keystone says (half width changes by g * hw per mm of y)
    assert np.median(fit.stations.shape[:, 3]) == pytest.approx(HW * 0.5 / 5.28, rel=0.3)


def test_coverage_counts_the_share_of_the_contour_seen():
    rng = np.random.default_rng(3)
    uv, sec, _, _ = _keystone_sections(20, rng, g=0.0, drop=lambda i, p: p[p[:, 1] > 0.0])
    fit = _fit(uv, sec, 20, 0.0)
    st = fit.stations
    cov = coverage(fit.dist, sec, st.shape, R, np.abs(fit.dist.sd) < 0.15)
    assert np.allclose(cov.fraction, 0.5, atol=0.07)  # the upper half
    assert cov.sides[:, 1].all() and not cov.sides[:, 3].any()  # top flat seen, bottom not
    q = frame_points(uv, st.center, st.theta, sec)[0]
    assert q[:, 1].min() > -0.2  # (the fit kept the seen half where it is)

"""The section model alone: rounded-rectangle distance, pose fit with a missing side, ideal fit."""

from __future__ import annotations

import math

import numpy as np

from geometry.section import box_poses, fit_ideal_section, fit_poses, rr_distance
from geometry.wire import rounded_rectangle

HW, HH, R = 2.35, 1.28, 0.8


def _contour(n_sec: int, rng, sigma=0.01, drop_side=True):
    """Noisy contours of sections with known poses; one long side missing in every other one."""
    poly = rounded_rectangle(
        {"width_mm": 2 * HW, "height_mm": 2 * HH, "edge_radius_mm": R},
        segments_per_corner=16,
        spacing_mm=0.05,
    )
    centers = rng.uniform(-0.3, 0.3, size=(n_sec, 2))
    thetas = rng.uniform(-math.pi, math.pi, size=n_sec)
    uv, sec = [], []
    for i in range(n_sec):
        p = poly
        if drop_side and i % 2:
            p = p[p[:, 1] < HH - 0.05]  # the whole upper flat and its corners' tops gone
        c, s = math.cos(thetas[i]), math.sin(thetas[i])
        q = p @ np.array([[c, s], [-s, c]]) + centers[i]
        q = q + rng.normal(0, sigma, q.shape)
        uv.append(q)
        sec.append(np.full(len(q), i))
    return np.concatenate(uv), np.concatenate(sec), centers, thetas


def test_distance_is_signed_euclidean():
    q = np.array(
        [
            [HW + 0.1, 0.0],
            [0.0, -HH - 0.2],
            [0.0, 0.0],
            [
                HW - R + R * math.cos(0.3) + 0.05 * math.cos(0.3),
                HH - R + R * math.sin(0.3) + 0.05 * math.sin(0.3),
            ],
        ]
    )
    sd, g = rr_distance(q, HW, HH, R)
    assert np.allclose(sd, [0.1, 0.2, -HH, 0.05], atol=1e-12)
    assert np.allclose(np.linalg.norm(g, axis=1), 1.0)


def test_pose_fit_recovers_center_and_angle_with_a_side_missing():
    rng = np.random.default_rng(3)
    uv, sec, centers, thetas = _contour(40, rng)
    c0, th0, _, _ = box_poses(uv, sec, 40)
    # start near the truth (the pipeline starts from the previous pass); theta mod pi
    start_th = thetas + rng.normal(0, 0.05, 40)
    c, th, rms, nin = fit_poses(
        uv, sec, 40, HW, HH, R, centers + rng.normal(0, 0.1, (40, 2)), start_th
    )
    assert np.max(np.linalg.norm(c - centers, axis=1)) < 0.005
    dth = (th - thetas + math.pi / 2) % math.pi - math.pi / 2
    assert np.max(np.abs(np.degrees(dth))) < 0.3
    assert np.all(rms < 0.015) and np.all(nin > 50)


def test_box_and_ideal_section():
    rng = np.random.default_rng(4)
    uv, sec, centers, thetas = _contour(30, rng, drop_side=False)
    c, th, ext, cnt = box_poses(uv, sec, 30)
    assert np.allclose(np.median(ext, axis=0), [2 * HW, 2 * HH], atol=0.06)
    cs, sn = np.cos(thetas)[sec], np.sin(thetas)[sec]
    d = uv - centers[sec]
    q = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1]], 1)
    hw, hh, r, rms = fit_ideal_section(q, 2.5, 1.4, 0.5)
    assert abs(hw - HW) < 0.003 and abs(hh - HH) < 0.003 and abs(r - R) < 0.02
    assert 0.008 < rms < 0.012


def test_box_of_a_section_seen_from_one_side_lies_along_its_faces():
    """One flat and one flank seen (an L, as the realistic scanner sees a straight from above
    and aside): its minimum-area box along the hypotenuse is as small as the aligned one, and
    the old minimum-area search took it on a 5.00 x 2.00 wire (the first section pass then lost
    a whole 25 mm straight of the paper's part). The box is the one the faces lie on."""
    rng = np.random.default_rng(7)
    hw, hh, r = 2.6, 1.1, 0.7
    poly = rounded_rectangle(
        {"width_mm": 2 * hw, "height_mm": 2 * hh, "edge_radius_mm": r},
        segments_per_corner=16,
        spacing_mm=0.05,
    )
    seen = poly[(poly[:, 1] < -hh + 0.3) | (poly[:, 0] > hw - 0.3)]  # lower flat, right flank
    n_sec = 40
    centers = rng.uniform(-0.3, 0.3, size=(n_sec, 2))
    thetas = rng.uniform(-math.pi, math.pi, size=n_sec)
    uv, sec = [], []
    for i in range(n_sec):
        c, s = math.cos(thetas[i]), math.sin(thetas[i])
        q = seen @ np.array([[c, s], [-s, c]]) + centers[i]
        uv.append(q + rng.normal(0, 0.01, q.shape))
        sec.append(np.full(len(q), i))
    _, th, _, _ = box_poses(np.concatenate(uv), np.concatenate(sec), n_sec)
    dth = (th - thetas + math.pi / 2) % math.pi - math.pi / 2
    assert np.max(np.abs(np.degrees(dth))) < 1.0

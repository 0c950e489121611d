"""Small frame math shared by the synthetic scans and (optionally) the analysis.

Conventions: vectors are (..., 3) float arrays; angles in radians unless the name says ``_deg``;
rotations are right-handed about the given axis.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def unit(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors scaled to length 1 (zero vectors stay zero)."""
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def perpendicular_pair(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) across the unit vector d (3,), (e1, e2 = d x e1): any pair, e1 made
    from whichever of the x and y axes lies farther from d."""
    e1 = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def rotation_matrices(axis: npt.ArrayLike, angles_rad: npt.ArrayLike) -> np.ndarray:
    """Rodrigues rotations about one unit axis (3,) by angles (k,) -> (k, 3, 3); R @ v rotates v."""
    axis = unit(np.asarray(axis, dtype=float))
    angles = np.atleast_1d(np.asarray(angles_rad, dtype=float))
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s = np.sin(angles)[:, None, None]
    c = (1.0 - np.cos(angles))[:, None, None]
    return np.eye(3)[None] + s * k[None] + c * (k @ k)[None]


def rotate_about(v: np.ndarray, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotate vectors (..., 3) about the unit axis (3,) by one angle (rad), right-handed."""
    return np.asarray(v, dtype=float) @ rotation_matrices(axis, [angle_rad])[0].T


def signed_angle_deg(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angle (deg) from a to b about axis (right-hand rule), all (..., 3); in (-180, 180].

    a and b are projected onto the plane normal to axis first.
    """
    axis = unit(axis)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a = a - np.sum(a * axis, axis=-1, keepdims=True) * axis
    b = b - np.sum(b * axis, axis=-1, keepdims=True) * axis
    y = np.sum(np.cross(a, b) * axis, axis=-1)
    x = np.sum(a * b, axis=-1)
    ang = np.degrees(np.arctan2(y, x))
    return np.where(ang <= -180.0 + 1e-12, 180.0, ang)

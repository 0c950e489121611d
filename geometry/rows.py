"""Row-wise operations on (n, k) float arrays (k small: points, vectors), bit for bit numpy's.

NumPy's generic paths are slow for the shapes the geometry model lives on: a gather of rows
``a[index]`` of an (n, 3) array costs several times ``np.take(a, index, axis=0)``, a boolean
row selection several times ``np.compress``, and a reduction over a short last axis
(``np.sum(a * b, axis=1)``, ``np.linalg.norm(a, axis=1)``) or over the rows of a few columns
(``a.min(axis=0)``) several times the same spelled column by column. These give the same
values (sums add the columns in numpy's order, left to right) at a fraction of the cost; the
hot loops of the section fit use them."""

from __future__ import annotations

import numpy as np


def take(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Rows index (m,) int of a (n, ...) -> (m, ...), as ``a[index]``."""
    return np.take(a, index, axis=0)


def select(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Rows of a (n, ...) where mask (n,) bool -> (k, ...), as ``a[mask]``."""
    return np.compress(mask, a, axis=0)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product (n,) of a, b (n, k), as ``np.sum(a * b, axis=1)``."""
    out = a[:, 0] * b[:, 0]
    for j in range(1, a.shape[1]):
        out += a[:, j] * b[:, j]
    return out


def norm(a: np.ndarray) -> np.ndarray:
    """Row lengths (n,) of a (n, k), as ``np.linalg.norm(a, axis=1)``."""
    return np.sqrt(dot(a, a))


def column_min(a: np.ndarray) -> np.ndarray:
    """Each column's least value (k,) of a (n, k), as ``a.min(axis=0)``."""
    return np.array([a[:, j].min() for j in range(a.shape[1])], dtype=a.dtype)


def column_max(a: np.ndarray) -> np.ndarray:
    """Each column's greatest value (k,) of a (n, k), as ``a.max(axis=0)``."""
    return np.array([a[:, j].max() for j in range(a.shape[1])], dtype=a.dtype)


def finite(a: np.ndarray) -> np.ndarray:
    """Rows (n,) bool of a (n, k) whose values are all finite, as ``np.isfinite(a).all(axis=1)``."""
    out = np.isfinite(a[:, 0])
    for j in range(1, a.shape[1]):
        out &= np.isfinite(a[:, j])
    return out

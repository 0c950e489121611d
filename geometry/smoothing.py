"""Savitzky-Golay smoothing and derivatives along a sampled curve.

The filter of ``scipy.signal.savgol_filter(..., mode="interp")``, to the last bit: a polynomial
fitted by least squares to each window of samples, evaluated (or differentiated) at the window's
middle; the first and last half windows take the polynomial of the first and last whole window.
Written here because importing ``scipy.signal`` costs 0.75 to 1.1 s per process on this machine,
more than a scan's analysis: every ``analyze`` and every daemon start paid it. Bit for bit because
the geometry model's discrete choices (inliers, thresholds) turn a difference of 1e-13 into
readings 0.003 deg and 0.015 mm apart on some scans: the same filter must give the same part."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lstsq
from scipy.ndimage import convolve1d


def savgol(
    values: np.ndarray, window: int, order: int, *, deriv: int = 0, delta: float = 1.0
) -> np.ndarray:
    """Savitzky-Golay filter along axis 0.

    values: (n,) or (n, k) float, samples at a spacing ``delta`` (e.g. (n, 3) mm at delta mm);
    window: odd, order < window <= n; deriv: the derivative's order (0: the smoothed values),
    per unit of delta. Returns values' shape, float, values' units per delta**deriv."""
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[0]
    if window % 2 != 1 or not order < window <= n or x.ndim > 2:
        raise ValueError(f"savgol: window {window} must be odd, above order {order}, at most {n}")
    half = window // 2
    out = convolve1d(x, _kernel(window, order, deriv, delta), axis=0, mode="constant")
    out[:half] = _edge(x[:window], np.arange(half), order, deriv, delta)
    out[n - half :] = _edge(x[n - window :], np.arange(window - half, window), order, deriv, delta)
    return out


def _kernel(window: int, order: int, deriv: int, delta: float) -> np.ndarray:
    """(window,) convolution weights: the ``deriv``-th derivative at the window's middle of the
    least-squares polynomial of ``order`` through the window's samples."""
    half = window // 2
    t = np.arange(-half, window - half, dtype=np.float64)[::-1]  # reversed: a convolution
    powers = np.arange(order + 1, dtype=np.float64).reshape(-1, 1)
    at_middle = np.zeros(order + 1)
    at_middle[deriv] = math.factorial(deriv) / delta**deriv
    weights, *_ = lstsq(
        t**powers, at_middle, cond=np.finfo(np.float64).eps * max(window, order + 1)
    )
    return weights


def _edge(x: np.ndarray, at: np.ndarray, order: int, deriv: int, delta: float) -> np.ndarray:
    """The ``deriv``-th derivative, at sample positions ``at`` (m,), of the least-squares
    polynomial of ``order`` through x (window, ...) at positions 0 .. window-1."""
    window = x.shape[0]
    columns = x.reshape(window, -1)
    t = np.arange(window, dtype=np.float64)
    vander = t[:, None] ** np.arange(order, -1, -1, dtype=np.float64)[None, :]  # highest first
    scale = np.sqrt(np.sum(vander * vander, axis=0))  # columns of one size: a better condition
    coef, *_ = lstsq(vander / scale, columns, cond=window * np.finfo(np.float64).eps)
    coef = (coef.T / scale).T
    if deriv > order:
        coef = np.zeros_like(coef[:1])
    for k in range(min(deriv, order)):  # differentiate, highest power first: p * its degree
        degrees = np.arange(order - k, 0, -1, dtype=np.float64).reshape(-1, 1)
        coef = coef[:-1] * degrees
    value = np.zeros((len(at), columns.shape[1]))
    for c in coef:  # Horner
        value = value * at.astype(np.float64)[:, None] + c
    return (value / delta**deriv).reshape((len(at),) + x.shape[1:])

"""A Kalman filter of a bend's offset that tells die wear from warm-up: the ``kalman`` law.

Per bend the plant's offset beyond the process model (deg; :mod:`hairpin_watch.control`) is
modelled run by run as a level ``a`` that moves each run by a steady drift ``D`` (die wear: deg
per run, the same every run) and a decaying drift ``W`` (warm-up, and whatever else fades: deg
per run, shrinking by ``phi = exp(-1 / warmup_runs)`` each run)::

    a(i+1) = a(i) + D(i) + W(i) + w_a        D(i+1) = D(i) + w_D        W(i+1) = phi W(i)
    z(i)   = a(i) + v,  v ~ N(0, se(i)^2)   (se: the run mean's standard error)

with random walks ``w_a ~ N(0, level_noise_deg^2)`` and ``w_D ~ N(0, drift_noise_deg^2)``. The
filter predicts ``a + D + W`` for the next run and corrects with the gain its uncertainties give:
a run whose mean is uncertain (a large se) moves the estimate little, one that is sure moves it
much; the same data split between D and W by how they go on (a drift that keeps its size is wear,
one that shrinks is warm-up). The first run measured sets ``a = z`` (variance se^2) and the drifts
start at 0 with standard deviations ``drift_sd_deg`` and ``warmup_sd_deg`` (the prior: what a
drift per run may be before any is seen). With ``warmup_sd_deg = 0`` it is the Kalman form of
the double EWMA (a local linear trend).

State per bend: x (n, 3) = [a, D, W] deg, P (n, 3, 3) deg^2 its covariance. Pure functions.
"""

from __future__ import annotations

import numpy as np


def transition(warmup_runs: float) -> np.ndarray:
    """(3, 3) the run-to-run transition of [a, D, W]."""
    phi = float(np.exp(-1.0 / warmup_runs)) if warmup_runs > 0 else 0.0
    return np.array([[1.0, 1.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, phi]])


def prior(z_deg: np.ndarray, se_deg: np.ndarray, drift_sd_deg: float, warmup_sd_deg: float):
    """The estimate after the first run measured: x (n, 3) = [z, 0, 0] and P (n, 3, 3) =
    diag(se^2, drift_sd^2, warmup_sd^2), from offsets z (n,) and standard errors se (n,) deg."""
    z = np.asarray(z_deg, float)
    x = np.stack([z, np.zeros_like(z), np.zeros_like(z)], axis=1)
    p = np.zeros((len(z), 3, 3))
    p[:, 0, 0] = np.asarray(se_deg, float) ** 2
    p[:, 1, 1] = drift_sd_deg**2
    p[:, 2, 2] = warmup_sd_deg**2
    return x, p


def predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q_diag: np.ndarray):
    """One run ahead: x (n, 3), P (n, 3, 3) -> F x, F P F^T + Q (Q = diag(q_diag) (3,) deg^2)."""
    return x @ f.T, f @ p @ f.T + np.diag(q_diag)


def correct(x: np.ndarray, p: np.ndarray, z_deg: np.ndarray, se_deg: np.ndarray):
    """The predicted estimate x (n, 3), P (n, 3, 3) corrected by the measured offsets z (n,)
    deg with standard errors se (n,) deg (the level is observed). Returns (x, P, the gains
    K (n, 3)); a nan z leaves its bend as predicted (gain 0)."""
    z = np.asarray(z_deg, float)
    seen = np.isfinite(z)
    s = p[:, 0, 0] + np.asarray(se_deg, float) ** 2
    k = np.divide(p[:, :, 0], s[:, None], out=np.zeros_like(x), where=s[:, None] > 0)
    k[~seen] = 0.0
    e = np.where(seen, z - x[:, 0], 0.0)
    x_new = x + k * e[:, None]
    p_new = p - k[:, :, None] * p[:, 0, None, :]
    return x_new, 0.5 * (p_new + np.transpose(p_new, (0, 2, 1))), k


def restart_level(x: np.ndarray, p: np.ndarray, z_deg: np.ndarray, se_deg: np.ndarray, where):
    """Where ``where`` (n,) bool: the level set to z (n,) deg with variance se^2 and no
    correlation with the drifts, which keep their predicted values (a detected change: a full
    correction of the level, the machine's drifts stay)."""
    x, p = x.copy(), p.copy()
    x[where, 0] = np.asarray(z_deg, float)[where]
    p[where, 0, :] = 0.0
    p[where, :, 0] = 0.0
    p[where, 0, 0] = np.asarray(se_deg, float)[where] ** 2
    return x, p


def pack(p: np.ndarray) -> list[list[float]]:
    """P (n, 3, 3) -> per bend the upper triangle [P00, P01, P02, P11, P12, P22] (for JSON)."""
    i, j = np.triu_indices(3)
    return [[round(float(v), 12) for v in row[i, j]] for row in p]


def unpack(rows, n: int) -> np.ndarray:
    """The inverse of :func:`pack` (as many bends as ``rows`` has); None (a state without a
    covariance) gives zeros (n, 3, 3)."""
    if rows is None:
        return np.zeros((n, 3, 3))
    i, j = np.triu_indices(3)
    values = np.asarray(rows, float).reshape(-1, 6)
    p = np.zeros((len(values), 3, 3))
    p[:, i, j] = values
    p[:, j, i] = values
    return p

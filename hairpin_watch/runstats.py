"""A run's parts as one measurement: which bends of which parts to leave out, the mean and its
standard error.

Outliers are judged against the run itself, bend by bend: the centre is the median over the run's
parts and the spread a robust standard deviation, 1.4826 x the median absolute deviation (MAD),
never below the scanner's repeatability (six parts can agree by chance more closely than a scanner
measures). A bend of a part is left out when it is more than ``limit_sigma`` spreads from that
bend's median, or more than ``max_deg`` (an absolute cap). A misloaded part or a bad scan is
degrees off on one bend (a mirror-averaged bad scan: on two) while the parts of a run scatter by
hundredths, so that bend is left out; a deviation small enough to stay in moves the mean by at
most ``limit / parts``. A part with a bend left out is reported as left out (with the bend).

The part's other bends still measure it. Part to part the wire (its E and K) scatters, and that
moves every bend of a part the same way: in the realistic world a part's deviation is a part
effect common to its bends plus a few thousandths per bend. So the run's mean is the fit of the
two-way model ``d_ij = b_j + p_i`` (bend j, part i; least squares over the bends kept), with a
left-out bend taken as ``b_j + p_i``: its part's effect, measured on its other bends, stays in
the mean. Without a left-out bend this is the plain mean over the parts. Leaving one bend out
then costs the interaction residual, not the part's whole scatter; leaving the whole part out
(the mean of the others) moved the next program by up to 0.03 deg against the same part made
right, in the loop's fast stand-in (a run whose parts scatter 0.02 deg, one part fewer).

Pure functions: (m, n) deviations (m parts x n bends, deg) in, numpy out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution x this = its standard deviation
MIN_PARTS = 3  # with fewer parts the median cannot tell which one is off


@dataclass
class RunStats:
    """One run's measurement of n bends from m parts."""

    mean_deg: np.ndarray  # (n,) mean over the parts, a left-out bend as its part's fit
    stderr_deg: np.ndarray  # (n,) standard error of that mean
    spread_deg: np.ndarray  # (n,) robust sd of the parts (the outlier test's unit)
    left_out: np.ndarray  # (m,) bool: a bend of the part was left out
    reasons: list[str | None]  # (m,) why a part was left out
    bends_out: np.ndarray  # (m, n) bool: which bends of which parts

    @property
    def kept(self) -> int:
        """Parts with no bend left out."""
        return int((~self.left_out).sum())


def robust_spread(deviation_deg: np.ndarray, floor_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(median (n,), robust sd (n,)) over the parts of (m, n) deviations (nan: not counted);
    the sd is 1.4826 x MAD, at least ``floor_deg``."""
    dev = np.atleast_2d(np.asarray(deviation_deg, dtype=float))
    median = np.nanmedian(dev, axis=0)
    mad = np.nanmedian(np.abs(dev - median), axis=0)
    return median, np.maximum(MAD_TO_SIGMA * mad, floor_deg)


def _beyond(
    dev: np.ndarray, reference: np.ndarray, *, floor_deg: float, limit_sigma: float, max_deg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distances (m, n) of all bends from the per-bend median of ``reference`` (m, n; nan: not
    in it), the limit (n,), which distances are beyond it, the median and the spread (n,)."""
    median, sigma = robust_spread(reference, floor_deg)
    distance = np.abs(dev - median)
    limit = np.full(dev.shape[1], np.inf)
    if limit_sigma > 0:
        limit = limit_sigma * sigma
    if max_deg > 0:
        limit = np.minimum(limit, max_deg)
    return distance, limit, distance > limit, median, sigma


def outlier_bends(
    deviation_deg: np.ndarray, *, floor_deg: float, limit_sigma: float, max_deg: float
) -> tuple[np.ndarray, list[str | None]]:
    """Which bends of m parts to leave out ((m, n) bool) and why (a line per part, None when
    none of its bends is). Two passes: each bend is judged against the median and spread over
    the parts of all, then over the bends the first pass kept (two bad parts of six inflate the
    first spread). Needs at least 3 parts; never leaves out a bend of every part.
    ``limit_sigma`` <= 0 and ``max_deg`` <= 0 switch the two tests off."""
    dev = np.atleast_2d(np.asarray(deviation_deg, dtype=float))
    m = dev.shape[0]
    reasons: list[str | None] = [None] * m
    if m < MIN_PARTS:
        return np.zeros(dev.shape, dtype=bool), reasons
    options = {"floor_deg": floor_deg, "limit_sigma": limit_sigma, "max_deg": max_deg}
    _, _, first, _, _ = _beyond(dev, dev, **options)
    enough = (~first).sum(axis=0) >= MIN_PARTS  # per bend: a second pass can trust its centre
    reference = np.where(first & enough, np.nan, dev)
    distance, limit, out, median, sigma = _beyond(dev, reference, **options)
    out[:, out.all(axis=0)] = False
    for i in np.flatnonzero(out.any(axis=1)):
        k = int(np.argmax(np.where(out[i], distance[i] / limit, -np.inf)))
        reasons[i] = (
            f"BOP {k + 1} is {dev[i, k] - median[k]:+.3f} deg from the run's median "
            f"(limit {limit[k]:.3f} deg: {limit_sigma:g} x robust spread {sigma[k]:.3f} deg"
            + (f", at most {max_deg:g} deg)" if max_deg > 0 else ")")
            + "".join(f", BOP {j + 1}" for j in np.flatnonzero(out[i]) if j != k)
            + _scope(int(out[i].sum()), dev.shape[1])
        )
    return out, reasons


def _scope(left_out: int, bends: int) -> str:
    """What leaving ``left_out`` of a part's ``bends`` bends out means, for its reason."""
    if left_out == bends:
        return ""
    if left_out == 1:
        return ": left out of that bend's mean (its other bends count)"
    return ": left out of those bends' means (its other bends count)"


def outlier_parts(
    deviation_deg: np.ndarray, *, floor_deg: float, limit_sigma: float, max_deg: float
) -> tuple[np.ndarray, list[str | None]]:
    """(m,) bool: the parts with a bend :func:`outlier_bends` leaves out, and why."""
    out, reasons = outlier_bends(
        deviation_deg, floor_deg=floor_deg, limit_sigma=limit_sigma, max_deg=max_deg
    )
    return np.asarray(out.any(axis=1), dtype=bool), reasons


def two_way_fit(deviation_deg: np.ndarray, kept: np.ndarray) -> tuple[np.ndarray, float, int]:
    """The least-squares fit of ``d_ij = b_j + p_i`` to the kept entries of (m, n) deviations
    (kept (m, n) bool; every part with at least one kept bend): (the fitted values (m, n),
    the sum of squared residuals, its degrees of freedom)."""
    dev = np.asarray(deviation_deg, dtype=float)
    m, n = dev.shape
    rows, cols = np.nonzero(kept)
    design = np.zeros((len(rows), n + m))
    design[np.arange(len(rows)), cols] = 1.0
    design[np.arange(len(rows)), n + rows] = 1.0
    coef, *_ = np.linalg.lstsq(design, dev[rows, cols], rcond=None)
    fitted = coef[:n][None, :] + coef[n:][:, None]
    residual = dev[rows, cols] - fitted[rows, cols]
    return fitted, float(residual @ residual), len(rows) - (n + m - 1)


def run_statistics(
    deviation_deg: np.ndarray,
    *,
    floor_deg: float,
    limit_sigma: float,
    max_deg: float,
) -> RunStats:
    """The run's mean deviation per bend (the two-way fit's, a left-out bend as its part's fit;
    without one, the plain mean), its standard error and the left-out bends. The standard
    error: the sample sd over the parts (at least ``floor_deg``) over the square root of their
    number, and for each left-out bend the fit's residual sd (at least ``floor_deg``) over the
    number of parts. A part with every bend left out does not count."""
    dev = np.atleast_2d(np.asarray(deviation_deg, dtype=float))
    out, reasons = outlier_bends(dev, floor_deg=floor_deg, limit_sigma=limit_sigma, max_deg=max_deg)
    counted = ~out.all(axis=1)
    filled, filled_out = dev[counted], out[counted]
    if filled_out.any():
        fitted, ssr, dof = two_way_fit(filled, ~filled_out)
        filled = np.where(filled_out, fitted, filled)
        residual_sd = max(np.sqrt(ssr / dof) if dof > 0 else 0.0, floor_deg)
    else:
        residual_sd = 0.0
    parts = len(filled)
    sd = filled.std(axis=0, ddof=1) if parts > 1 else np.zeros(dev.shape[1])
    variance = np.maximum(sd, floor_deg) ** 2 / parts
    variance += filled_out.sum(axis=0) * residual_sd**2 / parts**2
    _, spread = robust_spread(dev, floor_deg)
    return RunStats(
        mean_deg=filled.mean(axis=0),
        stderr_deg=np.sqrt(variance),
        spread_deg=spread,
        left_out=np.asarray(out.any(axis=1), dtype=bool),
        reasons=reasons,
        bends_out=out,
    )

"""Statistical process control per bend: X-bar/s charts over runs and Cp/Cpk against the tolerance.

A run's parts are one subgroup per bend: its accepted parts' bend errors as judged against the
tolerance (measured - design, per physical bend; the journal's ``features.verdict.bend_error_deg``,
else ``features.deviation_deg``), without the bends the run's mean left out (a misload, a bad
scan: the closing's ``scans[].left_out_bops``), as the controller counts them: a misloaded
part's other bends stay in. So a bend's subgroup size ``n`` is its own. The rule for the limits,
from the process's own history:

- A *segment* starts at run 0 and at every run in which the controller detected a change (the
  closing's ``changes``: a batch change, a new coil). Limits are recomputed in each segment.
- Its first :data:`SKIP_RUNS` run(s) are left out of the base (run 0 is the model's open-loop
  program; after a change the program in force predates it): the controller's transient.
- The next :data:`BASE_RUNS` runs with at least 2 parts are the base (phase I). From them the
  grand mean and the within-run sigma (mean of s / c4(n)); a base run outside those trial
  limits (X-bar or s) is dropped once and the limits computed again. Fewer than
  :data:`MIN_BASE_RUNS` base runs: no limits yet.
- Limits per run (its subgroup size n): X-bar centre +- 3 sigma / sqrt(n); s chart centre
  c4(n) sigma, UCL (c4 + 3 sqrt(1 - c4^2)) sigma, LCL max(0, c4 - 3 sqrt(1 - c4^2)) sigma.
- Cp = 2T / 6 sigma and Cpk = min(T - mu, mu + T) / 3 sigma (tolerance +-T around the design),
  sigma the within-run sigma and mu the mean of every settled part of the segment so far.

Pure functions (:func:`chart`) over subgroups; :func:`from_journal` reads them from a journal.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SKIP_RUNS = 1
BASE_RUNS = 5
MIN_BASE_RUNS = 3
RULE = (
    f"limits from the first {BASE_RUNS} runs (at least {MIN_BASE_RUNS}) of 2+ parts after the "
    f"start or a detected change, skipping {SKIP_RUNS} run; base runs outside the trial limits "
    "dropped once; recomputed after every change"
)


def c4(n: int | np.ndarray) -> np.ndarray:
    """The bias factor of the sample standard deviation for subgroups of n >= 2 (array; NaN
    where n < 2: one part has no spread, and no limits)."""
    n_arr = np.atleast_1d(np.asarray(n, float))
    m = np.maximum(n_arr, 2.0)
    lg = np.vectorize(math.lgamma)
    out = np.sqrt(2.0 / (m - 1.0)) * np.exp(lg(m / 2.0) - lg((m - 1.0) / 2.0))
    return np.where(n_arr >= 2, out, np.nan)


@dataclass
class RunPoint:
    """One run's subgroup per bend: sizes (b,) int, mean and sd (b,) deg, and, once the
    segment has a base, its limits."""

    run: int
    n: np.ndarray
    xbar_deg: np.ndarray
    s_deg: np.ndarray
    segment: int  # the run that started its segment
    scan_id: int | None = None  # the run's last part (where the recording puts the point)
    base: bool = False  # used for the limits
    center_deg: np.ndarray | None = None
    ucl_deg: np.ndarray | None = None
    lcl_deg: np.ndarray | None = None
    s_center_deg: np.ndarray | None = None
    s_ucl_deg: np.ndarray | None = None
    s_lcl_deg: np.ndarray | None = None
    cp: np.ndarray | None = None  # to date in its segment
    cpk: np.ndarray | None = None

    @property
    def out_of_control(self) -> np.ndarray:
        """(b,) bool: X-bar or s outside its limits (False without limits)."""
        if self.ucl_deg is None or self.lcl_deg is None or self.s_ucl_deg is None:
            return np.zeros(len(self.xbar_deg), bool)
        assert self.s_lcl_deg is not None
        return (
            (self.xbar_deg > self.ucl_deg)
            | (self.xbar_deg < self.lcl_deg)
            | (self.s_deg > self.s_ucl_deg)
            | (self.s_deg < self.s_lcl_deg)
        )


@dataclass
class Chart:
    """The X-bar/s charts of every bend over the runs, and the capability now."""

    tolerance_deg: np.ndarray
    runs: list[RunPoint] = field(default_factory=list)
    segments: list[int] = field(default_factory=list)

    @property
    def latest(self) -> RunPoint | None:
        return self.runs[-1] if self.runs else None

    def to_json(self) -> dict[str, Any]:
        """The ``status --json`` shape: the rule, the segments, per bend the latest point."""
        last = self.latest
        bends = []
        for k, tol in enumerate(self.tolerance_deg):
            row: dict[str, Any] = {"bop": k + 1, "tolerance_deg": float(tol)}
            if last is not None:
                row.update(
                    run=last.run,
                    n=int(last.n[k]),
                    xbar_deg=_r(last.xbar_deg[k]),
                    s_deg=_r(last.s_deg[k]),
                )
                for key in ("center_deg", "lcl_deg", "ucl_deg", "s_ucl_deg", "cp", "cpk"):
                    v = getattr(last, key)
                    row[key] = None if v is None else _r(v[k])
                row["out_of_control"] = bool(last.out_of_control[k])
            bends.append(row)
        return {"rule": RULE, "segments": self.segments, "bends": bends}


def _r(x: float) -> float | None:
    return round(float(x), 4) if np.isfinite(x) else None


def _limits(points: Sequence[RunPoint]) -> tuple[np.ndarray, np.ndarray] | None:
    """Grand mean and within-run sigma (b,) of base runs; None when too few."""
    if len(points) < MIN_BASE_RUNS:
        return None
    xbar = np.array([p.xbar_deg for p in points])
    sigma = np.array([p.s_deg / c4(p.n) for p in points])
    return xbar.mean(axis=0), sigma.mean(axis=0)


def _set_limits(p: RunPoint, center: np.ndarray, sigma: np.ndarray) -> None:
    c = c4(p.n)
    spread = 3.0 * np.sqrt(np.maximum(0.0, 1.0 - c * c))
    p.center_deg = center
    p.ucl_deg = center + 3.0 * sigma / np.sqrt(p.n)
    p.lcl_deg = center - 3.0 * sigma / np.sqrt(p.n)
    p.s_center_deg = c * sigma
    p.s_ucl_deg = (c + spread) * sigma
    p.s_lcl_deg = np.maximum(0.0, c - spread) * sigma


def _base(points: Sequence[RunPoint]) -> tuple[np.ndarray, np.ndarray] | None:
    """Phase I of one segment: the first BASE_RUNS settled runs, outliers dropped once."""
    base = [p for p in points[SKIP_RUNS:] if p.n.min() >= 2][:BASE_RUNS]
    trial = _limits(base)
    if trial is None:
        return None
    for p in base:
        _set_limits(p, *trial)
    kept = [p for p in base if not p.out_of_control.any()]
    final = _limits(kept) or trial
    for p in kept if _limits(kept) is not None else base:
        p.base = True
    return final


def _capability(points: Sequence[RunPoint], groups: Mapping[int, np.ndarray], tol: np.ndarray):
    """Cp, Cpk (b,) of a segment's settled runs so far (None with fewer than 2 such runs)."""
    settled = [p for p in points[SKIP_RUNS:] if p.n.min() >= 2]
    if len(settled) < 2:
        return None, None
    sigma = np.mean([p.s_deg / c4(p.n) for p in settled], axis=0)
    mu = np.nanmean(np.concatenate([groups[p.run] for p in settled]), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cp = 2.0 * tol / (6.0 * sigma)
        cpk = np.minimum(tol - mu, mu + tol) / (3.0 * sigma)
    return cp, cpk


def _run_point(run: int, group: np.ndarray, segment: int, scan_id: int | None) -> RunPoint:
    """A run's point from its parts' bend errors (m, b) deg, NaN where a bend was left out:
    per bend its own size, mean and sample sd (0 for one part, NaN mean for none)."""
    kept = np.isfinite(group)
    n = kept.sum(axis=0)
    total = np.where(kept, group, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        xbar = total / n
        sq = np.where(kept, group - xbar, 0.0) ** 2
        s = np.where(n > 1, np.sqrt(sq.sum(axis=0) / np.maximum(n - 1, 1)), 0.0)
    return RunPoint(run=run, n=n, xbar_deg=xbar, s_deg=s, segment=segment, scan_id=scan_id)


def chart(
    groups: Mapping[int, np.ndarray],
    change_runs: Sequence[int],
    tolerance_deg: np.ndarray,
    last_scan: Mapping[int, int] | None = None,
) -> Chart:
    """The charts from subgroups ``run -> (m, b)`` bend errors, deg, runs in which a change was
    detected, and the tolerance (b,) deg (the rule in the module docstring); ``last_scan``: run
    -> the journal id of its last part."""
    tol = np.asarray(tolerance_deg, float)
    out = Chart(tol)
    starts = sorted({0, *change_runs})
    for start, end in zip(starts, starts[1:] + [math.inf]):
        runs = [r for r in sorted(groups) if start <= r < end and len(groups[r])]
        if not runs:
            continue
        out.segments.append(start)
        points = [
            _run_point(r, groups[r], start, None if last_scan is None else last_scan.get(r))
            for r in runs
        ]
        base = _base(points)
        for i, p in enumerate(points):
            if base is not None:
                _set_limits(p, *base)
            else:
                p.center_deg = p.ucl_deg = p.lcl_deg = None
                p.s_center_deg = p.s_ucl_deg = p.s_lcl_deg = None
            p.cp, p.cpk = _capability(points[: i + 1], groups, tol)
        out.runs.extend(points)
    return out


def subgroups(
    journal: Any, design: str | None = None
) -> tuple[dict[int, np.ndarray], dict[int, int]]:
    """run -> (m, b) bend errors, deg, of ``design``'s accepted parts (NaN where the run's mean
    left a bend out), and run -> the journal id of its last part, from a journal (every
    design's when None). A part left out whose closing does not say which bends (a journal
    older than per-bend outliers) is left out whole, as it was then."""
    left_out = _left_out_bops(journal, design)
    by_run: dict[int, list[list[float]]] = {}
    last: dict[int, int] = {}
    for row in journal.run_parts(design):
        features = json.loads(row["features"] or "{}")
        verdict = features.get("verdict") or {}
        errors = verdict.get("bend_error_deg") or features.get("deviation_deg")
        bops = left_out.get(row["name"], []) if row["outlier"] else []
        if not errors or (row["outlier"] and not bops):
            continue
        values = [math.nan if k + 1 in bops else float(e) for k, e in enumerate(errors)]
        by_run.setdefault(int(row["run"]), []).append(values)
        last[int(row["run"])] = int(row["id"])
    return {run: np.array(v, float) for run, v in by_run.items()}, last


def _left_out_bops(journal: Any, design: str | None) -> dict[str, list[int]]:
    """scan name -> the BOPs its run's closing left out of the mean (``scans[].left_out_bops``)."""
    out: dict[str, list[int]] = {}
    for row in journal.runs(design):
        for scan in json.loads(row["closing"] or "{}").get("scans", []):
            if scan.get("left_out_bops"):
                out[scan["name"]] = [int(k) for k in scan["left_out_bops"]]
    return out


def change_runs(journal: Any, design: str | None = None) -> list[int]:
    """The runs of ``design`` whose closing detected a change on any bend."""
    out = []
    for row in journal.runs(design):
        if row["closing"] and any(json.loads(row["closing"]).get("changes") or []):
            out.append(int(row["run"]))
    return out


def from_journal(journal: Any, tolerance_deg: np.ndarray, design: str | None = None) -> Chart:
    """The charts of a cell's part type ``design`` (every part's when None: a one-design cell)
    from its journal (read only)."""
    groups, last = subgroups(journal, design)
    return chart(groups, change_runs(journal, design), tolerance_deg, last)

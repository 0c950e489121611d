"""Run-to-run control: per bend, what the plant does beyond the process model, estimated run by
run; the next program inverts the model at the target that cancels it.

For bend k the program of run i asked the metamodel for target t_k and got die angle u_k; the model
predicts the angle t_k + r_k there (r_k: the inverse's residual, 0 unless u_k was clipped to the
metamodel's validity). The run measured y_k (mean of its parts), so the plant's offset beyond the
model is ``z_k = y_k - (t_k + r_k) + m`` (m: the machine offset of an identified batch, else 0).
The controller keeps a level a_k of that offset and, for the double EWMA, a drift D_k per run, and
predicts a_k + D_k for the next run. The next target makes model + offset hit the reference w_k::

    t_k(i+1) = w_k + m - (a_k + D_k)          u_k(i+1) = f^-1(t_k(i+1), p)

The innovation ``e_k = z_k - (a_k + D_k)`` is the run's deviation from the reference when the
inverse was exact. The laws (cell.toml ``control.law``):

- ``eq1``   paper eq. (1): ``a += gain * e``; with gain 1 this is t(i+1) = t(i) - e(i), the
            paper's law, every run a full correction
- ``ewma``  ``a += level_gain * s * e`` with s = e^2 / (e^2 + se^2), se the run mean's standard
            error: the part of e that is not significant is not fed back
- ``dewma`` double EWMA (semiconductor run-to-run control's drift tracker, Holt's method): the
            level as ``ewma`` from the prediction a + D, and ``D += drift_gain * s * e``
- ``kalman`` a Kalman filter (:mod:`hairpin_watch.kalman`) of the level, a steady drift D (die
            wear) and a fading drift W (warm-up: W shrinks by exp(-1 / warmup_runs) a run);
            it predicts a + D + W and weighs each run by its standard error through the
            filter's gains (no significance weight, no 1/k start: its prior starts it)

The EWMAs' estimates start as Holt's do: the first run measured sets a = z, the second (dewma)
a = z and D = e; the gains then fall as 1/k (a running mean) until they reach level_gain and
drift_gain. From the second run on a per-bend change detector (:mod:`hairpin_watch.changes`,
CUSUM on e / sd(e); sd(e) from the run mean's standard error, for the kalman law the filter's
own innovation sd, sqrt(P_level + se^2), which in the second run holds the drifts' prior: a
drift no one could know after one run is no change) answers a detected change with a full
correction in one run: a = z, the CUSUM restarts. The drift is the machine's (die wear, warm-up)
and a new batch does not change it, so it is kept (both of the kalman law's drifts): in the
realistic world resetting it too doubled the deviation in the run after a batch change (0.06
against 0.03 deg, in the fast stand-in of the loop the law was tuned with) for nothing. A
bend whose die angle would leave the metamodel's validity goes to the bound (clipped, with an
alarm): its offset keeps being measured, so nothing winds up. Pure functions: numpy in, numpy
out; the inverse comes in as a callable.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hairpin_watch import kalman
from hairpin_watch.changes import cusum_step
from hairpin_watch.identify import Batch

#: inverse(target_deg (n,)) -> (bend_deg (n,), residual_deg (n,), inside (n,) bool, reasons list)
InverseFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, list]]
LAWS = ("eq1", "ewma", "dewma", "kalman")
#: the kalman law's parameters (Settings fields, cell.toml [control] keys)
KALMAN_KEYS = ("warmup_runs", "drift_sd_deg", "warmup_sd_deg", "level_noise_deg", "drift_noise_deg")
#: var(innovation) / se^2: this run's error and the prediction's, which is about twice it again
INNOVATION_VARIANCE_FACTOR = 3.0


@dataclass(frozen=True)
class Settings:
    """The control law and its parameters (cell.toml [control])."""

    law: str = "kalman"
    gain: float = 1.0  # eq1's gain (1: the paper's law)
    level_gain: float = 0.5  # ewma, dewma: the level's weight
    drift_gain: float = 0.1  # dewma: the drift's weight
    dead_band_deg: float = 0.0  # |e| at or below it counts as 0
    change_threshold: float = 4.0  # CUSUM threshold h in sd of e (0: no detector)
    # kalman (hairpin_watch.kalman): the warm-up's time constant, the drifts' priors per run,
    # the random walks of the level and of the wear drift per run
    warmup_runs: float = 2.0
    drift_sd_deg: float = 0.05
    warmup_sd_deg: float = 0.02
    level_noise_deg: float = 0.01
    drift_noise_deg: float = 0.002

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"unknown control law {self.law!r} (known: {', '.join(LAWS)})")


@dataclass
class State:
    """What the controller knows after a run, per bend (n,): the offset level (deg), its drift
    (deg per run), the CUSUM sums, per bend the runs measured (0: none yet), the runs measured
    in all, the batch estimate the targets use (None: the nominal wire) and the latest batch
    estimate (shown; the same one when the targets use it)."""

    level_deg: np.ndarray
    drift_deg: np.ndarray
    cusum_up: np.ndarray
    cusum_down: np.ndarray
    fresh: np.ndarray  # int (n,)
    runs_measured: int = 0
    batch: Batch | None = None
    estimate: Batch | None = None
    warmup_deg: np.ndarray | None = None  # kalman: the decaying drift per run (None: 0)
    covariance: np.ndarray | None = None  # kalman: (n, 3, 3) of [level, drift, warm-up]

    def __post_init__(self) -> None:
        n = len(self.level_deg)
        if self.warmup_deg is None:
            self.warmup_deg = np.zeros(n)
        if self.covariance is None:
            self.covariance = np.zeros((n, 3, 3))

    @classmethod
    def initial(cls, n: int) -> State:
        zeros = np.zeros(n)
        return cls(zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy(), np.zeros(n, int))

    def to_json(self) -> dict[str, Any]:
        return {
            "level_deg": [round(float(v), 9) for v in self.level_deg],
            "drift_deg": [round(float(v), 9) for v in self.drift_deg],
            "cusum_up": [round(float(v), 6) for v in self.cusum_up],
            "cusum_down": [round(float(v), 6) for v in self.cusum_down],
            "fresh": [int(v) for v in self.fresh],
            "runs_measured": self.runs_measured,
            "batch": None if self.batch is None else self.batch.to_json(),
            "estimate": None if self.estimate is None else self.estimate.to_json(),
            "warmup_deg": [round(float(v), 9) for v in self.warmup],
            "covariance": kalman.pack(self.cov),
        }

    @property
    def warmup(self) -> np.ndarray:
        """(n,) the decaying drift per run (0 but for the kalman law)."""
        assert self.warmup_deg is not None
        return self.warmup_deg

    @property
    def cov(self) -> np.ndarray:
        """(n, 3, 3) the kalman law's covariance of [level, drift, warm-up] (0: none)."""
        assert self.covariance is not None
        return self.covariance

    @classmethod
    def from_json(cls, data: Mapping[str, Any], n: int) -> State:
        """The state a journal row keeps; a row of the first daemon version (targets only) gives
        a fresh state (the level the eq. (1) targets imply is restored by the caller)."""
        if "level_deg" not in data:
            return cls.initial(n)
        batch, estimate = data.get("batch"), data.get("estimate")
        return cls(
            level_deg=np.asarray(data["level_deg"], float),
            drift_deg=np.asarray(data["drift_deg"], float),
            cusum_up=np.asarray(data["cusum_up"], float),
            cusum_down=np.asarray(data["cusum_down"], float),
            fresh=np.asarray(data["fresh"], int),
            runs_measured=int(data.get("runs_measured", 0)),
            batch=None if batch is None else Batch.from_json(batch),
            estimate=None if estimate is None else Batch.from_json(estimate),
            warmup_deg=np.asarray(data.get("warmup_deg", np.zeros(n)), float),
            covariance=kalman.unpack(data.get("covariance"), n),
        )


@dataclass
class Update:
    """One measured run through the controller (arrays (n,))."""

    state: State
    offset_deg: np.ndarray  # z: plant beyond the model this run
    innovation_deg: np.ndarray  # e = z - prediction (nan where not measured)
    weight: np.ndarray  # the share of e fed back (significance)
    sigma_deg: np.ndarray  # sd of e the change detector uses
    changed: np.ndarray  # bool: a change was detected


@dataclass
class ControlStep:
    """A program's bends (n,): targets, die angles, inverse residuals, inside the validity."""

    target_deg: np.ndarray
    bend_deg: np.ndarray
    residual_deg: np.ndarray
    inside: np.ndarray
    alarms: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------ estimation
def predicted_offset(state: State, law: str) -> np.ndarray:
    """(n,) the offset the controller expects in the next run: a + D (dewma), a + D + W
    (kalman), else a."""
    if law == "kalman":
        return state.level_deg + state.drift_deg + state.warmup
    return state.level_deg + (state.drift_deg if law == "dewma" else 0.0)


def significance_weight(innovation_deg: np.ndarray, stderr_deg: np.ndarray) -> np.ndarray:
    """(n,) e^2 / (e^2 + se^2): near 1 for an innovation far beyond its standard error, near 0
    for one within it (1 where both are 0)."""
    e2 = np.asarray(innovation_deg, float) ** 2
    se2 = np.asarray(stderr_deg, float) ** 2
    return np.divide(e2, e2 + se2, out=np.ones_like(e2), where=(e2 + se2) > 0)


def apply_dead_band(deviation_deg: np.ndarray, dead_band_deg: float) -> np.ndarray:
    """Deviations with magnitude at or below the dead band count as zero. (n,) deg -> (n,) deg."""
    deviation_deg = np.asarray(deviation_deg, dtype=float)
    return np.where(np.abs(deviation_deg) <= dead_band_deg, 0.0, deviation_deg)


def innovation_sigma(stderr_deg: np.ndarray) -> np.ndarray:
    """(n,) sd of an innovation from the run mean's standard error (n,): this run's error and
    the prediction's, measured in the benchmark's worlds at about twice this run's variance."""
    return np.sqrt(INNOVATION_VARIANCE_FACTOR) * np.asarray(stderr_deg, float)


def gains(fresh: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    """(n,) the level's and the drift's gain for bends measured ``fresh`` (n,) runs before this
    one. eq1: ``gain``, no drift. ewma: 1 for the first run, then a running mean (1/2, 1/3,
    ...) until ``level_gain``. dewma: Holt's start (the first run sets the level, the second the
    level and the drift), then 1/k until ``level_gain`` and ``drift_gain``."""
    k = np.asarray(fresh, float)
    if settings.law == "eq1":
        return np.full(k.shape, settings.gain), np.zeros(k.shape)
    if settings.law == "ewma":
        return np.maximum(settings.level_gain, 1.0 / (k + 1.0)), np.zeros(k.shape)
    level = np.where(k <= 1, 1.0, np.maximum(settings.level_gain, 1.0 / np.maximum(k, 1.0)))
    drift = np.where(k < 1, 0.0, np.maximum(settings.drift_gain, 1.0 / np.maximum(k, 1.0)))
    return level, drift


def update(
    state: State,
    offset_deg: np.ndarray,
    stderr_deg: np.ndarray,
    settings: Settings,
    *,
    detected: Update | None = None,
) -> Update:
    """The controller after a run that measured the offsets z (n,) with standard errors (n,);
    a nan offset (no usable measurement of that bend) carries the prediction forward.
    ``detected``: an update of the same run made before (against another batch estimate) whose
    change calls and CUSUM sums stand; only the estimate is made again."""
    z = np.asarray(offset_deg, float)
    se = np.asarray(stderr_deg, float)
    seen = np.isfinite(z)
    law = settings.law
    prediction = predicted_offset(state, law)
    e = np.where(seen, z - prediction, np.nan)
    if law == "kalman":  # the filter's own innovation sd: its prediction's variance and se^2
        _, predicted_cov = kalman_predicted(state, se, settings)
        sigma = np.sqrt(predicted_cov[:, 0, 0] + np.where(np.isfinite(se), se, 0.0) ** 2)
    else:
        sigma = innovation_sigma(se)
    unknown = state.fresh == 0  # nothing measured yet: no prediction to judge a change by
    if detected is not None:
        up, down = detected.state.cusum_up, detected.state.cusum_down
        changed = detected.changed.copy()
    else:
        up, down, changed = cusum_step(
            state.cusum_up,
            state.cusum_down,
            np.where(unknown, np.nan, e / sigma),
            threshold=settings.change_threshold,
        )
    changed &= seen & ~unknown
    fed = apply_dead_band(np.where(seen, e, 0.0), settings.dead_band_deg)
    if law == "kalman":
        level, drift, warmup, cov, weight = kalman_estimate(state, z, se, fed, changed, settings)
    else:
        level, drift, weight = ewma_estimate(state, z, se, fed, changed, settings)
        warmup, cov = state.warmup, state.cov
    if law in ("dewma", "kalman"):  # a drift just started explains its innovation: sums restart
        up = np.where((state.fresh == 1) & ~changed, 0.0, up)
        down = np.where((state.fresh == 1) & ~changed, 0.0, down)
    fresh = np.where(seen & ~(changed & (state.fresh == 1)), state.fresh + 1, state.fresh)
    runs = state.runs_measured + int(seen.any())
    new = State(level, drift, up, down, fresh, runs, state.batch, state.estimate, warmup, cov)
    return Update(new, z, e, np.where(seen, weight, 0.0), sigma, changed)


def ewma_estimate(
    state: State,
    z: np.ndarray,
    se: np.ndarray,
    fed: np.ndarray,
    changed: np.ndarray,
    settings: Settings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """eq1, ewma, dewma: (level, drift, weight) (n,) after a run that measured the offsets z
    (n,) (nan: not measured) with standard errors se, the innovations as fed back ``fed`` (the
    dead band applied) and the bends whose change detector fired."""
    law = settings.law
    seen = np.isfinite(z)
    prediction = predicted_offset(state, law)
    starting = (state.fresh == 0) & (law != "eq1")  # eq. (1) uses its gain from the first run
    level_gain, drift_gain = gains(state.fresh, settings)
    initial = level_gain >= 1.0  # the estimate starts: no significance weighting
    weight = np.where(initial | (law == "eq1"), 1.0, significance_weight(fed, se))
    level = prediction + level_gain * weight * fed
    drift = state.drift_deg + drift_gain * weight * fed
    # a change: the level takes this run's offset as it is (a full correction); the drift, the
    # machine's, stays; a change in the drift's first run leaves it to the next run
    level = np.where(changed | starting, z, level)
    drift = np.where(changed | starting, state.drift_deg, drift)
    level = np.where(seen, level, prediction)
    drift = np.where(seen, drift, state.drift_deg)
    return level, drift, weight


def kalman_predicted(
    state: State, stderr_deg: np.ndarray, settings: Settings
) -> tuple[np.ndarray, np.ndarray]:
    """The kalman law's estimate one run ahead of ``state``: x (n, 3) and P (n, 3, 3) of [level,
    drift, warm-up]. A bend measured before without a covariance (a state of another law) gets
    the prior around its estimate, its level's variance from this run's standard errors (n,)."""
    se = np.where(np.isfinite(stderr_deg), stderr_deg, 0.0)
    x = np.stack([state.level_deg, state.drift_deg, state.warmup], axis=1)
    _, p0 = kalman.prior(state.level_deg, se, settings.drift_sd_deg, settings.warmup_sd_deg)
    known = state.cov[:, 0, 0] > 0
    p = np.where(known[:, None, None], state.cov, p0)
    q = np.array([settings.level_noise_deg**2, settings.drift_noise_deg**2, 0.0])
    return kalman.predict(x, p, kalman.transition(settings.warmup_runs), q)


def kalman_estimate(
    state: State,
    z: np.ndarray,
    se: np.ndarray,
    fed: np.ndarray,
    changed: np.ndarray,
    settings: Settings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kalman law (:mod:`hairpin_watch.kalman`): (level, drift, warm-up, weight) (n,) and
    the covariance (n, 3, 3), arguments as :func:`ewma_estimate`. The first run measured starts
    the filter from its prior; a change restarts the level at z (the drifts stay); a bend
    measured before without a covariance (a state of another law) gets the prior around its
    estimate; weight: the level's gain."""
    seen = np.isfinite(z)
    se = np.where(np.isfinite(se), se, 0.0)
    xp, pp = kalman_predicted(state, se, settings)
    xc, pc, k = kalman.correct(xp, pp, np.where(seen, xp[:, 0] + fed, np.nan), se)
    xr, pr = kalman.restart_level(xp, pp, z, se, changed)
    xs, ps = kalman.prior(np.where(seen, z, 0.0), se, settings.drift_sd_deg, settings.warmup_sd_deg)
    start = (state.fresh == 0) & seen
    xc = np.where(changed[:, None], xr, np.where(start[:, None], xs, xc))
    pc = np.where(changed[:, None, None], pr, np.where(start[:, None, None], ps, pc))
    weight = np.where(changed | start, 1.0, k[:, 0])
    return xc[:, 0], xc[:, 1], xc[:, 2], pc, weight


# ------------------------------------------------------------------------------ the program
def targets(reference_deg: np.ndarray, state: State, law: str) -> np.ndarray:
    """(n,) the targets the next program inverts the model at: w + m - prediction."""
    offset = 0.0 if state.batch is None else state.batch.machine_offset_deg
    return np.asarray(reference_deg, float) + offset - predicted_offset(state, law)


def program_step(
    target_deg: np.ndarray,
    inverse: InverseFn,
    *,
    fallback_deg: np.ndarray,
    run: int,
    last: ControlStep | None = None,
) -> ControlStep:
    """Invert the model at the targets (n,). A bend whose die angle would leave the validity gets
    the bound (clipped, with an alarm); one the model cannot answer at all (its wire outside the
    metamodel) keeps ``fallback_deg`` (the last program's, or the reference for run 0). A bend
    whose target is exactly ``last``'s keeps its die angle exactly (no re-inversion round-off)."""
    target = np.asarray(target_deg, float)
    bend_deg, residual_deg, inside, reasons = inverse(target)
    bend_deg = np.asarray(bend_deg, float).copy()
    residual_deg = np.asarray(residual_deg, float).copy()
    inside = np.asarray(inside, bool).copy()
    if last is not None:
        same = (target == last.target_deg) & np.isfinite(last.residual_deg)
        bend_deg[same], residual_deg[same] = last.bend_deg[same], last.residual_deg[same]
        inside[same] = last.inside[same]
    alarms = []
    for k in np.flatnonzero(~inside):
        why = reasons[k] or "outside range"
        if np.isfinite(bend_deg[k]):
            alarms.append(
                f"BOP {k + 1}: target {target[k]:.3f} deg leaves the metamodel's validity ({why}); "
                f"run {run} uses the bound, bend_deg {bend_deg[k]:.3f} deg"
            )
        else:
            bend_deg[k] = float(fallback_deg[k])
            residual_deg[k] = np.nan
            alarms.append(
                f"BOP {k + 1}: the metamodel cannot answer ({why}); run {run} keeps bend_deg "
                f"{bend_deg[k]:.3f} deg"
            )
    return ControlStep(target.copy(), bend_deg, residual_deg, inside, alarms)


def first_step(reference_deg: np.ndarray, inverse: InverseFn) -> ControlStep:
    """Run 0: invert the metamodel at the reference angles w (n,) deg."""
    reference = np.asarray(reference_deg, float)
    return program_step(reference, inverse, fallback_deg=reference, run=0)


def measured_offset(
    measured_deg: np.ndarray, target_deg: np.ndarray, residual_deg: np.ndarray, state: State
) -> np.ndarray:
    """(n,) z = y - (t + r) + m: the plant beyond the model at the die angles the run bent with
    (nan for a bend the model could not answer)."""
    offset = 0.0 if state.batch is None else state.batch.machine_offset_deg
    return (
        np.asarray(measured_deg, float)
        - (np.asarray(target_deg, float) + np.asarray(residual_deg, float))
        + offset
    )


def change_alarms(result: Update) -> list[str]:
    """One line per bend whose change detector fired."""
    return [
        f"BOP {k + 1}: change detected (innovation {result.innovation_deg[k]:+.3f} deg, "
        f"{result.innovation_deg[k] / result.sigma_deg[k]:+.1f} sd): full correction"
        for k in np.flatnonzero(result.changed)
    ]

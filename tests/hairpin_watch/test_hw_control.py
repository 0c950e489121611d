"""The run-to-run controller's pure parts: run statistics, the laws, the change detector, the batch
identification, clipping, tolerances. Truth here is arithmetic made independently of the code:
linear plants with known offsets, drifts and jumps, and a linear springback law."""

from __future__ import annotations

import numpy as np
import pytest
from hwkit import PAPER, SPATIAL

from hairpin_watch import control, runstats
from hairpin_watch.changes import cusum_step
from hairpin_watch.control import Settings, State
from hairpin_watch.design import load_design
from hairpin_watch.identify import Batch, identify, prior_sd
from hairpin_watch.r2r import LastProgram, Outliers, close_run
from hairpin_watch.tolerance import part_verdict, tolerances, verdict

SPRINGBACK = 0.02  # the linear law: angle after springback = u (1 - f)


def linear_inverse(low: float = 5.0, high: float = 90.0):
    """u - f u = target -> u = target / (1 - f), clipped to the validity with the residual."""

    def inverse(target):
        u = np.asarray(target, float) / (1 - SPRINGBACK)
        clipped = np.clip(u, low, high)
        inside = clipped == u
        residual = clipped * (1 - SPRINGBACK) - np.asarray(target, float)
        return clipped, residual, inside, [None if i else "bend_deg above 90" for i in inside]

    return inverse


class LinearModel:
    """forward/inverse of the linear law for the r2r seam (material ignored)."""

    material = {"youngs_modulus_gpa": 88.0, "swift_k_mpa": 441.0}
    bounds = ((80.0, 130.0), (380.0, 500.0))

    def forward(self, bend_deg, material=None):
        return np.asarray(bend_deg, float) * (1 - SPRINGBACK)

    def inverse(self, target_deg, material=None):
        return linear_inverse()(target_deg)


def loop(settings: Settings, offset_per_run, runs: int, reference=(60.0, 45.0)):
    """A noise-free plant: angle = model(u) - offset(run). Returns the deviations per run and the
    die angles per program."""
    reference = np.asarray(reference, float)
    model = LinearModel()
    step = control.first_step(reference, model.inverse)
    last = LastProgram(step.target_deg, step.bend_deg, step.residual_deg, State.initial(2))
    deviations, bends = [], [step.bend_deg]
    for run in range(runs):
        bent = model.forward(last.bend_deg) - np.asarray(offset_per_run(run), float)
        dev = np.tile(bent - reference, (6, 1))  # six identical parts
        deviations.append(bent - reference)
        closed = close_run(
            dev,
            reference,
            last,
            settings=settings,
            outliers=Outliers(),
            model=model,
            identify_batch=False,
            run=run,
        )
        last = LastProgram(
            closed.step.target_deg, closed.step.bend_deg, closed.step.residual_deg, closed.state
        )
        bends.append(closed.step.bend_deg)
    return np.array(deviations), np.array(bends)


# ------------------------------------------------------------------------- run statistics
def test_a_misload_and_a_bad_scan_leave_out_their_bends_and_the_other_bends_count():
    rng = np.random.default_rng(3)
    part_effect = rng.normal(0.0, 0.02, (6, 1))  # the wire's E and K part to part: every bend
    right = np.array([-0.05, -0.02, -0.06]) + part_effect + rng.normal(0.0, 0.003, (6, 3))
    dev = right.copy()
    dev[2, 1] += 0.8  # misload: one bend
    dev[4, 0] += 1.5  # a bad scan, mirror-averaged onto two bends
    dev[4, 2] += 1.5
    stats = runstats.run_statistics(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    assert stats.left_out.tolist() == [False, False, True, False, True, False]
    assert stats.bends_out[2].tolist() == [False, True, False]
    assert stats.bends_out[4].tolist() == [True, False, True]
    assert stats.reasons[2].startswith("BOP 2 is +0.8") and stats.reasons[0] is None
    assert "that bend's mean" in stats.reasons[2] and "BOP 3" in stats.reasons[4]
    # a left-out bend counts as its part's fit (the part effect from its other bends): the mean
    # is within the residual of the parts' made right, leaving whole parts out is not
    error = np.abs(stats.mean_deg - right.mean(axis=0))
    whole_parts = np.abs(right[[0, 1, 3, 5]].mean(axis=0) - right.mean(axis=0))
    assert error.max() < 0.002 < whole_parts.max()
    assert np.all(stats.stderr_deg >= 0.02 / np.sqrt(6))


def test_without_a_bend_left_out_the_mean_is_the_plain_one():
    rng = np.random.default_rng(4)
    dev = -0.05 + rng.normal(0.0, 0.03, (6, 3))
    stats = runstats.run_statistics(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    assert not stats.left_out.any()
    np.testing.assert_allclose(stats.mean_deg, dev.mean(axis=0))
    sd = dev.std(axis=0, ddof=1)
    np.testing.assert_allclose(stats.stderr_deg, np.maximum(sd, 0.02) / np.sqrt(6))


def test_a_part_with_every_bend_left_out_does_not_count():
    dev = np.array([[0.01, 0.0], [-0.01, 0.01], [0.0, -0.01], [0.02, 0.0], [0.9, 0.8], [0.0, 0.0]])
    stats = runstats.run_statistics(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    assert stats.left_out.tolist() == [False] * 4 + [True, False]
    np.testing.assert_allclose(stats.mean_deg, dev[[0, 1, 2, 3, 5]].mean(axis=0))
    assert stats.reasons[4] is not None and "other bends" not in stats.reasons[4]


def test_outliers_need_three_parts_and_never_take_all():
    dev = np.array([[-0.6, -0.7], [-0.6, 1.9]])
    assert not runstats.outlier_parts(dev, floor_deg=0.01, limit_sigma=5, max_deg=0.3)[0].any()
    spread = np.array([[0.0], [1.0], [2.0], [3.0]])  # no centre to trust: keep them all
    out, _ = runstats.outlier_parts(spread, floor_deg=0.01, limit_sigma=0.1, max_deg=0.0)
    assert out.sum() < len(out)


def test_two_bad_parts_of_six_do_not_hide_each_other():
    dev = np.zeros((6, 1)) + np.array([[0.01], [-0.01], [0.0], [0.02], [0.45], [0.5]])
    out, _ = runstats.outlier_parts(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.0)
    assert out.tolist() == [False, False, False, False, True, True]


def test_the_repeatability_floors_spread_and_standard_error():
    dev = np.full((6, 2), -0.1)  # six parts that agree better than any scanner measures
    stats = runstats.run_statistics(dev, floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    np.testing.assert_allclose(stats.spread_deg, 0.02)
    np.testing.assert_allclose(stats.stderr_deg, 0.02 / np.sqrt(6))
    one = runstats.run_statistics(dev[:1], floor_deg=0.02, limit_sigma=5.0, max_deg=0.3)
    np.testing.assert_allclose(one.stderr_deg, 0.02)


# --------------------------------------------------------------------------------- laws
def test_eq1_at_gain_1_is_the_papers_law_and_the_gain_and_dead_band_act():
    """target(i) = target(i-1) - gain * deadband(e(i-1)), run by run, from the first run."""
    settings = Settings(law="eq1", gain=0.5, dead_band_deg=0.05, change_threshold=0)
    offsets = [[0.7, 0.03], [0.7, 0.03], [0.9, 0.03]]
    dev, bends = loop(settings, lambda run: offsets[run], 3)
    target = np.array([60.0, 45.0])
    for run in range(3):
        e = np.where(np.abs(dev[run]) <= 0.05, 0.0, dev[run])
        target = target - 0.5 * e
        np.testing.assert_allclose(bends[run + 1], target / (1 - SPRINGBACK), atol=1e-9)
    assert bends[1][1] == bends[0][1]  # inside the band: the die angle kept exactly


def test_gain_1_corrects_a_constant_offset_in_one_run_for_every_law():
    for law in control.LAWS:
        dev, _ = loop(Settings(law=law), lambda run: [0.75, 0.6], 4)
        np.testing.assert_allclose(dev[0], [-0.75, -0.6])
        np.testing.assert_allclose(dev[1:], 0.0, atol=1e-9), law


def test_the_double_ewma_follows_a_drift_that_eq1_lags():
    drift = lambda run: [0.7 + 0.03 * run, 0.5 + 0.03 * run]  # noqa: E731
    eq1, _ = loop(Settings(law="eq1", change_threshold=0), drift, 8)
    dewma, _ = loop(Settings(law="dewma", change_threshold=0), drift, 8)
    np.testing.assert_allclose(eq1[2:], -0.03, atol=1e-9)  # a pure integrator lags one run
    np.testing.assert_allclose(dewma[3:], 0.0, atol=1e-9)  # the drift is learnt and cancelled


def test_a_jump_is_detected_and_corrected_in_one_run_and_the_drift_kept():
    def offsets(run):
        return [0.7 + 0.03 * run + (0.2 if run >= 6 else 0.0)] * 2

    dev, bends = loop(Settings(law="dewma", level_gain=0.3), offsets, 10)
    assert np.all(np.abs(dev[6]) > 0.15)  # the run the batch changed
    np.testing.assert_allclose(dev[7:], 0.0, atol=1e-6)  # one run later: corrected, drift kept
    du = np.diff(bends, axis=0)[1:, 0]  # no oscillation: the steps keep their sign
    assert np.all(du[np.abs(du) > 1e-9] > 0)


def test_the_kalman_law_cancels_a_linear_drift_and_a_fading_one_that_the_dewma_overshoots():
    # die wear 0.03 deg per run and a warm-up that adds 0.02 deg per run at first, fading by
    # exp(-1/2) a run (the kalman default's time constant): arithmetic, not the filter's code
    def offsets(run):
        warm = 0.02 * (1 - np.exp(-run / 2.0)) / (1 - np.exp(-1 / 2.0))
        return [0.7 + 0.03 * run + warm, 0.5 + 0.03 * run + warm]

    kalman, _ = loop(Settings(law="kalman", change_threshold=0), offsets, 12)
    dewma, _ = loop(Settings(law="dewma", change_threshold=0), offsets, 12)
    linear, _ = loop(Settings(law="kalman", change_threshold=0), lambda r: [0.7 + 0.03 * r] * 2, 12)
    assert np.abs(linear[6:]).max() < 0.003  # wear alone: learnt and cancelled
    assert np.abs(kalman[9:]).max() < 0.003  # wear and warm-up told apart
    assert np.abs(dewma[3:6]).max() > 0.015  # the double EWMA learns the early drift, overshoots
    assert np.sqrt(np.mean(kalman[3:] ** 2)) < 0.3 * np.sqrt(np.mean(dewma[3:] ** 2))


def test_the_kalman_law_weighs_a_run_by_its_standard_error():
    settings = Settings(law="kalman")
    state = control.update(State.initial(2), np.zeros(2), np.full(2, 0.01), settings).state
    assert np.all(state.cov[:, 0, 0] > 0) and state.fresh.tolist() == [1, 1]
    # the same innovation, one bend measured sure, the other unsure: the sure one moves more
    after = control.update(state, np.full(2, 0.02), np.array([0.005, 0.05]), settings)
    moved = control.predicted_offset(after.state, "kalman")
    assert moved[0] > moved[1] > 0 and after.weight[0] > after.weight[1]
    # a bend not measured keeps its prediction and grows its uncertainty
    missed = control.update(state, np.array([0.0, np.nan]), np.full(2, 0.01), settings).state
    assert missed.cov[1, 0, 0] > state.cov[1, 0, 0] and missed.fresh[1] == 1


def test_the_kalman_law_corrects_a_jump_in_one_run_and_keeps_the_drift():
    def offsets(run):
        return [0.7 + 0.03 * run + (0.2 if run >= 6 else 0.0)] * 2

    dev, bends = loop(Settings(law="kalman"), offsets, 10)
    assert np.all(np.abs(dev[6]) > 0.15)
    assert np.abs(dev[7:]).max() < 0.005
    du = np.diff(bends, axis=0)[1:, 0]
    assert np.all(du[np.abs(du) > 1e-9] > 0)


def test_significance_weight_and_gains():
    w = control.significance_weight(np.array([0.0, 0.01, 0.1]), np.array([0.01, 0.01, 0.01]))
    np.testing.assert_allclose(w, [0.0, 0.5, 100 / 101])
    level, drift = control.gains(np.array([0, 1, 2, 3, 20]), Settings(law="dewma"))
    np.testing.assert_allclose(level, [1, 1, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(drift, [0, 1, 0.5, 1 / 3, 0.1])
    level, drift = control.gains(np.array([0, 1, 5]), Settings(law="ewma", level_gain=0.3))
    np.testing.assert_allclose(level, [1, 0.5, 0.3])
    assert not drift.any()


def test_the_state_round_trips_through_json():
    state = State(
        np.array([0.1, -0.2]),
        np.array([0.03, 0.0]),
        np.array([1.0, 0.0]),
        np.array([0.0, 2.5]),
        np.array([3, 1]),
        4,
        Batch(81.0, 470.0, 0.8, (1.0, 5.0, 0.01), 2),
    )
    state.warmup_deg = np.array([0.01, -0.002])
    state.cov[:] = [[4e-4, 1e-5, 2e-5], [1e-5, 9e-6, -1e-6], [2e-5, -1e-6, 4e-6]]
    again = State.from_json(state.to_json(), 2)
    for key in ("level_deg", "drift_deg", "cusum_up", "cusum_down", "fresh", "warmup_deg"):
        np.testing.assert_allclose(getattr(again, key), getattr(state, key))
    np.testing.assert_allclose(again.cov, state.cov)
    assert again.batch == state.batch and again.runs_measured == 4
    # a state of the daemon before the kalman law: no warm-up, no covariance; the kalman law
    # then starts its covariance from the prior around the estimate
    old = {k: v for k, v in state.to_json().items() if k not in ("warmup_deg", "covariance")}
    restored = State.from_json(old, 2)
    assert not restored.warmup.any() and not restored.cov.any()
    step = control.update(restored, restored.level_deg + 0.01, np.full(2, 0.01), Settings("kalman"))
    assert np.all(step.state.cov[:, 0, 0] > 0) and np.all(np.isfinite(step.state.level_deg))


def test_a_bend_beyond_the_validity_goes_to_the_bound_and_is_measured_on():
    """89.5 deg needs u = 91.3 beyond 90: clipped to 90 (not frozen), the residual says by how
    much; the measured offset keeps moving the target, nothing winds up."""
    inverse = linear_inverse()
    first = control.first_step(np.array([60.0, 89.5]), inverse)
    np.testing.assert_allclose(first.bend_deg, [60 / 0.98, 90.0])
    assert first.inside.tolist() == [True, False] and "uses the bound" in first.alarms[0]
    assert first.residual_deg[1] == pytest.approx(90 * 0.98 - 89.5)
    held = control.program_step(
        np.array([60.0, 89.5]),
        lambda t: (
            np.array([61.0, np.nan]),
            np.array([0.0, np.nan]),
            np.array([True, False]),
            [None, "edge_radius_mm outside"],
        ),
        fallback_deg=np.array([61.2, 88.0]),
        run=3,
    )
    assert held.bend_deg[1] == 88.0 and "cannot answer" in held.alarms[0]


# ------------------------------------------------------------------------ change detector
def test_cusum_calls_a_large_shift_at_once_and_noise_rarely():
    up, down, changed = cusum_step(
        np.zeros(3), np.zeros(3), np.array([6.0, -6.0, 1.0]), threshold=4.0
    )
    assert changed.tolist() == [True, True, False] and up[2] == pytest.approx(0.5)
    rng = np.random.default_rng(0)
    up = down = np.zeros(2000)
    alarms = 0
    for _ in range(100):
        up, down, changed = cusum_step(up, down, rng.normal(size=2000), threshold=4.0)
        alarms += int(changed.sum())
    assert alarms / (2000 * 100) < 1 / 100  # the false alarm rate of h = 4 is about 1/170
    off = cusum_step(np.zeros(1), np.zeros(1), np.array([50.0]), threshold=0.0)
    assert not off[2].any()


# ------------------------------------------------------------------------- identification
def test_identification_recovers_a_batch_from_bends_of_different_shapes():
    """A linear springback law with different sensitivities per bend (radius, axis): E, K and
    the machine offset come back from one noise-free run."""
    sens_e = np.array([-0.010, -0.020, -0.006, -0.030])  # deg per GPa per bend
    sens_k = np.array([0.002, 0.005, 0.001, 0.004])  # deg per MPa

    def forward(u, e, k):
        return u - 1.0 - sens_e * (e - 88.0) - sens_k * (k - 441.0)

    u = np.array([61.2, 76.9, 46.0, 31.7])
    true = (81.0, 470.0, 0.8)
    measured = forward(u, true[0], true[1]) - true[2]
    nominal = Batch(88.0, 441.0)
    sd = prior_sd(nominal, first=True)
    est = identify(
        u,
        measured,
        np.full(4, 1e-4),
        np.zeros(4),
        forward,
        prior=nominal,
        sd=sd,
        bounds=((80.0, 130.0), (380.0, 500.0)),
    )
    assert est.youngs_modulus_gpa == pytest.approx(81.0, abs=0.5)
    assert est.swift_k_mpa == pytest.approx(470.0, abs=3.0)
    assert est.machine_offset_deg == pytest.approx(0.8, abs=0.02)
    np.testing.assert_allclose(
        forward(u, est.youngs_modulus_gpa, est.swift_k_mpa) - est.machine_offset_deg,
        measured,
        atol=0.01,
    )
    clipped = identify(
        u,
        forward(u, 60.0, 441.0),
        np.full(4, 1e-4),
        np.zeros(4),
        forward,
        prior=nominal,
        sd=sd * 100,
        bounds=((80.0, 130.0), (380.0, 500.0)),
    )
    assert clipped.youngs_modulus_gpa == 80.0 and clipped.clipped == ("youngs_modulus_gpa",)


# ------------------------------------------------------------------------------ tolerances
def test_verdicts_name_the_failing_element():
    design = load_design(SPATIAL)
    tol = tolerances(design)
    assert tol.angle_deg.tolist() == [0.1] * 4 and set(tol.length_mm) == {0.2}
    measured = [dict(e) for e in design.elements]
    measured[1]["angle_deg"] += 0.08  # in
    measured[3]["angle_deg"] -= 0.14  # out
    measured[4]["length_mm"] += 0.3  # out
    v = part_verdict(measured, design, tol)
    assert not v.ok and v.failures == [
        "BOP 2 -0.140 deg (tolerance +-0.1)",
        "straight 4 +0.300 mm (tolerance +-0.2)",
    ]
    assert v.to_json()["in_tolerance"] is False and "OUT" in v.text
    wide = tolerances(design, angle_deg=0.2, length_mm=0.5)
    assert part_verdict(measured, design, wide).ok
    assert verdict(np.array([0.05, -0.1, 0.0]), np.array([]), tolerances(load_design(PAPER))).ok


def test_the_batch_is_estimated_and_shown_also_when_the_targets_do_not_use_it():
    """identify_batch off: the first run's estimate is in the state (shown), the targets stay
    the nominal model's; on: the targets use it."""
    reference = np.array([60.0, 45.0])
    model = MaterialModel()
    first = control.first_step(reference, model.inverse)
    last = LastProgram(first.target_deg, first.bend_deg, first.residual_deg, State.initial(2))
    bent = model.forward(first.bend_deg, {"youngs_modulus_gpa": 84.0}) - 0.3
    dev = np.tile(bent - reference, (6, 1))
    options = dict(settings=Settings(), outliers=Outliers(), model=model, run=0)
    shown = close_run(dev, reference, last, identify_batch=False, **options)
    used = close_run(dev, reference, last, identify_batch=True, **options)
    assert shown.state.batch is None and shown.state.estimate is not None
    assert used.state.batch == used.state.estimate == used.identified
    assert "shown only" in shown.events[0] and "shown only" not in used.events[0]
    for closed in (shown, used):  # either way the first correction is a full one
        angle = model.forward(closed.step.bend_deg, {"youngs_modulus_gpa": 84.0}) - 0.3
        np.testing.assert_allclose(angle, reference, atol=1e-3)


class MaterialModel(LinearModel):
    """A springback fraction that falls with E: f = 0.02 * 88 / E."""

    def forward(self, bend_deg, material=None):
        e = (material or {}).get("youngs_modulus_gpa", 88.0)
        return np.asarray(bend_deg, float) * (1 - SPRINGBACK * 88.0 / e)

    def inverse(self, target_deg, material=None):
        e = (material or {}).get("youngs_modulus_gpa", 88.0)
        u = np.asarray(target_deg, float) / (1 - SPRINGBACK * 88.0 / e)
        return u, np.zeros_like(u), np.ones(u.shape, bool), [None] * len(u)

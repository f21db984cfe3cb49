"""The change detector against analytic cases: white and serially correlated residuals, a step (its
change point and size), one outlier, a stretch that passes, a scattered stretch, the estimate
converging, every pair gated out, and a slow drift."""
import numpy as np
import pytest

from radar_lidar_calib.change import (ChangeConfig, ChangeDetector, DRIFT_FLOOR, long_run_factor, trend_statistic,
                                      window_glr)
from radar_lidar_calib.statistics import Fit

SCALE = np.array([0.04, 0.03, np.radians(0.08)])  # m, m, rad: a street's per-pair scatter
FIT = Fit(np.array([0.9, 0.3, np.radians(-2.0), 0.0]), SCALE, np.ones(1))
WHITE = ChangeConfig(long_run=1.0)  # residuals believed independent
NEVER = ChangeConfig(long_run=1.0, threshold=1e9)  # to see the long-run variance the pairs give


def _row(xyz, speed=10.0):
    """A pair driving straight at ``speed`` m/s (compensated with the fit's 0 s, so the motion moves
    no prediction): its registration is the prediction plus ``xyz``."""
    x, y, yaw = FIT.theta[:3] + xyz
    return np.array([x, y, yaw, speed, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def _run(residuals, accepted=None, config=ChangeConfig()):
    """Every alarm (pair index, Change) of a stream of residuals (n, 3), in scatters."""
    det, alarms = ChangeDetector(config), []
    for i, z in enumerate(residuals):
        ok = True if accepted is None else bool(accepted[i])
        change = det.update(float(i) * 0.25, _row(z * SCALE), FIT, ok)
        if change is not None:
            alarms.append((i, change))
    return alarms, det


def _ar1(n, rho, seed):
    e = np.random.default_rng(seed).standard_normal((n, 3))
    z = np.empty_like(e)
    z[0] = e[0]
    for i in range(1, n):
        z[i] = rho * z[i - 1] + np.sqrt(1 - rho * rho) * e[i]
    return z


def test_the_windowed_glr_is_the_likelihood_ratio_of_a_step_at_its_change_point():
    z = np.zeros((30, 3))
    z[20:, 0] = 2.0  # a clean step of 2 at 20: (10 * 2)^2 / 10 = 40, found at 20
    T, k = window_glr(z, np.ones(3))
    assert T[0] == pytest.approx(40.0) and k[0] == 20 and T[1] == 0.0
    T, _ = window_glr(z, np.full(3, 4.0))  # a long-run variance of 4 counts it a quarter
    assert T[0] == pytest.approx(10.0)
    scattered = np.zeros((30, 3))
    scattered[18:, 0] = np.tile([8.0, -4.0], 6)  # a mean of 2, scattered by 6: studentised away
    T, _ = window_glr(scattered, np.ones(3))
    assert T[0] < 20.0  # (a step of 2 there, clean, gives 48; what is left is its last pair alone)


def test_the_trend_statistic_is_the_slope_squared_over_its_variance():
    t = np.arange(400) * 0.25
    rng = np.random.default_rng(5)
    noise = rng.standard_normal((400, 3))
    z = noise.copy()
    z[:, 2] += 0.02 * t  # 0.02 scatters a second on yaw
    D, b = trend_statistic(t, z, np.full(3, 4.0))
    sxx = ((t - t.mean()) ** 2).sum()
    assert b[2] == pytest.approx(0.02, abs=0.005) and abs(b[0]) < 0.005
    e = z[:, 2] - z[:, 2].mean() - b[2] * (t - t.mean())
    assert D[2] == pytest.approx(b[2] ** 2 * sxx / (4.0 * (e @ e / 398)))
    assert D[0] < 10.0 and D[1] < 10.0  # no trend: chi-square over 4
    clean = np.zeros((400, 3))
    clean[:, 0] = 0.01 * t  # a line without scatter: its variance is the floor's
    D, b = trend_statistic(t, clean, np.ones(3))
    assert b[0] == pytest.approx(0.01) and D[0] == pytest.approx(0.01 ** 2 * sxx / DRIFT_FLOOR)


def test_a_drift_the_step_test_misses_is_found_with_its_rate():
    """Yaw creeping 0.004 scatters a pair (the scatter widened by the ramp: the pairs scatter by half
    of it about the line): the drift test alarms before the residuals reach a step the GLR finds."""
    z = 0.5 * np.random.default_rng(6).standard_normal((1000, 3))
    z[:, 2] += 0.004 * np.arange(1000)
    alarms, _ = _run(z)
    i, change = alarms[0]
    assert change.axis == "yaw" and change.rate and 0.004 * i < 1.9  # before 1.9 scatters: the GLR's reach
    assert change.rate[2] == pytest.approx(0.016 * SCALE[2], rel=0.25)  # rad/s: 0.004 scatters a pair, 4 a second
    assert abs(change.rate[0]) < 0.25 * 0.016 * SCALE[0]
    assert _run(0.5 * np.random.default_rng(6).standard_normal((3000, 3)))[0] == []  # no trend, no alarm


def test_white_residuals_never_alarm_and_their_long_run_factor_is_one():
    z = np.random.default_rng(0).standard_normal((6000, 3))
    alarms, det = _run(z)
    assert alarms == [] and 0.0 <= det.level() < 1.0 and det.peak.max() < ChangeConfig().threshold
    assert np.allclose(_run(z, config=NEVER)[1].factor, 1.0, atol=0.15)
    assert np.allclose(long_run_factor(z, 20, 9.0), 1.0, atol=0.15)


def test_serially_correlated_residuals_count_with_their_long_run_variance():
    z = _ar1(4000, 0.6, 1)  # AR(1) with 0.6: a long-run variance of (1 + 0.6) / (1 - 0.6) = 4
    assert np.allclose(long_run_factor(z, 20, 9.0), 4.0, rtol=0.25)
    assert np.allclose(_run(z, config=NEVER)[1].factor, 4.0, rtol=0.25)  # the running estimate: the same
    assert _run(z)[0] == []
    assert np.all(ChangeDetector().factor == ChangeConfig().long_run)  # the least believed, by default


def test_a_step_is_found_soon_with_its_change_point_and_size():
    z = np.random.default_rng(2).standard_normal((400, 3))
    z[250:, 1] += 1.5  # y moves by 1.5 scatters (4.5 cm) from pair 250 on
    alarms, _ = _run(z, config=WHITE)
    i, change = alarms[0]  # (then the detector starts again, against the same old fit here)
    assert change.axis == "y" and 250 <= i <= 250 + 2 * WHITE.threshold / 1.5 ** 2
    assert abs(change.start - 250 * 0.25) <= 1.0 and change.step[1] == pytest.approx(0.045, abs=0.02)
    assert abs(change.step[0]) < 0.03 and change.pairs == pytest.approx(i - 250, abs=4)


def test_a_step_with_the_assumed_serial_correlation_takes_longer():
    z = _ar1(400, 0.8, 3)  # a long-run variance of 9, as assumed
    z[250:, 2] += 3.0  # yaw by three scatters (0.24 deg): T grows by about 9 / 9 a pair
    alarms, _ = _run(z)
    i, change = alarms[0]
    assert change.axis == "yaw" and 255 <= i <= 250 + 3 * ChangeConfig().threshold
    assert abs(change.start - 250 * 0.25) <= 2.0


def test_one_outlier_and_a_stretch_that_passes_do_not_alarm_but_the_same_kept_does():
    z = np.random.default_rng(3).standard_normal((600, 3))
    z[200, 0] = 100.0  # one wild pair: it counts as the clip
    passing = z.copy()
    passing[400:412, 2] += 3.0  # three seconds of a scene that biases yaw, then gone
    assert _run(passing)[0] == []
    kept = z.copy()
    kept[400:, 2] += 3.0  # the same bias, kept: a change
    alarms, _ = _run(kept)
    assert [c.axis for _, c in alarms][:1] == ["yaw"] and alarms[0][0] < 440


def test_a_scattered_stretch_counts_for_less_than_a_step():
    rng = np.random.default_rng(4)
    z = rng.standard_normal((400, 3))
    turn = z.copy()
    turn[200:212, 0] = 5.0 + 4.0 * rng.standard_normal(12)  # a turn: biased and scattered
    assert _run(turn)[0] == []
    step = z.copy()
    step[200:212, 0] += 5.0  # the same bias, clean
    assert _run(step)[0][0][1].axis == "x"


def test_nothing_is_tested_before_the_start_pairs():
    z = np.zeros((200, 3))
    z[:39, 0] = 10.0  # the estimate still being found
    assert _run(z)[0] == []


def test_the_estimate_converging_is_not_a_change():
    z = np.random.default_rng(5).standard_normal((400, 3))
    det = ChangeDetector(ChangeConfig())
    for i in range(400):  # the fit moves towards the pairs by 0.3 scatters over 100 s
        theta = FIT.theta + [0.3 * SCALE[0] * (1.0 - i / 400.0), 0.0, 0.0, 0.0]
        fit = Fit(theta, SCALE, np.ones(1))
        assert det.update(i * 0.25, _row(z[i] * SCALE), fit, True) is None
    assert det.level() < 1.0


def test_every_pair_gated_out_alarms_as_a_change_too_large_for_the_search():
    z = np.random.default_rng(4).standard_normal((300, 3))
    accepted = np.ones(300, bool)
    accepted[120:123] = False  # a few gated out: not a change
    accepted[200:] = False  # a new bracket: nothing lands in the gate any more ...
    z[120:123, 0] += 40.0
    moved = z.copy()
    moved[200:, 0] += 40.0  # ... as the radar moved 1.6 m
    alarms, _ = _run(moved, accepted)
    i, change = alarms[0]
    assert change.axis == "rejected" and 200 < i <= 210 and change.start == pytest.approx(200 * 0.25)
    assert _run(z, accepted)[0] == []  # every pair scored low, but where the reference puts them: a poor scene


def test_a_re_mount_soon_after_testing_starts_alarms_within_ten_pairs():
    """Tested for only 30 pairs, then every pair gated out far from the estimate: the share the
    CUSUM tests against is the one before that run (the 5 % floor), not one the run's own pairs
    raise, so each adds log(0.525 / 0.05) and 9 of them pass 20 nats."""
    z = np.random.default_rng(8).standard_normal((120, 3))
    accepted = np.ones(120, bool)
    accepted[70:] = False  # testing starts at pair 40 (start_pairs); the radar re-mounted at 70
    z[70:, 0] += 40.0
    alarms, _ = _run(z, accepted)
    i, change = alarms[0]
    assert change.axis == "rejected" and 70 < i <= 80 and change.start == pytest.approx(70 * 0.25)


def test_a_feature_poor_road_rejecting_a_third_does_not_alarm():
    z = np.random.default_rng(6).standard_normal((600, 3))
    accepted = np.random.default_rng(7).random(600) > 0.33  # a steady share gated out or scored low
    alarms, det = _run(z, accepted)
    assert alarms == [] and det.peak_rejected < ChangeConfig().rejected_threshold


def test_the_reference_is_held_while_a_change_builds():
    z = np.random.default_rng(5).standard_normal((300, 3))
    det = ChangeDetector(ChangeConfig())
    moving = [Fit(FIT.theta + [1e-6 * k, 0, 0, 0], SCALE, np.ones(1)) for k in range(300)]  # converging
    held, levels = [], []
    for i in range(300):
        change = det.update(i * 0.25, _row(z[i] * SCALE + ([0.0, 0.12, 0.0] if i >= 200 else 0.0)), moving[i], True)
        if change is not None:
            break
        held.append(det.reference is not moving[i])
        levels.append(det.level())
    assert change is not None and change.axis == "y" and np.mean(held[40:200]) < 0.2 and held[-1]
    assert max(levels[:200]) < 1.0 and levels[-1] > ChangeConfig().hold


def test_parameters_name_the_settings():
    c = ChangeConfig.from_params({"change.threshold": 30, "change.start_pairs": 10, "change.window": 80})
    assert (c.threshold, c.start_pairs, c.window, c.clip) == (30.0, 10, 80, ChangeConfig().clip)
    assert isinstance(c.window, int) and isinstance(c.threshold, float)


def test_pairs_standing_still_are_not_tested():
    """A vehicle standing still registers one scene again and again: one measurement, however many
    pairs. Its pairs are not tested; the same step while driving is an alarm."""
    rng = np.random.default_rng(9)
    det = ChangeDetector(ChangeConfig())
    for i in range(60):
        assert det.update(i * 0.25, _row(rng.standard_normal(3) * SCALE), FIT, True) is None
    for i in range(60, 160):  # 25 s at a red light, its scene 2 scatters off along the track
        assert det.update(i * 0.25, _row(np.array([2.0, 0.0, 0.0]) * SCALE, speed=0.1), FIT, True) is None
    assert det.statistic.max() < 5.0
    alarms = [det.update(i * 0.25, _row(np.array([2.0, 0.0, 0.0]) * SCALE), FIT, True) for i in range(160, 260)]
    assert any(a is not None and a.axis == "x" for a in alarms)

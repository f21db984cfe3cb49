"""The change detector against analytic cases: white residuals, a step, one outlier, a difficult
stretch that passes, and every pair gated out."""
import numpy as np
import pytest

from radar_lidar_calib.change import ChangeConfig, ChangeDetector, long_run_factor
from radar_lidar_calib.statistics import Fit

SCALE = np.array([0.04, 0.03, np.radians(0.08)])  # m, m, rad: a street's per-pair scatter
FIT = Fit(np.array([0.9, 0.3, np.radians(-2.0), 0.0]), SCALE, np.ones(1))


def _row(xyz):
    """A pair at rest (no twist, compensated with 0 s): its registration is the prediction plus ``xyz``."""
    x, y, yaw = FIT.theta[:3] + xyz
    return np.array([x, y, yaw, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def _run(residuals, accepted=None, config=ChangeConfig()):
    """Every alarm (pair index, Change) of a stream of residuals (n, 3), in scatters."""
    det, alarms = ChangeDetector(config), []
    for i, z in enumerate(residuals):
        ok = True if accepted is None else bool(accepted[i])
        change = det.update(float(i) * 0.25, _row(z * SCALE), FIT, ok)
        if change is not None:
            alarms.append((i, change))
    return alarms, det


def test_white_residuals_never_alarm_and_their_long_run_factor_is_one():
    z = np.random.default_rng(0).standard_normal((20000, 3))
    alarms, det = _run(z)
    assert alarms == [] and np.allclose(det.factor, 1.0, atol=0.15)
    assert np.allclose(long_run_factor(z, 20, 9.0), 1.0, atol=0.15)


def test_serially_correlated_residuals_count_with_their_long_run_variance():
    e = np.random.default_rng(1).standard_normal((4000, 3))
    z = np.empty_like(e)
    z[0] = e[0]
    for i in range(1, len(e)):  # AR(1) with 0.6: a long-run variance of (1 + 0.6) / (1 - 0.6) = 4
        z[i] = 0.6 * z[i - 1] + np.sqrt(1 - 0.36) * e[i]
    assert np.allclose(long_run_factor(z, 20, 9.0), 4.0, rtol=0.25)
    assert _run(z)[0] == []


def test_a_step_is_found_soon_with_its_change_point_and_size():
    z = np.random.default_rng(2).standard_normal((400, 3))
    z[250:, 1] += 3.0  # y moves by three scatters (9 cm) from pair 250 on
    alarms, _ = _run(z)
    i, change = alarms[0]  # (then the detector starts again, against the same old fit here)
    c = ChangeConfig()
    assert change.axis == "y" and 250 <= i <= 250 + c.threshold / (3.0 - c.drift) + 4
    assert abs(change.start - 250 * 0.25) <= 1.0 and change.step[1] == pytest.approx(0.09, abs=0.035)
    assert abs(change.step[0]) < 0.04 and change.pairs == pytest.approx(i - 250, abs=4)


def test_one_outlier_and_a_difficult_stretch_that_passes_do_not_alarm():
    z = np.random.default_rng(3).standard_normal((600, 3))
    z[200, 0] = 100.0  # one wild pair: it counts as the clip
    z[400:408, 2] += 1.5  # two seconds of a scene that biases yaw, then gone
    assert _run(z)[0] == []


def test_nothing_is_tested_before_the_start_pairs():
    z = np.zeros((200, 3))
    z[:39, 0] = 10.0  # the estimate still being found
    assert _run(z)[0] == []


def test_every_pair_gated_out_alarms_as_a_change_too_large_for_the_search():
    z = np.random.default_rng(4).standard_normal((300, 3))
    accepted = np.ones(300, bool)
    accepted[120:123] = False  # a few gated out: not a change
    accepted[200:] = False  # a new bracket: nothing lands in the gate any more
    alarms, _ = _run(z, accepted)
    i, change = alarms[0]
    assert change.axis == "rejected" and 200 < i <= 210 and change.start == pytest.approx(200 * 0.25)


def test_the_reference_is_held_while_a_change_builds():
    z = np.random.default_rng(5).standard_normal((300, 3))
    det = ChangeDetector(ChangeConfig())
    moving = [Fit(FIT.theta + [1e-6 * k, 0, 0, 0], SCALE, np.ones(1)) for k in range(300)]  # converging
    held = []
    for i in range(300):
        change = det.update(i * 0.25, _row(z[i] * SCALE + ([0.0, 0.12, 0.0] if i >= 200 else 0.0)), moving[i], True)
        if change is not None:
            break
        held.append(det.reference is not moving[i])
    assert change is not None and change.axis == "y" and np.mean(held[40:200]) < 0.2 and held[-1]


def test_parameters_name_the_settings():
    c = ChangeConfig.from_params({"change.threshold": 30, "change.start_pairs": 10})
    assert (c.threshold, c.start_pairs, c.drift) == (30.0, 10, ChangeConfig().drift)

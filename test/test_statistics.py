"""Running statistics of per-pair estimates: robust, circular, gated, converging by the documented rule."""
import numpy as np
import pytest

from radar_lidar_calib.statistics import (Measurement, RunningStatistics, StatisticsConfig, circular_mean,
                                          circular_median)


def _feed(stats, xs, ys, yaws, scores=None):
    scores = np.ones(len(xs)) if scores is None else scores
    return [stats.add(Measurement(float(i), x, y, t, s)) for i, (x, y, t, s) in enumerate(zip(xs, ys, yaws, scores))]


def test_yaw_statistics_are_circular_around_the_backwards_lidar():
    yaws = np.radians([179.0, -179.0, 178.5, -178.5, 180.0])  # MulRan: about 180 deg
    assert abs(np.degrees(circular_mean(yaws)) % 360 - 180) < 0.5
    assert abs(np.degrees(circular_median(yaws)) % 360 - 180) < 1.0
    stats = RunningStatistics()
    _feed(stats, np.zeros(5), np.zeros(5), yaws)
    s = stats.summary()
    assert s["std"][2] < np.radians(1.5)  # not ~ 180 deg, as a linear std of these angles would be


def test_robust_estimate_gating_and_counts():
    rng = np.random.default_rng(0)
    n = 60
    truth = np.array([0.2, 0.02, np.radians(-178.77)])
    xs, ys = truth[0] + rng.normal(0, 0.1, n), truth[1] + rng.normal(0, 0.1, n)
    yaws = truth[2] + rng.normal(0, np.radians(0.3), n)
    xs[::10] += 5.0  # wrong registrations
    scores = np.full(n, 0.5)
    scores[5] = 0.01  # a pair that found nothing
    stats = RunningStatistics(StatisticsConfig(min_score=0.1))
    ms = _feed(stats, xs, ys, yaws, scores)
    s = stats.summary()
    assert not ms[5].accepted and "score" in ms[5].reason
    assert sum(not m.accepted and "gate" in m.reason for m in ms) == 5  # the outliers after the first
    assert s["pairs_total"] == n and s["pairs_used"] + s["pairs_rejected"] == n
    est = np.array(s["estimate"])
    assert abs(est[0] - truth[0]) < 0.06 and abs(est[1] - truth[1]) < 0.06
    assert abs(np.degrees(est[2] - truth[2])) < 0.2
    # one outlier came before the gate: the robust fit's standard errors are near the inliers' own
    iid = np.array([0.1, 0.1, np.radians(0.3)]) / np.sqrt(s["pairs_used"])
    assert np.all((np.array(s["standard_error"]) > 0.8 * iid) & (np.array(s["standard_error"]) < 1.6 * iid))
    cov = np.array(s["covariance"])
    assert np.allclose(cov, cov.T) and np.allclose(np.sqrt(np.diag(cov)), s["standard_error"], rtol=0.05)


def test_convergence_rule():
    rng = np.random.default_rng(1)
    stats = RunningStatistics()
    xs = 0.5 + rng.normal(0, 0.05, 200)
    ys = -0.3 + rng.normal(0, 0.05, 200)
    yaws = 0.1 + rng.normal(0, np.radians(0.2), 200)
    flags = []
    for i in range(200):
        stats.add(Measurement(float(i), xs[i], ys[i], yaws[i], 1.0))
        flags.append(stats.summary()["converged"])
    assert not any(flags[:19])  # fewer than min_pairs
    assert flags[-1]  # se 0.05 / sqrt(200) = 3.5 mm, well inside 2 cm; stable over the last 10
    noisy = RunningStatistics()
    _feed(noisy, rng.normal(0, 1.0, 30), rng.normal(0, 1.0, 30), np.zeros(30))
    assert not noisy.summary()["converged"]  # se 0.18 m > 2 cm


def test_nothing_yet_and_bad_values():
    stats = RunningStatistics()
    s = stats.summary()
    assert s["pairs_used"] == 0 and not s["converged"] and np.isnan(s["estimate"]).all()
    m = stats.add(Measurement(0.0, float("nan"), 0.0, 0.0, 1.0))
    assert not m.accepted and m.reason == "not finite"
    assert m.to_dict()["accepted"] is False


def _summed_distance(c, angles):
    return np.abs((angles - c + np.pi) % (2 * np.pi) - np.pi).sum()


@pytest.mark.parametrize("centre", [0.3, np.pi - 0.01, -np.pi + 0.02])  # across the +-pi seam too
def test_circular_median_minimises_the_summed_angular_distance(centre):
    rng = np.random.default_rng(1)
    angles = centre + np.concatenate([rng.normal(0, 0.01, 900), rng.uniform(-np.pi, np.pi, 100)])  # 10 % anywhere
    m = circular_median(angles)
    assert -np.pi <= m < np.pi
    grid = m + np.linspace(-0.02, 0.02, 401)  # no angle nearby does better
    assert _summed_distance(m, angles) <= min(_summed_distance(c, angles) for c in grid) + 1e-9
    assert abs((m - centre + np.pi) % (2 * np.pi) - np.pi) < 0.003


def test_running_statistics_stay_linear_in_time_and_memory():
    """Hours of pairs: the estimate after each must not build n x n temporaries (the soak's growth)."""
    import tracemalloc

    rng = np.random.default_rng(2)
    stats = RunningStatistics()
    n = 5_000  # 21 min of a 4 Hz radar
    stats.load(Measurement(float(i), 0.2 + rng.normal(0, 0.05), rng.normal(0, 0.05), -3.12 + rng.normal(0, 0.003), 1.0,
                           True) for i in range(n - 1))
    tracemalloc.start()
    try:
        stats.add(Measurement(float(n), 0.2, 0.0, -3.12, 1.0))
        stats.summary()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert stats.used == n
    assert peak < 5e6  # bytes; an n x n medoid would need 200 MB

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


def _pairs_with_motion(rng, n, speeds, yaw_rates, truth, tau, offset=0.0, noise=(0.05, 0.05, np.radians(0.1))):
    """Measurements of ``truth`` (x, y, yaw) from pairs whose radar is ``tau`` s late, compensated
    by ``offset``: each off by the LiDAR's motion over tau - offset (the model, to first order)."""
    from radar_lidar_calib.statistics import predict

    vx, wz = -np.asarray(speeds, float), np.asarray(yaw_rates, float)  # a backwards LiDAR: forward is -x
    vy = 0.02 * rng.normal(size=n)
    rows = np.column_stack([np.zeros((n, 3)), vx, vy, wz, np.full(n, offset)])
    clean = predict(np.r_[truth, tau], rows)
    meas = clean + rng.normal(size=(n, 3)) * np.asarray(noise)
    return [Measurement(float(i), *meas[i], 0.5, vx=vx[i], vy=vy[i], wz=wz[i], offset=offset) for i in range(n)]


def test_the_time_offset_is_estimated_with_the_extrinsic_where_speed_and_turns_vary():
    rng = np.random.default_rng(3)
    n, truth, tau = 150, np.array([0.2, 0.02, np.radians(-178.8)]), 0.04
    t = np.arange(n) * 0.25
    speeds = 10 + 2.5 * np.sin(t / 4)  # 7.5 .. 12.5 m/s
    rates = 0.25 * np.sin(t / 3) * (np.sin(t / 7) > 0)  # turns now and then
    ms = _pairs_with_motion(rng, n, speeds, rates, truth, tau)
    held = RunningStatistics(StatisticsConfig())  # the time offset held at 0: along-track off by v tau
    free = RunningStatistics(StatisticsConfig(estimate_time_offset=True))
    for m in ms:
        held.add(Measurement(m.stamp, m.x, m.y, m.yaw, m.score, vx=m.vx, vy=m.vy, wz=m.wz))
        free.add(m)
    h, f = held.summary(), free.summary()
    assert abs(h["estimate"][0] - truth[0] - 10 * tau) < 0.05  # 0.4 m off, and confidently so:
    assert h["standard_error"][0] < 0.02
    assert f["time_offset_observable"] and abs(f["time_offset"] - tau) < 0.005
    assert abs(f["estimate"][0] - truth[0]) < 0.03 and abs(f["estimate"][1] - truth[1]) < 0.03
    assert abs(f["time_offset"] - tau) < 3 * f["time_offset_std"] and f["time_offset_std"] < 0.005
    cov = np.array(f["covariance_with_time_offset"])
    assert np.allclose(cov, cov.T) and np.allclose(np.array(f["covariance"]), cov[:3, :3])
    assert cov[0, 3] < 0  # a later offset means the radar sat further back: x = x_i - 10 (tau - offset)
    assert f["converged"] and not f["advice"]
    # compensated with the estimate, the pairs carry what is left; the estimate stays
    again = RunningStatistics(StatisticsConfig(estimate_time_offset=True))
    for m in _pairs_with_motion(np.random.default_rng(3), n, speeds, rates, truth, tau, offset=0.035):
        again.add(m)
    assert abs(again.summary()["time_offset"] - tau) < 0.005


def test_a_straight_drive_at_one_speed_cannot_tell_the_offset_and_says_so():
    rng = np.random.default_rng(4)
    n, truth, tau = 150, np.array([0.2, 0.02, np.radians(-178.8)]), 0.04
    ms = _pairs_with_motion(rng, n, np.full(n, 10.0) + 0.05 * rng.normal(size=n), np.zeros(n), truth, tau)
    stats = RunningStatistics(StatisticsConfig(estimate_time_offset=True, time_offset_window=0.1))
    for m in ms:
        stats.add(m)
    s = stats.summary()
    err = s["estimate"][0] - truth[0]
    assert abs(err - 10 * tau) < 0.05  # the data put x 0.4 m along the track ...
    assert not s["time_offset_observable"] and s["time_offset"] == 0.0 and s["time_offset_std"] == pytest.approx(0.1)
    assert s["standard_error"][0] > abs(err)  # ... and the covariance says the along-track axis is unknown
    assert s["standard_error"][1] < 0.02 and not s["converged"]
    assert "vary the speed, or turn" in s["advice"]


def test_a_time_offset_outside_its_window_is_reported_not_clamped():
    rng = np.random.default_rng(5)
    n, truth, tau = 150, np.array([0.9, 0.25, np.radians(-3.0)]), 0.3
    t = np.arange(n) * 0.25
    ms = _pairs_with_motion(rng, n, -(8 + 4 * np.sin(t / 3)), 0.2 * np.sin(t / 2), truth, tau)  # a forward LiDAR
    stats = RunningStatistics(StatisticsConfig(estimate_time_offset=True, time_offset_window=0.1, gate=(5, 5, 1)))
    for m in ms:
        stats.add(m)
    s = stats.summary()
    assert s["time_offset"] > 0.2 and not s["time_offset_in_window"] and not s["converged"]
    assert "outside calibration.time_offset" in s["advice"]

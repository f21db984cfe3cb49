"""Running statistics of per-pair estimates: robust, circular, gated, converging by the documented rule."""
import numpy as np
import pytest

from radar_lidar_calib.statistics import circular_mean, circular_median, Measurement, RunningStatistics, StatisticsConfig


def _nan_free(d):
    """``d`` through JSON with nan as null: nan == nan, for comparing summaries."""
    import json

    return json.loads(json.dumps(d).replace("NaN", "null"))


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


def test_the_measurements_kept_are_rows_not_objects():
    """Every measurement is kept for the statistics, the state file and the result, but as an
    array row: 2 000 more pairs hold under 400 bytes each, the arrays' room to grow included (a
    Python object per pair held 540 more and fragmented the heap of a node running for hours); what
    comes back is what went in, the reasons of the rejected ones included."""
    import tracemalloc

    rng = np.random.default_rng(3)
    stats = RunningStatistics(StatisticsConfig(min_score=0.1))

    def pair(i):
        return Measurement(0.25 * i, 0.2 + rng.normal(0, 0.01), rng.normal(0, 0.01), -3.12 + rng.normal(0, 0.001),
                           0.05 if i % 7 == 3 else 0.5, vx=1.0, vy=0.0, wz=0.01, offset=0.002)

    given = [stats.add(pair(i)) for i in range(200)]
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for i in range(200, 2200):
            stats.add(pair(i))
        held = (tracemalloc.get_traced_memory()[0] - before) / 2000
    finally:
        tracemalloc.stop()
    assert held < 400, held  # bytes per measurement: 136 in the two arrays, up to twice that with their room
    back = stats.measurements[:200]
    assert [m.to_dict() for m in back] == [m.to_dict() for m in given]
    assert sum("score" in m.reason for m in back) == sum(i % 7 == 3 for i in range(200)) > 0
    assert stats.total == 2200 and stats.last_stamp == 0.25 * 2199 and stats.summary()["pairs_total"] == 2200


def test_a_pair_costs_the_same_after_hours_and_a_restart_refits_where_the_node_did(monkeypatch):
    """Past ``refit_pairs`` accepted pairs the regression runs after every ``n // refit_pairs``-th:
    the fits over a long run grow with the log of n, not with n (each is O(n), so a pair costs
    O(refit_pairs) amortised; every pair refitted would cost about 0.4 s after 10 h at 4 Hz). The estimate
    and the summary are of the last fit; a state file loaded gives the same estimate, history and
    summary to the last bit."""
    import radar_lidar_calib.statistics as statistics

    rng = np.random.default_rng(5)
    config = StatisticsConfig(refit_pairs=20, estimate_time_offset=True, min_pairs=20)
    ms = _pairs_with_motion(rng, 400, 5 + 3 * np.sin(np.arange(400) / 15), 0.2 * np.sin(np.arange(400) / 7),
                            np.array([0.2, 0.0, -3.12]), tau=0.03)
    calls = []
    real_fit = statistics.fit
    monkeypatch.setattr(statistics, "fit", lambda rows, c: calls.append(len(rows)) or real_fit(rows, c))
    live = RunningStatistics(config)
    for m in ms:
        live.add(m)
    assert live.used == 400 and calls[:20] == list(range(1, 21))  # every pair up to refit_pairs
    gaps = np.diff(calls)
    assert np.all(gaps <= np.maximum(1, np.array(calls[1:]) // 20))  # the estimate lags by < 1/20 of the pairs
    assert len(calls) <= 20 * (2 + np.log(400 / 20))  # 99 (R (1 + H(n/R - 1))), where every pair refitted: 400
    assert live.fitted == calls[-1] == 400 - 400 % (400 // 20)
    assert np.array_equal(live.estimate, real_fit(live.accepted[: live.fitted], config).theta[:3])
    s = live.summary()
    assert s["pairs_used"] == 400 and s["converged"]
    assert abs(s["time_offset"] - 0.03) < 3 * s["time_offset_std"]

    live_calls = list(calls)
    restored = RunningStatistics(config)
    restored.load(live.measurements)  # new objects, made from the rows
    assert _nan_free(restored.summary()) == _nan_free(s)
    assert np.array_equal(np.array(restored._history), np.array(live._history))
    assert calls[len(live_calls):] == live_calls[-config.stable_pairs:]  # the live node's last refits, no others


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


def test_an_unconverged_estimate_says_what_holds_it_back():
    """Too few pairs, standard errors above 2 cm / 0.1 deg, or an estimate still moving: advice
    names which, with its values; a converged estimate has none."""
    truth = np.array([0.2, 0.02, np.radians(-178.8)])
    t = np.arange(150) * 0.25
    speeds, rates = 10 + 2.5 * np.sin(t / 4), 0.25 * np.sin(t / 3)
    stats = RunningStatistics(StatisticsConfig())
    for m in _pairs_with_motion(np.random.default_rng(5), 12, speeds[:12], rates[:12], truth, 0.0):
        stats.add(m)
    s = stats.summary()
    assert not s["converged"] and s["advice"].startswith("not converged yet: 12 of the 20 pairs it needs")
    noisy = RunningStatistics(StatisticsConfig())
    for m in _pairs_with_motion(np.random.default_rng(5), 150, speeds, rates, truth, 0.0, noise=(0.5, 0.05, 0.001)):
        noisy.add(m)
    s = noisy.summary()
    se_x = 100 * s["standard_error"][0]
    assert not s["converged"] and se_x > 2 and s["standard_error"][1] < 0.02
    assert f"standard errors x {se_x:.1f} cm above 2 cm, 2 cm, 0.1 deg: more pairs" in s["advice"]
    assert " y " not in s["advice"] and "floor" not in s["advice"]  # no floor configured
    from radar_lidar_calib.statistics import unconverged_advice

    line = unconverged_advice(40, np.array([0.01, 0.01, 0.0]), np.array([0.0, 0.031, np.radians(0.2)]),
                              StatisticsConfig())
    assert line == "not converged yet: the estimate still moves (y 3.1 cm, yaw 0.20 deg over the last 10 fits)"
    # a place whose registrations scatter so much that the floor (0.3 x the scatter) stays above 2 cm
    floored = RunningStatistics(StatisticsConfig(floor_scatter=0.3))
    for m in _pairs_with_motion(np.random.default_rng(5), 150, speeds, rates, truth, 0.0, noise=(0.02, 0.1, 0.001)):
        floored.add(m)
    s = floored.summary()
    assert not s["converged"] and s["standard_error"][0] < 0.02 < s["standard_error"][1]
    assert "standard errors y" in s["advice"] and "cannot fall below the limits here: the registrations scatter by y" \
        in s["advice"]
    assert "more pairs of the same place do not narrow" in s["advice"] and "more pairs (driving on" not in s["advice"]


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


def _rows(vx, vy, wz, offset=0.0):
    """Regression rows (x, y, yaw to be filled; the twist; the compensated offset; no range-bias
    sensitivity)."""
    n = len(vx)
    return np.column_stack([np.zeros((n, 3)), vx, vy, wz, np.full(n, offset), np.zeros((n, 3))])


def test_the_standard_errors_are_the_estimates_own_scatter():
    """Monte Carlo: 150 drives of 120 pairs with speed changes and turns, the radar 40 ms late, the
    per-pair errors serially correlated (AR(1), rho 0.5). The fit is unbiased and the robust
    sandwich with Newey-West is each parameter's scatter over the drives, to 25 % (Newey-West's
    4 lags undersell an AR(1) of 0.5 by about 14 % in theory, 16-20 % here; errors taken as
    independent would undersell it by 42 %)."""
    from scipy.signal import lfilter

    from radar_lidar_calib.statistics import covariance, fit, predict, wrap

    rng = np.random.default_rng(7)
    n, drives = 120, 150
    t = np.arange(n) * 0.25
    rows = _rows(10 + 3 * np.sin(t / 4), 0.3 * np.sin(t / 5), 0.3 * np.sin(t / 3))
    theta = np.array([0.6, -0.4, np.radians(30.0), 0.04])
    clean = predict(theta, rows)
    sigma = np.array([0.05, 0.05, np.radians(0.1)])
    config = StatisticsConfig(estimate_time_offset=True)
    err, se, scales = [], [], []
    for _ in range(drives):
        e = lfilter([np.sqrt(1 - 0.25)], [1, -0.5], rng.normal(size=(n + 50, 3)), axis=0)[50:]  # unit-variance AR(1)
        rows[:, :3] = clean + e * sigma
        f = fit(rows, config)
        assert f.time_offset_observable
        d = f.theta - theta
        d[2] = wrap(d[2])
        err.append(d)
        se.append(np.sqrt(np.diag(covariance(f, rows, config))))
        scales.append(f.scale)
    # the residual scale is each axis's noise (the MAD of a normal, made consistent)
    assert np.median(scales, axis=0) == pytest.approx(sigma, rel=0.1)
    err, se = np.array(err), np.array(se)
    spread = err.std(axis=0, ddof=1)
    assert np.all(np.abs(err.mean(axis=0)) < 3 * spread / np.sqrt(drives)), (err.mean(axis=0), spread)
    ratio = np.median(se, axis=0) / spread  # measured: 0.80, 0.81, 0.84, 0.84
    assert np.all(np.abs(ratio - 1) < 0.25), ratio


def test_the_floors_are_added_in_quadrature():
    from radar_lidar_calib.statistics import covariance, fit, predict

    rng = np.random.default_rng(8)
    n = 100
    t = np.arange(n) * 0.25
    rows = _rows(10 + 3 * np.sin(t / 4), np.zeros(n), 0.3 * np.sin(t / 3))
    rows[:, :3] = predict(np.array([0.6, -0.4, 0.5, 0.04]), rows) + rng.normal(size=(n, 3)) * [0.1, 0.01, 1e-4]
    floor = np.array([0.01, 0.02, 0.001])
    bare = StatisticsConfig(estimate_time_offset=True)
    floored = StatisticsConfig(estimate_time_offset=True, floor=tuple(floor), floor_scatter=0.3, time_offset_floor=0.003)
    f = fit(rows, floored)
    assert 0.3 * f.scale[0] > floor[0] and 0.3 * f.scale[1] < floor[1]  # the scatter term wins in x, the floor in y
    without, cov = covariance(f, rows, bare), covariance(f, rows, floored)
    assert np.allclose(np.diag(cov)[:3], np.diag(without)[:3] + np.maximum(floor, 0.3 * f.scale) ** 2, rtol=1e-9)
    assert cov[3, 3] == pytest.approx(without[3, 3] + 0.003 ** 2, rel=1e-9)


def test_structure_on_one_side_keeps_the_across_track_error_open():
    """Pairs that would converge: with every pair's structure on one side (a range-bias sensitivity
    of 0.5 across the track) the covariance takes (range_bias x 0.5)^2 across it, exactly, which 150
    pairs do not narrow; the estimate is not converged and the advice says why and what to do. The
    same road driven back (the sensitivity flipping sign halfway) cancels it, and converges."""
    from radar_lidar_calib.statistics import covariance, fit

    truth = np.array([0.2, 0.02, np.radians(-178.8)])
    t = np.arange(150) * 0.25
    speeds, rates = 10 + 2.5 * np.sin(t / 4), 0.25 * np.sin(t / 3)
    ms = _pairs_with_motion(np.random.default_rng(5), 150, speeds, rates, truth, 0.0, noise=(0.02, 0.02, 0.001))
    config = StatisticsConfig(range_bias=0.1)
    runs = {}
    for name, sides in (("plain", np.zeros(150)), ("one side", np.full(150, 0.5)),
                        ("both ways", np.where(np.arange(150) < 75, 0.5, -0.5))):
        stats = RunningStatistics(config)
        for m, s in zip(ms, sides):
            stats.add(Measurement(m.stamp, m.x, m.y, m.yaw, m.score, vx=m.vx, vy=m.vy, wz=m.wz, bias_y=float(s)))
        runs[name] = stats
    plain, sided, both = (runs[k].summary() for k in ("plain", "one side", "both ways"))
    assert plain["converged"] and both["converged"] and plain["range_bias_sensitivity"] == [0.0, 0.0, 0.0]
    assert sided["estimate"] == plain["estimate"]  # the estimate is the same; only its uncertainty is not
    rows = runs["one side"].accepted
    f = fit(rows, config)
    bare = covariance(f, rows, StatisticsConfig())
    assert np.allclose(covariance(f, rows, config), bare + np.diag([0.0, 0.05 ** 2, 0.0, 0.0]), rtol=1e-12, atol=0)
    assert sided["range_bias_sensitivity"][1] == pytest.approx(0.5) and sided["standard_error"][1] > 0.05
    assert not sided["converged"] and "standard errors y" in sided["advice"]
    assert "the structure lies on one side" in sided["advice"] and "drive the same road the other way too" \
        in sided["advice"] and "would move the estimate by y 5.0 cm" in sided["advice"]
    assert abs(both["range_bias_sensitivity"][1]) < 0.01
    # the floor and the range-bias term together (1.5 cm each: 2.1 cm in quadrature) hold y above 2 cm,
    # named for the larger; 1.2 and 1.4 cm (1.8 cm) do not, and more pairs narrow it
    from radar_lidar_calib.statistics import unconverged_advice

    c = StatisticsConfig(floor_scatter=0.5, range_bias=0.1)
    held = unconverged_advice(40, np.array([0.01, 0.025, 0.0]), None, c, np.array([0.01, 0.03, 0.0]),
                              np.array([0.0, 0.0151, 0.0]))
    assert "standard errors y 2.5 cm cannot fall below the limits here: the structure lies on one side" in held
    narrowed = unconverged_advice(40, np.array([0.01, 0.025, 0.0]), None, c, np.array([0.01, 0.024, 0.0]),
                                  np.array([0.0, 0.014, 0.0]))
    assert "standard errors y 2.5 cm above 2 cm" in narrowed and "cannot fall" not in narrowed


def test_an_unobservable_offset_carries_its_window_into_the_along_track_axis():
    """A forward LiDAR at one speed: x_i = x - v (tau - offset), so x moves by +v per second of
    offset. The window's variance w^2 goes into x as v^2 w^2, with covariance v w^2; y, which the
    offset does not touch, keeps its own."""
    from radar_lidar_calib.statistics import covariance, fit, predict

    rng = np.random.default_rng(3)  # a seed whose data-only variance comes out negative: only the Schur test refuses it
    n, v, w = 100, 10.0, 0.1
    rows = _rows(np.full(n, v), np.zeros(n), np.zeros(n))
    rows[:, :3] = predict(np.array([0.6, -0.4, 0.5, 0.0]), rows) + rng.normal(size=(n, 3)) * [0.05, 0.05, 1e-3]
    config = StatisticsConfig(estimate_time_offset=True, time_offset_window=w)
    f = fit(rows, config)
    assert not f.time_offset_observable and f.theta[3] == 0.0
    cov = covariance(f, rows, config)
    held = covariance(fit(rows, StatisticsConfig()), rows, StatisticsConfig())  # the offset fixed: the data alone
    assert cov[3, 3] == pytest.approx(w ** 2) and cov[0, 3] == pytest.approx(v * w ** 2, rel=1e-6)
    assert cov[0, 0] == pytest.approx(v ** 2 * w ** 2 + held[0, 0], rel=1e-6)
    assert cov[1, 1] == pytest.approx(held[1, 1], rel=1e-6) and held[1, 1] > 0


def test_the_offsets_prior_pulls_a_weakly_told_offset_toward_its_centre():
    """Speeds that vary little tell the offset to about 40 ms: observable within a 0.1 s window,
    and the window's prior (precision 1 / w^2) pulls the estimate toward its centre by the share
    of the two precisions, as a Gaussian prior does; the variance is one over their sum."""
    from radar_lidar_calib.statistics import covariance, fit, predict

    rng = np.random.default_rng(10)
    n, tau0, w = 150, -0.05, 0.1
    t = np.arange(n) * 0.25
    rows = _rows(10 + np.sin(t / 2), np.zeros(n), np.zeros(n))
    rows[:, :3] = predict(np.array([0.6, -0.4, 0.5, 0.04]), rows) + rng.normal(size=(n, 3)) * [0.35, 0.05, 1e-3]
    wide = StatisticsConfig(estimate_time_offset=True, time_offset=tau0, time_offset_window=10.0)
    narrow = StatisticsConfig(estimate_time_offset=True, time_offset=tau0, time_offset_window=w)
    fw, fn = fit(rows, wide), fit(rows, narrow)
    assert fw.time_offset_observable and fn.time_offset_observable
    data_precision = 1.0 / covariance(fw, rows, wide)[3, 3]
    assert 0.02 < 1 / np.sqrt(data_precision) < 0.05
    share = data_precision / (data_precision + 1 / w ** 2)
    assert (fn.theta[3] - tau0) / (fw.theta[3] - tau0) == pytest.approx(share, abs=0.04)
    assert covariance(fn, rows, narrow)[3, 3] == pytest.approx(1 / (data_precision + 1 / w ** 2), rel=0.15)


def test_a_measurement_as_the_result_lists_it():
    m = Measurement(12.5, 0.2, -0.1, 3.1, 0.4, accepted=False, reason="score 0.4 < 0.5", vx=-9.0, vy=0.1, wz=0.02,
                    offset=0.03)
    assert m.to_dict() == {"stamp": 12.5, "x": 0.2, "y": -0.1, "yaw": 3.1, "score": 0.4, "accepted": False,
                           "reason": "score 0.4 < 0.5", "vx": -9.0, "vy": 0.1, "wz": 0.02, "time_offset": 0.03}
    assert Measurement(1.0, 0.0, 0.0, 0.0, 1.0, accepted=True).to_dict() == {
        "stamp": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "score": 1.0, "accepted": True}  # no twist known, no offset


def test_the_gate_holds_each_axis_to_its_own_half_width():
    stats = RunningStatistics(StatisticsConfig(gate=(0.5, 0.5, np.radians(2.0)), gate_after=5))
    rng = np.random.default_rng(11)
    for i in range(10):
        assert stats.add(Measurement(float(i), 1.0 + 0.01 * rng.normal(), -2.0 + 0.01 * rng.normal(),
                                     0.3 + 1e-4 * rng.normal(), 1.0)).accepted
    off = {"x": (1.7, -2.0, 0.3), "y": (1.0, -1.3, 0.3), "yaw": (1.0, -2.0, 0.3 + np.radians(3.0))}
    for axis, (x, y, yaw) in off.items():
        m = stats.add(Measurement(20.0, x, y, yaw, 1.0))
        assert not m.accepted and "gate" in m.reason, axis
    assert stats.add(Measurement(21.0, 1.4, -1.65, 0.3 + np.radians(1.5), 1.0)).accepted  # inside on every axis


def _steady(config, n=30, yaw=0.1, twist=True, seed=12):
    """``n`` consistent measurements (x 0.5, y -0.3, ``yaw``; 1 cm, 0.02 deg of noise), their twist known or not."""
    rng = np.random.default_rng(seed)
    stats = RunningStatistics(config)
    for i in range(n):
        extra = {"vx": 10.0 + np.sin(i), "vy": 0.0, "wz": 0.1 * np.cos(i)} if twist else {}
        stats.add(Measurement(float(i), 0.5 + 0.01 * rng.normal(), -0.3 + 0.01 * rng.normal(),
                              float(yaw + np.radians(0.02) * rng.normal()), 1.0, **extra))
    return stats


def test_converged_needs_the_motion_when_asked_and_exactly_min_pairs():
    rule = {"min_pairs": 30, "converge_se": (0.05, 0.05, np.radians(0.5)), "stable_pairs": 10}
    moving = _steady(StatisticsConfig(require_motion=True, **rule)).summary()
    assert moving["converged"] and moving["motion_known"] == 1.0 and not moving["advice"]  # 30 pairs: min_pairs
    assert len(moving["estimate"]) == len(moving["std"]) == len(moving["standard_error"]) == 3
    blind = _steady(StatisticsConfig(require_motion=True, **rule), twist=False).summary()
    assert not blind["converged"] and blind["motion_known"] == 0.0 and "ego-motion" in blind["advice"]
    assert _steady(StatisticsConfig(**rule), twist=False).summary()["converged"]  # not asked: not needed
    assert not _steady(StatisticsConfig(**rule), n=29).summary()["converged"]


def test_converged_needs_the_last_estimates_to_agree_on_every_axis():
    """The stability rule on its own: the last ``stable_pairs`` estimates within ``converge_se`` of
    each other, axis by axis, yaw across the +-pi seam."""
    config = StatisticsConfig(converge_se=(0.05, 0.05, np.radians(0.5)), stable_pairs=10)
    stats = _steady(config, yaw=np.pi - 1e-4)
    assert stats.summary()["converged"]
    base = np.array(stats._history[-1])
    for axis, step in ((0, 0.01), (1, 0.01), (2, np.radians(0.1))):
        history = np.repeat(base[None], 10, axis=0)
        history[:, axis] += step * np.arange(10)  # drifting by 9 steps: past converge_se on this axis only
        stats._history.clear()
        stats._history.extend(history)
        assert stats._convergence() == (False, False), axis  # 0.09 apart: past 1.5 converge_se too
    seam = np.repeat(base[None], 10, axis=0)
    seam[::2, 2] = -np.pi + 1e-4  # 0.01 deg either side of +-pi: agreeing
    stats._history.clear()
    stats._history.extend(seam)
    assert stats._convergence() == (True, True)


def _hovering(n=120, seed=0):
    """Pairs whose y scatter grows from 1 cm to 10 cm after the 40th, judged against a y limit of
    5 mm: the standard error rises through the limit, and past 1.5 times it; each step's
    (strict, release) rule and flag."""
    rng = np.random.default_rng(seed)
    stats = RunningStatistics(StatisticsConfig(converge_se=(0.05, 0.005, np.radians(0.5)), stable_pairs=10))
    steps = []
    for i in range(n):
        stats.add(Measurement(float(i), 0.5 + 0.01 * rng.normal(), -0.3 + (0.01 if i < 40 else 0.1) * rng.normal(),
                              0.1, 1.0, vx=10.0 + np.sin(i), vy=0.0, wz=0.1 * np.cos(i)))
        steps.append((*stats._convergence(), stats.summary()["converged"], stats.converged_since))
    return stats, steps


def test_a_converged_estimate_stays_so_until_past_the_release_limits():
    """Hysteresis: converged once the rule holds, and then while the standard errors and drift stay
    within converge_release times the limits; released above them; judged after every fit."""
    _, steps = _hovering()
    held = released = 0
    previous = False
    for strict, release, flag, since in steps:
        assert flag == (strict or (previous and release)) and (since is not None) == flag
        held += flag and not strict  # the memoryless rule would have said not converged here
        released += previous and not flag
        previous = flag
    assert held >= 20 and released >= 1
    assert steps[-1][2] is False


def test_the_held_convergence_comes_back_from_a_state_file():
    """A restart on the measurements and the saved ``converged_since`` gives the same flag as the
    running statistics, including where only the release rule holds."""
    stats, steps = _hovering(n=70)
    strict, release, flag, since = steps[-1]
    assert flag and not strict and release  # held, not converged by the strict rule
    restored = RunningStatistics(stats.config)
    restored.load(stats.measurements, since)
    assert restored.summary()["converged"] and restored.converged_since == since
    again = RunningStatistics(stats.config)
    again.load(stats.measurements)  # an older state file: the last fits judged again, strictly first
    assert not again.summary()["converged"]


def test_an_offset_in_window_is_read_around_its_prior_centre():
    rng = np.random.default_rng(13)
    n, truth, tau = 150, np.array([0.2, 0.02, np.radians(-178.8)]), 0.52
    t = np.arange(n) * 0.25
    ms = _pairs_with_motion(rng, n, 10 + 2.5 * np.sin(t / 4), 0.25 * np.sin(t / 3), truth, tau)
    stats = RunningStatistics(StatisticsConfig(estimate_time_offset=True, time_offset=0.5, time_offset_window=0.1))
    for m in ms:
        stats.add(m)
    s = stats.summary()
    assert abs(s["time_offset"] - tau) < 0.01 and s["time_offset_in_window"] and "time offset" not in s["advice"]


def test_the_summary_of_nothing_and_the_mean_and_std_of_the_pairs():
    c = StatisticsConfig(time_offset=0.02)
    assert _nan_free(RunningStatistics(c).summary()) == _nan_free({
        "pairs_used": 0, "pairs_rejected": 0, "pairs_total": 0, "time_offset_estimated": False, "advice": "",
        "estimate": [np.nan] * 3, "mean": [np.nan] * 3, "std": [np.nan] * 3, "standard_error": [np.nan] * 3,
        "covariance": np.full((3, 3), np.nan).tolist(), "time_offset": 0.02, "time_offset_std": np.nan,
        "covariance_with_time_offset": np.full((4, 4), np.nan).tolist(), "time_offset_in_window": True,
        "time_offset_observable": False, "motion_known": 0.0, "converged": False,
        "range_bias_sensitivity": [np.nan] * 3})
    xs, ys, yaws = np.array([0.1, 0.3, 0.2, 0.6]), np.array([-1.0, -1.2, -0.9, -1.1]), np.array([3.1, -3.1, 3.12, 3.13])
    stats = RunningStatistics(StatisticsConfig(gate_after=10))
    _feed(stats, xs, ys, yaws)
    s = stats.summary()
    d = (yaws - np.pi + np.pi) % (2 * np.pi) - np.pi  # about pi
    assert s["mean"][:2] == pytest.approx([xs.mean(), ys.mean()])
    assert s["std"][:2] == pytest.approx([xs.std(ddof=1), ys.std(ddof=1)])
    assert abs((s["mean"][2] - np.pi + np.pi) % (2 * np.pi) - np.pi - np.angle(np.exp(1j * d).mean())) < 1e-9
    assert s["std"][2] == pytest.approx(np.std(np.angle(np.exp(1j * (yaws - s["mean"][2]))), ddof=1))

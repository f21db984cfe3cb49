"""The bootstrap of the radar's mounting: the largest set of agreeing full-circle registrations."""
import numpy as np

from radar_lidar_calib.bootstrap import agreeing_rows, Bootstrap, moved_rows
from radar_lidar_calib.config import defaults
from radar_lidar_calib.frontend import BevPair
from radar_lidar_calib.pipeline import Calibrator, statistics_config
from radar_lidar_calib.statistics import Measurement

TRUTH = (0.2, 0.02, np.radians(-178.8))
BLANK = np.zeros((300, 300), np.float32)


def _pair(k: float, speed: float = 10.0) -> BevPair:
    return BevPair(k, BLANK, BLANK, k, k, "imu+odometry", lidar_twist=np.array([-speed, 0.0, 0.0]))


def test_agreeing_rows_are_the_largest_set_within_the_gate_each_moved_by_its_motion():
    gate = (1.0, 1.0, np.radians(5.0))
    rows = np.zeros((6, 7))
    rows[:, :3] = [[0.2, 0.0, 3.1], [-30.0, 4.0, 1.0], [0.25, 0.1, -3.13], [5.0, 5.0, 0.0],
                   [0.2 + 10 * 0.12, 0.05, 3.12], [0.3, 0.0, 3.05]]
    rows[4, 3], rows[4, 6] = -10.0, -0.12  # -10 m/s, its radar 0.12 s behind: 1.2 m off, the same mounting
    assert agreeing_rows(moved_rows(rows), gate).tolist() == [0, 2, 4, 5]  # across the +-pi seam too
    rows[4, 3] = 0.0  # without its motion it is 1.2 m away
    assert agreeing_rows(moved_rows(rows), gate).tolist() == [0, 2, 5]
    assert agreeing_rows(np.zeros((0, 3)), gate).tolist() == []


def test_wrong_first_registrations_do_not_hold_the_mounting_back():
    """A place with little structure: the first registrations land anywhere (a gate around their
    fit rejected every later right one, and the bootstrap never ended). The 8 that agree end it,
    and their fit is the mounting."""
    rng = np.random.default_rng(2)
    cal = Calibrator(defaults())
    k = 0
    for yaw in (2.4, -0.5, 1.3, 0.2, -2.0, 0.9):  # wrong: anywhere on the circle, metres off
        cal.take(_pair(float(k)), *rng.uniform(-20, 20, 2), yaw, 0.3)
        k += 1
    assert cal.bootstrap is not None and not cal.bootstrap.narrowed
    for i in range(8):
        if i == 3:  # one more wrong one among them
            cal.take(_pair(float(k)), 7.0, -3.0, 1.0, 0.3)
            k += 1
        x, y, yaw = np.array(TRUTH) + rng.normal(0, [0.05, 0.05, 0.002])
        cal.take(_pair(float(k)), x, y, yaw, 0.3)
        k += 1
    assert cal.bootstrap is None and cal.frontend.estimate is not None
    assert np.allclose(cal.boot_estimate[:2], TRUTH[:2], atol=0.06)
    assert abs(cal.boot_estimate[2] - TRUTH[2]) < np.radians(0.2)


def test_a_bootstrap_that_finds_no_mounting_says_why_and_searches_the_full_circle():
    rng = np.random.default_rng(3)
    cal = Calibrator(defaults())
    for k in range(15):
        cal.take(_pair(float(k)), *rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi), 0.3)
        assert cal.start() is None  # nothing agrees: every pair searches every yaw
        assert "mounting is not found" not in cal.result()["advice"]
    cal.take(_pair(15.0), *rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi), 0.3)
    r = cal.result()
    assert cal.bootstrap is not None and np.isnan(r["x"]) and not r["converged"]
    assert r["advice"].startswith("the radar's mounting is not found yet: at most 1 of 16 registrations agree (8 needed)")
    assert "calibration.initial_guess" in r["advice"]


def test_most_agreeing_registrations_narrow_the_search_around_them():
    boot = Bootstrap(statistics_config(defaults(), time_offset=False), 8)
    for k, ok in enumerate([True, True, True, False, False, True, True]):
        boot.add(Measurement(float(k), *(TRUTH if ok else (9.0, 9.0, 1.0 + k)), 0.3, vx=-10.0, vy=0.0, wz=0.0))
        assert not boot.narrowed, k  # under 4 agree, or under three quarters of them (4 of 6, 5 of 7)
    boot.add(Measurement(7.0, *TRUTH, 0.3))
    assert boot.agree == 6 and boot.narrowed and not boot.found  # 6 of 8
    assert np.allclose(boot.estimate, TRUTH, atol=1e-9)

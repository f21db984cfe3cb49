"""The pair rate: every pair while a segment starts, one per calibrating period while it converges,
one per watch period once converged, and every pair again when a change is suspected or a restored
estimate is tested; the calibrating period when the estimate is lost."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_segments import _near, Drive, NEW, OLD

from radar_lidar_calib.config import defaults
from radar_lidar_calib.frontend import BevPair
from radar_lidar_calib.pair_rate import cost, lidar_wanted, PairRate, PairRateConfig, STAMP_JITTER
from radar_lidar_calib.pipeline import Calibrator


def test_the_first_scan_of_each_period_is_kept_and_the_rest_counted_as_skipped():
    rate = PairRate(PairRateConfig(calibrating_period=0.0, watch_period=1.0))
    stamps = 100.0 + 0.25 * np.arange(40) + 0.01  # a 4 Hz radar for 10 s
    assert all(rate.wants(t) for t in stamps[:8]) and rate.skipped == {"calibrating": 0, "watching": 0}
    rate.set_mode("watching")
    kept = [t for t in stamps[8:] if rate.wants(t)]
    assert len(kept) == 8 and np.allclose(np.diff(kept), 1.0) and rate.skipped["watching"] == 24
    assert rate.wants(stamps[0])  # a replay looping back starts again
    assert rate.set_mode("calibrating") and not rate.set_mode("calibrating")
    with pytest.raises(ValueError):
        rate.set_mode("idle")


@pytest.mark.parametrize("offset", [0.0, 0.013, 0.049, 0.099])
def test_the_lidar_node_draws_every_cloud_the_kept_radar_scans_pair_with(offset):
    """lidar_bev_node does not see the radar's stamps: every cloud within t_max of a radar scan the
    rate keeps is drawn, and most of the others are not."""
    period, t_max = 1.0, 0.05
    radar = 50.0 + offset + 0.25 * np.arange(200)
    lidar = 50.0 + 0.1 * np.arange(500) + 0.037
    rate = PairRate(PairRateConfig(period, period))
    kept = np.array([t for t in radar if rate.wants(t)])
    drawn = np.array([lidar_wanted(t, period, 0.25, t_max + STAMP_JITTER) for t in lidar])
    partners = np.any(np.abs(lidar[:, None] - kept[None]) <= t_max, axis=1)
    assert np.all(drawn[partners]) and partners.sum() >= len(kept) - 1
    assert drawn.mean() <= 0.45  # 10 clouds a second: about 4 of each 10 drawn
    assert all(lidar_wanted(t, 0.0, 0.25, 0.15) for t in lidar[:20])  # period 0: every cloud


def _select(cal: Calibrator, drive: Drive, n: int, mount=OLD) -> int:
    """``n`` pairs offered to the node's selection (:meth:`Calibrator.wants`); the kept ones registered.
    Returns how many were kept."""
    kept = 0
    for _ in range(n):
        pair = BevPair(drive.stamp(), None, None, drive.stamp(), drive.stamp(), "imu+odometry")
        if cal.wants(pair):
            drive.pairs(1, mount)
            kept += 1
        else:
            drive.k += 1
    return kept


def test_converged_the_calibrator_watches_at_its_period_and_a_knock_brings_every_pair_back():
    params = {**defaults(), "pairing.watch_period": 1.0, "pairing.calibrating_period": 0.5}
    cal = Calibrator(params)
    drive = Drive(cal, seed=3)
    # 40 s: every pair until min_pairs are fitted, then one per 0.5 s until converged and tested,
    # then one a second
    kept = _select(cal, drive, 160)
    assert cal.stats.summary()["converged"] and cal.watching() and cal.rate.mode == "watching"
    assert kept >= cal.detector.config.start_pairs and kept + sum(cal.rate.skipped.values()) == 160
    assert cal.rate.skipped["calibrating"] > 0
    before = dict(cal.rate.skipped)
    assert _select(cal, drive, 80) == 20  # 20 s at one pair a second
    assert cal.rate.skipped == {"calibrating": before["calibrating"], "watching": before["watching"] + 60}
    watched = kept + 20
    knock = drive.stamp()
    kept = _select(cal, drive, 120, NEW)
    r = cal.result()
    assert len(r["changes"]) == 1 and r["changes"][0]["stamp"] - knock <= 4.0, r["changes"]
    # the change and the new segment's start at every pair, until it converged and watches again
    assert kept >= cal.detector.config.start_pairs + 4 and cal.rate.mode == "watching"
    assert cal.stats.summary()["converged"] and _near(cal.stats.estimate, NEW)
    assert r["pairs_total"] == watched + kept  # the skipped ones are not pairs lost, and not in the total
    assert r["pairs_total"] + sum(r["pairs_skipped"].values()) == 360


@pytest.mark.parametrize("period", [0.0, 0.5, 1.0])
def test_a_segment_starts_at_every_pair_then_converges_at_the_calibrating_period(period):
    """The bootstrap and the first statistics.min_pairs fitted pairs at every pair (where one adds
    most), then one per pairing.calibrating_period until converged (0: every pair)."""
    cal = Calibrator({**defaults(), "pairing.calibrating_period": period, "pairing.watch_period": 2.0})
    drive = Drive(cal, seed=6)
    offered = 0
    while cal.stats.fitted < cal.stats.config.min_pairs:
        assert _select(cal, drive, 1) == 1 and cal.rate.period == 0.0  # none skipped while young
        offered += 1
    assert offered >= cal.stats.config.min_pairs
    kept, n = 0, 0
    while not cal.stats.summary()["converged"]:
        kept += _select(cal, drive, 1)
        n += 1
        assert n < 400
    assert cal.rate.skipped["watching"] == 0 and cal.rate.skipped["calibrating"] == n - kept
    if period == 0.0:
        assert kept == n
    else:  # a 4 Hz radar: one pair per period of the pairs offered while converging
        assert abs(kept - n * 0.25 / period) <= 2, (kept, n)


def test_a_restored_estimate_is_tested_at_every_pair_and_the_counts_come_back(tmp_path):
    from radar_lidar_calib.state_file import read_state, write_state

    cal = Calibrator(defaults())
    drive = Drive(cal, seed=4)
    _select(cal, drive, 160)
    skipped = cal.rate.skipped["watching"]
    assert skipped >= 40
    write_state(tmp_path / "s.yaml", cal.result(with_pairs=False), cal.state())
    again = Calibrator(defaults())
    again.restore(read_state(tmp_path / "s.yaml"))
    assert again.rate.skipped["watching"] == skipped and again.stats.summary()["converged"]
    assert not again.watching() and again.checking_restored  # the first pairs test the restored estimate
    drive.cal = again
    assert _select(again, drive, again.detector.config.start_pairs) == again.detector.config.start_pairs
    assert again.watching()


def test_lost_convergence_brings_the_calibrating_period_back():
    cal = Calibrator({**defaults(), "pairing.calibrating_period": 0.5})
    drive = Drive(cal, seed=5)
    _select(cal, drive, 120)
    assert cal.watching()
    cal.stats.converged_since = None  # as after the standard errors grew past the release limits
    assert not cal.watching()
    pair = BevPair(drive.stamp(), None, None, drive.stamp(), drive.stamp(), "imu+odometry")
    cal.wants(pair)
    assert cal.rate.mode == "calibrating"
    assert math.isclose(cal.rate.period, cal.rate.config.calibrating_period)  # no change builds: not every pair


@pytest.mark.parametrize("calibrating_period", [0.0, 0.5])
def test_the_first_pair_of_a_knock_brings_every_pair_back(calibrating_period):
    """One pair at the new mounting (more than pairing.suspect scatters off the estimate) brings
    every pair back, so the detection runs at the full rate, whatever the calibrating period."""
    cal = Calibrator({**defaults(), "pairing.calibrating_period": calibrating_period})
    drive = Drive(cal, seed=7)
    _select(cal, drive, 160)
    assert cal.watching()
    while _select(cal, drive, 1, NEW) == 0:
        pass
    assert cal.detector.newest_off >= cal.rate.config.suspect and not cal.watching()
    assert _select(cal, drive, 8, NEW) == 8


@pytest.mark.parametrize("suspect", [4.0, 1000.0])
def test_a_knock_is_tested_against_the_estimate_known_before_its_pairs_widen_it(suspect):
    """An estimate known just within change.known (x's standard error 3.0 cm against 1.5 x 2 cm):
    the knock's first pair widens it past that. The pair is tested against the estimate as it was
    before it (known), and a change suspected keeps the test on while its pairs widen it further
    (pairing.suspect; past any level, the first rule alone finds this one)."""
    cal = Calibrator({**defaults(), "pairing.suspect": suspect})
    drive = Drive(cal, seed=0, noise=0.075)
    drive.pairs(200)
    se = cal.stats.summary()["standard_error"]
    assert 0.029 < se[0] <= 0.030 and cal._known()  # the premise: known, at the edge
    knock = drive.stamp()
    drive.pairs(60, NEW)
    assert cal.changes and cal.changes[0]["stamp"] - knock <= 2.0, cal.changes


def test_no_calibration_is_accepted_while_a_change_is_suspected_or_a_restored_one_tested(tmp_path):
    """A knock's first pair (past pairing.suspect; the statistic at 0.16 of its threshold, under
    change.hold's 0.25) moves the converged estimate: it is not published as accepted. Nor is one
    while the first pairs after a restart test the restored estimate."""
    from radar_lidar_calib.state_file import read_state, write_state

    cal = Calibrator(defaults())
    drive = Drive(cal, seed=7)
    drive.pairs(160)
    assert not cal.change_building()
    drive.pairs(1, NEW)
    assert cal.detector.newest_off >= cal.rate.config.suspect and cal.detector.level() < cal.detector.config.hold
    assert cal.change_building()
    write_state(tmp_path / "s.yaml", cal.result(with_pairs=False), cal.state())
    again = Calibrator(defaults())
    again.restore(read_state(tmp_path / "s.yaml"))
    assert again.checking_restored and again.change_building()


def test_one_outlier_pair_brings_every_pair_back_only_until_the_next_agrees():
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=8)
    _select(cal, drive, 160)
    assert cal.watching()
    while _select(cal, drive, 1, (OLD[0] + 0.3, OLD[1], OLD[2])) == 0:  # one registration 30 cm off
        pass
    assert not cal.watching() and cal.change_building()
    assert _select(cal, drive, 1) == 1  # the next pair at once
    assert cal.watching() and not cal.changes


def test_diagnostics_say_what_each_period_costs():
    """/diagnostics' pair_budget: every pair, or the period with its cost (a later convergence,
    a knock found up to a watch period later), from the calibration node's own values."""
    from radar_lidar_calib.health import calibration_values
    from radar_lidar_calib.publication import Publication

    assert cost(PairRateConfig(0.0, 0.0), 20) == "calibrating: every pair; watching: every pair"
    line = cost(PairRateConfig(0.5, 2.0), 20)
    assert "one pair per 0.5 s after a segment's first 20" in line and "later convergence" in line
    assert "one pair per 2 s: a knock is found up to 2 s later" in line
    cal = Calibrator({**defaults(), "pairing.calibrating_period": 0.5})
    values = calibration_values(cal, None, SimpleNamespace(dropped_points={}), Publication())
    assert values["pair_budget"] == cost(cal.rate.config, cal.stats.config.min_pairs)
    assert "0.5 s" in values["pair_budget"] and "watching: one pair per 0.5 s" in values["pair_budget"]

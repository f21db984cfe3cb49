"""Segments: a change of the mounting closes one at its change point, and the estimate follows it."""
import json
import math

import numpy as np
import pytest

from radar_lidar_calib.cli import main as cli_main
from radar_lidar_calib.config import defaults
from radar_lidar_calib.frontend import BevPair
from radar_lidar_calib.pipeline import Calibrator
from radar_lidar_calib.publication import Publication
from radar_lidar_calib.segments import describe
from radar_lidar_calib.state_file import read_state, write_state

BLANK = np.zeros((300, 300), np.float32)
OLD = (0.20, 0.02, -3.12)
NEW = (0.30, -0.03, -3.12 + math.radians(1.5))  # the Why's knock: +10 cm, -5 cm, +1.5 deg


class Drive:
    """Registrations as a calibration takes them: 4 pairs a second, noise of 1 cm and 0.03 deg, the
    speed varying (so the time offset is told apart) and the radar's mounting given per pair."""

    def __init__(self, cal: Calibrator, seed: int = 0, noise: float = 0.01, yaw_noise: float = 0.03):
        self.cal, self.rng, self.k, self.noise, self.yaw_noise = cal, np.random.default_rng(seed), 0, noise, yaw_noise

    def stamp(self) -> float:
        return 100.0 + 0.25 * self.k

    def pairs(self, n: int, mount=OLD, score: float = 0.5) -> None:
        for _ in range(n):
            k, cal = self.k, self.cal
            speed = 10 + 2 * np.sin(k / 5)
            deskewed = cal.frontend.estimate is not None
            pair = BevPair(self.stamp(), BLANK, BLANK, self.stamp(), self.stamp(), "imu+odometry",
                           radar_deskewed=deskewed, lidar_twist=np.array([-speed, 0.0, 0.1 * np.sin(k)]))
            x = mount[0] + (0.0 if deskewed else 1.4)  # a raw sweep lags behind until the mounting is known
            cal.take(pair, x + self.noise * self.rng.normal(), mount[1] + 0.01 * self.rng.normal(),
                     mount[2] + math.radians(self.yaw_noise) * self.rng.normal(), score)
            self.k += 1


def _near(est, mount, cm=1.0, deg=0.05) -> bool:
    return (abs(est[0] - mount[0]) < cm / 100 and abs(est[1] - mount[1]) < cm / 100
            and abs(math.degrees(math.remainder(est[2] - mount[2], 2 * math.pi))) < deg)


def test_a_knock_closes_the_segment_at_its_change_point_and_the_estimate_follows_it():
    cal = Calibrator(defaults())
    drive = Drive(cal)
    drive.pairs(120)
    knock = drive.stamp()
    assert cal.stats.summary()["converged"] and not cal.changes
    drive.pairs(120, NEW)
    r = cal.result()
    assert len(r["changes"]) == 1 and len(r["segments"]) == 2, r["changes"]
    change = r["changes"][0]
    assert change["cause"] == "detected"
    assert knock <= change["stamp"] <= knock + 5.0  # detected within 5 s of data
    assert abs(change["start"] - knock) <= 0.5  # the change point within 2 pairs
    # y's 5 cm is 2.3 of the difference's standard errors (each segment's includes the bias floors)
    assert set(change["what"]) == {"x", "yaw"}
    d = change["difference"]
    assert abs(d["x"] - 0.10) < 0.01 and abs(d["y"] + 0.05) < 0.01 and abs(math.degrees(d["yaw"]) - 1.5) < 0.05
    old, new = r["segments"]
    assert _near((old["x"], old["y"], old["yaw"]), OLD) and old["converged"] and old["end"] < knock
    assert _near((r["x"], r["y"], r["yaw"]), NEW) and r["converged"] and new["start"] >= knock - 0.5
    # the pairs of each mounting are in their own segment, every one of them kept
    segment_of = {p["stamp"]: p.get("segment") for p in r["pairs"]}
    assert sum(1 for t, s in segment_of.items() if t >= knock + 0.5 and s != 1) == 0
    assert r["pairs_total"] == 240 and len(r["pairs"]) == 240
    assert "changed" in r["advice"] and "more pairs" not in r["advice"]


def test_a_step_on_a_straight_road_at_one_speed_is_reported_as_the_translation_or_the_time_offset():
    """Converged with turns, then a road driven straight at one speed: the along-track offset and the
    time offset are one unknown there, so a 10 cm step along the track is named as that or as the
    latency step (10 m/s: 10 ms) that moves every pair alike; once the drive turns again, x alone."""
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=3)
    drive.pairs(160)
    straight = Drive(cal, seed=4)
    straight.k = drive.k

    def pairs(n, mount):  # straight at 10 m/s
        for _ in range(n):
            pair = BevPair(straight.stamp(), BLANK, BLANK, straight.stamp(), straight.stamp(), "imu+odometry",
                           radar_deskewed=True, lidar_twist=np.array([-10.0, 0.0, 0.0]))
            cal.take(pair, mount[0] + 0.01 * straight.rng.normal(), mount[1] + 0.01 * straight.rng.normal(),
                     mount[2] + math.radians(0.03) * straight.rng.normal(), 0.5)
            straight.k += 1

    moved = (OLD[0] + 0.10, OLD[1], OLD[2])
    pairs(40, OLD)
    pairs(120, moved)
    (change,) = cal.result()["changes"]
    assert change["axis"] == "x" and change["what"] == ["x or time_offset"]
    same = change["same_unknown"]
    assert same["axes"] == ["x"] and abs(same["translation"][0] - 0.10) < 0.01
    assert abs(same["time_offset"] - 0.010) < 0.001  # 10 cm at 10 m/s: a pair's x moves by -vx tau
    assert "same unknown" in describe(change) and "ms" in describe(change)
    drive.k = straight.k
    drive.pairs(200, moved)  # speed and turns again: the new segment tells the two apart
    (change,) = cal.result()["changes"]
    assert "same_unknown" not in change and "x" in change["what"] and "time_offset" not in change["what"]


def test_no_change_no_segment_an_outlier_pair_and_a_stretch_of_bad_scenes_included():
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=1)
    drive.pairs(120)
    drive.pairs(1, (OLD[0] + 0.5, OLD[1], OLD[2]))  # one outlier
    drive.pairs(60)
    drive.pairs(12, (OLD[0], OLD[1] + 0.015, OLD[2]))  # 3 s of a scene that pulls y by 1.5 of the scatter
    drive.pairs(120)
    assert cal.changes == [] and cal.result()["segments"][0]["ended_by"] == ""
    assert _near(cal.stats.estimate, OLD)


def test_a_pair_is_tested_only_while_the_estimate_is_known():
    """Registrations 20 cm apart along the track (a feature-poor road) leave the estimate 8 cm
    uncertain for good: nothing is tested against it, so no stretch of them is a change. A street's
    1 cm are tested after the start pairs."""
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=6, noise=0.2)
    drive.pairs(150)
    drive.pairs(40, (OLD[0] + 0.3, OLD[1], OLD[2]))  # 1.5 scatters along the track
    w = cal.watch_record()
    assert cal.stats.used > 150 and not w["testing"] and w["tested_since"] is None
    assert cal.detector.statistic.max() == 0.0 and not cal.changes
    known = Calibrator(defaults())
    drive = Drive(known, seed=6)
    drive.pairs(60)
    assert known.watch_record()["testing"] and known.watch_record()["tested_since"] is not None


def test_a_re_mount_beyond_the_search_bootstraps_again():
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=2)
    drive.pairs(120)
    far = (OLD[0] + 1.5, OLD[1], OLD[2] + math.radians(10.0))  # outside the gate: every pair rejected
    knock = drive.stamp()
    drive.pairs(200, far)
    r = cal.result()
    assert r["changes"] and r["changes"][0]["cause"] == "rejected", r["changes"]
    assert r["changes"][0]["stamp"] - knock <= 10.0
    assert r["bootstrap_pairs"] == 2 * cal.rebootstrap_pairs  # the full bootstrap ran again
    assert _near((r["x"], r["y"], r["yaw"]), far) and r["converged"]
    assert _near((r["segments"][0]["x"], r["segments"][0]["y"], r["segments"][0]["yaw"]), OLD)


def test_segments_and_changes_survive_the_state_file(tmp_path):
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=3)
    drive.pairs(120)
    drive.pairs(80, NEW)
    assert cal.changes
    path = write_state(tmp_path / "state.yaml", cal.result(with_pairs=False), cal.state())
    again = Calibrator(defaults())
    again.restore(read_state(path))
    want = json.loads(json.dumps(cal.result(), default=float).replace("NaN", "null"))
    got = json.loads(json.dumps(again.result(), default=float).replace("NaN", "null"))
    for key in ("segments", "changes", "x", "y", "yaw", "pairs_total", "advice"):
        assert got[key] == want[key], key
    assert len(got["pairs"]) == len(want["pairs"]) - 8  # the bootstrap's pairs are counted, not kept


def test_a_restart_on_a_stale_state_file_detects_the_re_mount():
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=4)
    drive.pairs(160)
    stale = cal.state()
    stale_pairs = cal.stats.total
    again = Calibrator(defaults())
    again.restore(stale)
    drive.cal = again
    start = drive.stamp()
    drive.pairs(120, NEW)  # the radar was moved while the vehicle was parked
    changes = again.change_records()
    assert changes and changes[0]["cause"] == "restored", changes
    assert changes[0]["stamp"] - start <= 10.0
    assert abs(changes[0]["start"] - start) <= 0.5
    assert _near(again.stats.estimate, NEW) and _near(
        [again.segments[0].summary["estimate"][k] for k in range(3)], OLD)
    # a restart whose pairs agree changes nothing
    same = Calibrator(defaults())
    same.restore(stale)
    drive.cal = same
    drive.pairs(120)
    assert same.changes == []
    # a recording played again after the re-mount brings the stamps the restored pairs had: the
    # restored pairs stay in the old segment all the same, the new one holds only the new pairs
    replay = Calibrator(defaults())
    replay.restore(stale)
    drive.cal, drive.k = replay, 0
    drive.pairs(120, NEW)
    assert [c["cause"] for c in replay.changes] == ["restored"], replay.change_records()
    assert replay.segments[0].summary["pairs_total"] == stale_pairs and replay.stats.total == 120
    assert _near(replay.stats.estimate, NEW) and replay.changes[0]["start"] == 100.0


def test_the_operator_starts_a_new_segment_in_a_stopped_nodes_state_file(tmp_path, capsys):
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=5)
    drive.pairs(100)
    path = write_state(tmp_path / "state.yaml", cal.result(with_pairs=False), {**cal.state(), "accepted": None})
    assert cli_main(["new-segment", "--state-file", str(path)]) == 0
    assert "segment 0 closed" in capsys.readouterr().out
    again = Calibrator(defaults())
    again.restore(read_state(path))
    assert len(again.segments) == 1 and again.changes[0]["cause"] == "operator"
    assert again.bootstrap is not None and again.stats.used == 0  # the next pairs find the new mounting
    drive.cal = again
    drive.pairs(100, NEW)
    r = again.result()
    assert _near((r["x"], r["y"], r["yaw"]), NEW) and r["converged"]
    assert "operator" in describe(r["changes"][0]) and len(r["changes"]) == 1
    assert r["pairs_total"] == 200


def test_the_operator_in_the_core_and_a_segment_without_pairs():
    cal = Calibrator(defaults())
    cal.new_segment(10.0)  # before any pair: an empty segment, then the bootstrap as at the start
    assert cal.result()["segments"][0]["pairs_used"] == 0 and cal.bootstrap is not None
    Drive(cal, seed=6).pairs(60)
    assert _near(cal.stats.estimate, OLD)


@pytest.mark.parametrize("hold", [False, True])
def test_no_accepted_calibration_is_published_while_a_change_builds(hold):
    cal = Calibrator(defaults())
    Drive(cal, seed=7).pairs(60)
    summary = cal.stats.summary()
    assert summary["converged"]
    got = Publication().update(summary, 1.0, hold=hold)
    assert (got is None) == hold


def test_a_slow_drift_is_followed_by_segments_within_a_tenth_of_a_degree():
    """1 deg over 5 minutes (twice the issue's rate): each time the yaw has moved by about a detectable
    step a segment closes, and the running estimate stays within 0.15 deg of the truth."""
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=11)
    drive.pairs(120)
    errors = []
    for k in range(1200):
        yaw = OLD[2] + math.radians(1.0) * k / 1200
        drive.pairs(1, (OLD[0], OLD[1], yaw))
        errors.append(abs(math.degrees(math.remainder(cal.stats.estimate[2] - yaw, 2 * math.pi))))
    assert len(cal.changes) >= 3 and all(c["axis"] == "yaw" for c in cal.changes)
    assert max(errors) < 0.15


def test_a_drift_of_a_degree_in_ten_minutes_is_reported_with_its_rate_and_followed():
    """The issue's rate, 0.1 deg a minute, on registrations scattered by 0.07 deg in yaw (an image-level
    street's or campus's: 0.04-0.09 deg): the drift test names it within 2 minutes, with its rate, and
    the segments it closes keep the running estimate within 0.15 deg of the mount over 5 minutes."""
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=13, yaw_noise=0.07)
    drive.pairs(120)
    start, errors = drive.stamp(), []
    for k in range(1200):
        yaw = OLD[2] + math.radians(0.1) * k / 240
        drive.pairs(1, (OLD[0], OLD[1], yaw))
        errors.append(abs(math.degrees(math.remainder(cal.stats.estimate[2] - yaw, 2 * math.pi))))
    changes = cal.result()["changes"]
    first = changes[0]
    assert first["cause"] == "drift" and first["axis"] == "yaw" and first["stamp"] - start < 120.0
    assert math.degrees(first["rate_per_minute"]["yaw"]) == pytest.approx(0.1, rel=0.4)
    assert "drifts (yaw by +0.0" in describe(first) and "deg a minute" in describe(first)
    assert len(changes) >= 2 and max(errors) < 0.15


def test_an_alarm_the_pairs_after_it_do_not_confirm_is_undone_and_a_real_one_stays():
    cal = Calibrator(defaults())
    drive = Drive(cal, seed=12)
    drive.pairs(120)
    drive.pairs(10, (OLD[0], OLD[1] + 0.05, OLD[2]))  # 2.5 s of a scene that pulls y by 5 scatters: an alarm
    assert cal.alarms == 1 and cal.changes
    drive.pairs(60)  # and the pairs after it agree with the estimate before it again
    r = cal.result()
    assert cal.alarms == 1 and not r["changes"] and len(r["segments"]) == 1 and len(r["changes_undone"]) == 1
    assert r["pairs_used"] == 190 - 8 and _near((r["x"], r["y"], r["yaw"]), OLD) and r["converged"]  # all but the bootstrap's
    # a step that stays is confirmed by the pairs after it
    drive.pairs(80, NEW)
    assert len(cal.changes) == 1 and "confirmed" in cal.changes[0] and _near(cal.stats.estimate, NEW)

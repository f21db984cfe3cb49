"""Never confidently wrong: on simulated drives with ground truth that vary the radar's latency, the
speed, straight and turning roads, the rig and a place with little structure, ``converged``
appears only with the truth within 5 cm and within 3 standard errors on each axis (and the time
offset within 3 of its own)."""
import math

import numpy as np
import pytest

from radar_lidar_calib.calibration_benchmark import drive_samples, run_configuration
from radar_lidar_calib.config import defaults
from radar_lidar_calib.datasets.simulator import SimConfig
from radar_lidar_calib.statistics import wrap

DRIVES = {
    # 30 s of the open campus, the radar 0.9 m ahead of the LiDAR and 50 ms early: converges with room
    # to spare (standard errors 1.5-1.6 cm against the rule's 2 cm, on processors with and without AVX-512)
    "early_converging": "sim:open_campus:71:30:forward:radar_latency=-0.05",
    # turns, 7-12 m/s, the radar 80 ms late
    "late_turning": "sim:street_canyon:41:15:mulran:radar_latency=0.08",
    # fast, sideways radar, stamped early
    "early_fast": "sim:parking_lot:42:12:sideways:radar_latency=-0.05:speed=15:max_speed=15",
    # slow, a radar 3 m from the LiDAR
    "slow_large_offset": "sim:open_campus:43:16:large_offset:radar_latency=0.02:speed=3:stops=0",
    # straight at one speed: the offset cannot be told from the along-track translation
    "straight_constant": "sim:street_canyon:5:12:forward:radar_latency=0.04:speed=10:stops=0:start=40",
    # a country road with sparse poles and a rail: registrations scatter widely and are biased across it
    "feature_poor": "sim:feature_poor_road:34:30:mulran",
}


def _calibrate(spec):
    samples, params, truth = drive_samples(spec, defaults())
    result, _ = run_configuration(samples, params, None, "mi")
    c = SimConfig.from_spec(spec)
    err = np.array([result["x"] - truth[0], result["y"] - truth[1], float(wrap(result["yaw"] - truth[2]))])
    se = np.array([result["standard_error"][k] for k in ("x", "y", "yaw")])
    return result, err, se, result["time_offset"] - (c.radar_time_offset - c.lidar_time_offset)


@pytest.mark.parametrize("name", list(DRIVES))
def test_converged_only_when_right(name):
    result, err, se, tau_err = _calibrate(DRIVES[name])
    info = (f"{name}: error {np.round(100 * err[:2], 1)} cm {math.degrees(err[2]):+.3f} deg, se {np.round(100 * se[:2], 1)}"
            f" cm {math.degrees(se[2]):.3f} deg, time offset error {1e3 * tau_err:+.1f} ms +- "
            f"{1e3 * result['time_offset_std']:.1f}, converged {result['converged']}, {result['advice']}")
    if name != "feature_poor":  # where the registrations hold, every pair counts
        assert result["pairs_used"] >= 0.9 * result["pairs_total"], info
    if result["time_offset_observable"]:
        assert abs(tau_err) <= 3 * result["time_offset_std"], info
    if result["converged"]:
        assert np.all(np.abs(err[:2]) < 0.05) and np.all(np.abs(err) <= 3 * se), info
        assert abs(tau_err) <= 3 * result["time_offset_std"], info
    if name == "early_converging":
        assert result["converged"] and abs(tau_err) < 0.005, info
    if name == "late_turning":  # the motion tells the offset: estimated, and the extrinsic with it
        assert result["time_offset_observable"] and abs(tau_err) < 0.01, info
        assert np.all(np.abs(err[:2]) < 0.06) and abs(math.degrees(err[2])) < 0.2, info
        # once known, the front end compensates it: the last pairs were drawn at the radar data's time
        tau = SimConfig.from_spec(DRIVES[name]).radar_time_offset
        last = [p.get("time_offset", 0.0) for p in result["pairs"][-10:]]
        assert np.all(np.abs(np.array(last) - tau) < 0.01), (info, last)
    if name in ("straight_constant", "slow_large_offset"):  # it cannot, and says so
        assert not result["converged"] and not result["time_offset_observable"], info
        assert result["time_offset_std"] == pytest.approx(0.1) and "vary the speed, or turn" in result["advice"], info
        along = 1 if name == "slow_large_offset" else 0  # the LiDAR's forward axis: +y (yaw 90 deg), +x
        assert se[along] >= abs(err[along]), info  # the along-track std covers the error
    if name == "feature_poor":  # not converged, and said why: more of this road cannot narrow it
        assert not result["converged"] and "cannot fall below the limits here" in result["advice"], info
        # the pairs of a long bootstrap, but its last 16, are not drawn again; most of the others count
        # (here 65-69 of 92: the rest land over 1 m from the running estimate, outside the gate; a
        # bootstrap that ends on a wrong mounting gates out most of them: 22 of 71 once)
        drawable = result["pairs_total"] - (result["bootstrap_pairs"] - result["pairs_redrawn"])
        assert result["pairs_used"] >= 0.6 * drawable, info
    if name == "straight_constant":
        assert abs(err[0]) > 0.25, info  # 40 ms at 10 m/s: the data alone put it 0.4 m along the track

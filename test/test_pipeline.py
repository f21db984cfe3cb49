"""The Calibrator end to end on a simulated drive: the bootstrap of the radar's mounting, and the estimate."""
import json

import numpy as np

from radar_lidar_calib.cli import main
from radar_lidar_calib.config import defaults
from radar_lidar_calib.datasets.recording import write_recording
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
from radar_lidar_calib.datasets.sources import simulation_samples
from radar_lidar_calib.pipeline import Calibrator
from radar_lidar_calib.transforms import planar


def test_the_bootstrap_finds_the_mounting_and_the_deskewed_pairs_the_extrinsic(tmp_path, capsys):
    sim = Simulation(SimConfig(scene="street_canyon", duration=12.0, seed=11))
    truth = planar(sim.rig.T_lidar_radar)
    params = {**defaults(), **sim.parameters()}
    cal = Calibrator(params, None, "mi")
    for sensor, sample in simulation_samples(sim, pairable_only=0.05):
        cal.add(sensor, sample)
    cal.flush()
    r = cal.result()
    # without its mounting the radar cannot be deskewed, and a raw sweep lags v T / 2 (about 1.5 m here)
    assert cal.boot_estimate[0] - truth[0] > 0.8 and abs(np.degrees(cal.boot_estimate[2] - truth[2])) < 0.5
    assert r["bootstrap_pairs"] == 8 and r["pairs_used"] >= 30 and r["pairs_total"] == len(r["pairs"])
    assert abs(r["x"] - truth[0]) < 0.1 and abs(r["y"] - truth[1]) < 0.05
    assert abs(np.degrees(r["yaw"] - truth[2])) < 0.3
    assert r["parent_frame"] == "lidar" and r["child_frame"] == "radar"
    assert set(r["deskew_modes"]) == {"imu+odometry"} and sum(r["deskew_modes"].values()) == r["pairs_total"]
    # the same through the command line, from a bag
    write_recording(Simulation(SimConfig(scene="street_canyon", duration=4.0, seed=11)), tmp_path / "rec", "mcap",
                    progress=False)
    assert main(["calibrate", str(tmp_path / "rec" / "bag"), "--config", str(tmp_path / "rec" / "params.yaml"),
                 "--output", str(tmp_path / "result.json"), "--quiet"]) == 0
    out = json.loads((tmp_path / "result.json").read_text())
    assert {"x", "y", "yaw", "std", "covariance", "pairs_used", "pairs_total", "converged", "parent_frame",
            "child_frame", "pairs"} <= set(out)
    assert "T_lidar_radar" in capsys.readouterr().out

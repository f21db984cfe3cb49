"""The Calibrator end to end on a simulated drive: the bootstrap of the radar's mounting, and the estimate."""
import json

import numpy as np
import pytest

from radar_lidar_calib.cli import main
from radar_lidar_calib.config import defaults
from radar_lidar_calib.datasets.recording import write_recording
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
from radar_lidar_calib.datasets.sources import simulation_samples
from radar_lidar_calib.pipeline import Calibrator, REDRAWN
from radar_lidar_calib.transforms import planar


def _calibrated(sim) -> Calibrator:
    """A Calibrator (raw radar, MI, default parameters) fed ``sim``'s measurements."""
    cal = Calibrator({**defaults(), **sim.parameters()}, None, "mi")
    for sensor, sample in simulation_samples(sim, pairable_only=0.05):
        cal.add(sensor, sample)
    cal.flush()
    return cal


def test_the_bootstrap_finds_the_mounting_and_the_deskewed_pairs_the_extrinsic(tmp_path, capsys):
    sim = Simulation(SimConfig(scene="street_canyon", duration=12.0, seed=11))
    truth = planar(sim.rig.T_lidar_radar)
    cal = _calibrated(sim)
    r = cal.result()
    # without its mounting the radar cannot be deskewed, and a raw sweep lags v T / 2 (about 1.5 m here) ...
    boot = [p for p in r["pairs"] if p.get("reason", "").startswith("bootstrap")]
    assert len(boot) == 8 and np.median([p["x"] for p in boot]) - truth[0] > 0.8
    # ... which the bootstrap's estimate takes out, with the pairs' own motion
    assert abs(cal.boot_estimate[0] - truth[0]) < 0.3 and abs(np.degrees(cal.boot_estimate[2] - truth[2])) < 0.5
    # every pair counts: the bootstrap's pairs are drawn again deskewed and registered with the rest
    assert r["bootstrap_pairs"] == 8 and r["pairs_redrawn"] == 8
    assert r["pairs_total"] == len(r["pairs"]) - r["pairs_redrawn"] and r["pairs_used"] >= r["pairs_total"] - 2
    # x: within its own std (on this 12 s drive x and the time offset are hard to tell apart: the std is
    # about 8 cm, and a change of a few radar BEV pixels' rounding moves x between 0.01 and 0.10 m)
    assert r["std"]["x"] < 0.1 and abs(r["x"] - truth[0]) < 2 * r["std"]["x"] and abs(r["y"] - truth[1]) < 0.05
    assert abs(np.degrees(r["yaw"] - truth[2])) < 0.3
    assert r["parent_frame"] == "lidar" and r["child_frame"] == "radar"
    assert set(r["deskew_modes"]) == {"imu+odometry"} and sum(r["deskew_modes"].values()) == r["pairs_total"]
    # the same through the command line, from a bag
    write_recording(Simulation(SimConfig(scene="street_canyon", duration=4.0, seed=11)), tmp_path / "rec", "mcap",
                    progress=False)
    assert main(["calibrate", str(tmp_path / "rec" / "bag"), "--config", str(tmp_path / "rec" / "params.yaml"),
                 "--output", str(tmp_path / "result.json"), "--plots", str(tmp_path / "plots"), "--quiet"]) == 0
    out = json.loads((tmp_path / "result.json").read_text())
    assert {"x", "y", "yaw", "std", "covariance", "pairs_used", "pairs_total", "converged", "parent_frame",
            "child_frame", "pairs"} <= set(out)
    # the command's own estimate, against the truth (measured: +5.2 cm, +1.1 cm, +0.04 deg from 15 pairs)
    err = np.array([out["x"] - truth[0], out["y"] - truth[1], np.degrees(np.angle(np.exp(1j * (out["yaw"] - truth[2]))))])
    assert abs(err[0]) < 0.12 and abs(err[1]) < 0.06 and abs(err[2]) < 0.2, err
    assert out["pairs_used"] >= 12 and np.all(np.abs(err[:2]) < 3 * np.array([out["std"]["x"], out["std"]["y"]]))
    printed = capsys.readouterr().out
    assert "T_lidar_radar" in printed and "ground truth:  x = 0.2041 m" in printed  # found beside the bag
    assert f"T_lidar_radar: x = {out['x']:.4f} m, y = {out['y']:.4f} m" in printed  # it prints what it wrote
    # beside it, the forms users paste (test_publication parses them): what it estimated, not converged here
    joint = (tmp_path / "result.urdf.xacro").read_text()
    assert f'xyz="{out["x"]!r} {out["y"]!r} 0.0"' in joint and "(not converged)" in joint
    assert (tmp_path / "result_sensor_kit_calibration.yaml").is_file() and "export: " in printed
    assert f"--x {out['x']!r}" in (tmp_path / "result_static_transform_publisher.sh").read_text()
    import cv2

    for name in ("pairs.png", "convergence.png", "overlay.png"):
        image = cv2.imread(str(tmp_path / "plots" / name))
        assert image is not None and image.shape[0] > 300 and image.std() > 5, name


def test_running_estimates_replay_the_statistics_median():
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.plots import overlay_image, running_estimates

    pairs = [{"stamp": float(t), "x": x, "y": 0.0, "yaw": np.pi - 0.01 * (t % 2), "accepted": t != 2, "score": 1}
             for t, x in enumerate([0.1, 0.3, 9.0, 0.2])]
    t, est, se = running_estimates({"pairs": pairs})
    assert list(t) == [0.0, 1.0, 3.0]  # the rejected pair is not in the running estimate
    assert est[:, 0] == pytest.approx([0.1, 0.2, 0.2]) and np.all(np.abs(est[:, 2]) > 3.1)
    assert np.isnan(se[0, 0]) and se[-1, 0] == pytest.approx(np.std([0.1, 0.3, 0.2], ddof=1) / np.sqrt(3))
    # Fig. 8 colours: LiDAR pink, radar (warped into the LiDAR frame) green, agreement white
    grid = BevGrid(40, 40, 1.0)
    img = np.zeros((40, 40), np.float32)
    img[10, 20] = 1.0
    over = overlay_image(img, img, grid, (0.0, 0.0, 0.0))
    assert tuple(over[10, 20]) == (255, 255, 255) and over.sum() == 3 * 255
    shifted = overlay_image(img, img, grid, (-2.0, 0.0, 0.0))  # the radar 2 m back: 2 rows down
    assert tuple(shifted[10, 20]) == (255, 0, 255) and tuple(shifted[12, 20]) == (0, 255, 0)


def test_benchmark_calibration_rows_against_the_ground_truth(tmp_path):
    out = tmp_path / "t4"
    assert main(["benchmark-calibration", "sim:open_campus:3:4", "--translators", "none,median", "--methods",
                 "phase", "--deskew", "both", "--out", str(out)]) == 0
    lines = (out / "table.md").read_text().splitlines()
    assert len(lines) == 2 + 4 and "| sim:open_campus:3:4 | median | phase | off |" in "\n".join(lines)
    import csv

    rows = list(csv.DictReader((out / "table.csv").open()))
    assert len(rows) == 4 and all(int(r["pairs_total"]) >= 12 for r in rows)
    truth_x = 0.2041
    for r in rows:  # the error is the robust estimate minus the truth: near the mean minus the truth
        assert int(r["pairs_used"]) >= 3, r
        assert float(r["err_x"]) == pytest.approx(float(r["mean_x"]) - truth_x, abs=0.3)
    on = [r for r in rows if r["deskew"] == "True"]
    off = [r for r in rows if r["deskew"] == "False"]
    assert len(on) == len(off) == 2
    for r in on:  # deskewed: within about 2 standard errors of a 15-pair drive (measured: 11 cm, 4 cm, 0.11 deg)
        assert abs(float(r["err_x"])) < 0.15 and abs(float(r["err_y"])) < 0.08, r
        assert abs(float(r["err_yaw_deg"])) < 0.2 and r["deskew_modes"] == f"imu+odometry:{r['pairs_total']}", r
    for r in off:  # really not deskewed: every pair drawn raw, and the raw sweeps' lag in x (measured 1.6 m)
        assert r["deskew_modes"] == f"none:{r['pairs_total']}" and float(r["err_x"]) > 1.0, r


def test_a_short_recording_uses_its_bootstrap_pairs_too():
    """12 pairs: those that found the mounting (8 that agree, or more registrations when some did
    not), and those drawn before it was found (the last pairs of a recording come at once, when it
    ends), are registered again, deskewed, and count."""
    sim = Simulation(SimConfig(scene="parking_lot", duration=3.25, seed=12))
    r = _calibrated(sim).result()
    assert r["pairs_total"] == 12 and 8 <= r["bootstrap_pairs"] <= 12, r["bootstrap_pairs"]
    raw = [p for p in r["pairs"] if p.get("reason", "").startswith(("bootstrap", "radar not deskewed"))]
    assert all(p["reason"].endswith(REDRAWN) for p in raw), [p["reason"] for p in raw]  # each drawn again
    assert len(raw) == r["pairs_redrawn"] >= r["bootstrap_pairs"] and len(r["pairs"]) == 12 + len(raw)
    assert r["pairs_used"] >= 11, r["pairs_used"]
    assert not r["converged"]  # 12 pairs are fewer than the rule's 20
    truth = planar(sim.rig.T_lidar_radar)
    assert abs(r["x"] - truth[0]) < 0.15 and abs(r["y"] - truth[1]) < 0.1


def test_a_held_start_keeps_the_translation_where_the_place_repeats_itself():
    """A held start (the running estimate's) takes its own translation where phase correlation
    peaks farther than the search window from it (on a road of regular poles: the next pole along),
    scored by the NCC there; a free one (a guess, the bootstrap) takes the peak wherever it is."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.pipeline import coarse_registration, held, Start
    from radar_lidar_calib.register import ncc, warp

    grid = BevGrid(300, 300, 0.5)
    rng = np.random.default_rng(4)
    radar = np.zeros((300, 300), np.float32)
    radar[rng.integers(40, 260, 300), rng.integers(40, 260, 300)] = 1.0
    radar = np.maximum(radar, np.roll(radar, 1, 0))
    truth = (0.5, -1.0, np.radians(-178.8))
    lidar = warp(radar, grid, *truth)
    window = (1.5, 1.5, np.radians(3.0))
    far = (truth[0] + 20.0, truth[1], truth[2])
    peak = coarse_registration(radar, lidar, grid, Start(*far), np.pi)
    assert np.allclose([peak.x, peak.y], truth[:2], atol=0.3) and peak.method == "phase"
    assert held(peak, Start(*far, hold=False), window, radar, lidar, grid) is peak
    kept = held(peak, Start(*far), window, radar, lidar, grid)
    assert kept.method == "phase at the start" and (kept.x, kept.y, kept.yaw) == (*far[:2], peak.yaw)
    assert kept.score == pytest.approx(ncc(warp(radar, grid, *far[:2], peak.yaw), lidar)) and kept.score < 0.5 * peak.score
    assert held(peak, far, window, radar, lidar, grid) == kept  # a plain (x, y, yaw) holds
    assert held(peak, Start(truth[0] + 1.0, truth[1] - 1.0, truth[2]), window, radar, lidar, grid) is peak
    assert held(peak, None, window, radar, lidar, grid) is peak

"""Deskew time: a 130k-point LiDAR cloud and a 400 x 3360 radar scan (goal: under 20 ms each).

    .venv/bin/python bench/bench_deskew.py

The trajectory is a B-spline through 100 Hz poses (what the fusion gives); the LiDAR cloud is
two simulated OS1-64 turns' worth of points with continuous (Velodyne-like) times, the radar
scan a simulated CIR204-H sweep deskewed into a 300 x 300 BEV. Also times the trajectory
window itself (gtsam fusion already fed).
"""
from __future__ import annotations

from pathlib import Path
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.bev import BevGrid  # noqa: E402
from radar_lidar_calib.datasets.deskew_check import estimator_for  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.deskew import deskew_points, deskew_radar_bev  # noqa: E402


def median_ms(fn, n=20):
    fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> int:
    print(f"machine: {platform.machine()}, {__import__('os').cpu_count()} cores, numpy {np.__version__}")
    sim = Simulation(SimConfig(duration=4.0, seed=0))
    est = estimator_for(sim, True, True)
    scans = [sim.lidar_scan(k) for k in (20, 21, 22)]
    xyz = np.vstack([s.xyz[np.isfinite(s.xyz[:, 0])] for s in scans])[:130_000]
    t0 = scans[1].stamp
    times = t0 + np.sort(np.random.default_rng(0).uniform(0, 0.1, len(xyz)))  # continuous, per point
    window = est.window(t0, t0 + 0.1)
    T = sim.rig.T_base("lidar")
    print(f"trajectory window (B-spline over the fused poses of a 0.1 s turn): "
          f"{median_ms(lambda: est.window(t0, t0 + 0.1)):.2f} ms")
    print(f"LiDAR deskew, {len(xyz)} points: {median_ms(lambda: deskew_points(xyz, times, window, T, t0)):.2f} ms")
    radar = sim.radar_scan(8)
    w = est.window(float(radar.times.min()), float(radar.times.max()))
    grid = BevGrid(300, 300, 0.5)
    ms = median_ms(lambda: deskew_radar_bev(radar, w, sim.rig.T_base("radar"), grid))
    print(f"radar deskew to a 300 x 300 BEV, {radar.intensity.shape[0]} x {radar.intensity.shape[1]}: {ms:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""LiDAR odometry (KISS-ICP through :class:`radar_lidar_calib.lidar_odometry.LidarOdometry`): time per
cloud and accuracy (goal: under 30 ms per cloud on 2 cores).

    .venv/bin/python bench/bench_odometry.py [--seconds 6]

- a simulated OS1-64 drive (64 x 1024 clouds, ``street_canyon``, seed 11, 10 m/s and more): ms per
  cloud and the error of each scan-to-scan motion against the ground truth, along and across;
- the RADIATE sample's HDL-32E clouds (``../shared/data/radiate``, when there): ms per cloud and
  the speed it finds (the drive is at about 10 m/s);
- KISS-ICP with its own defaults on the same clouds, for comparison.
The warm-up's second pass is timed apart (once per run).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.datasets.samples import shared_data_dir  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.lidar_odometry import LidarOdometry  # noqa: E402
from radar_lidar_calib.transforms import inverse, planar  # noqa: E402


def run(scans, odometry) -> tuple[list[float], list]:
    times, poses = [], []
    for scan in scans:
        t0 = time.perf_counter()
        out = odometry.add(scan)
        times.append(time.perf_counter() - t0)
        poses += out
    return times, poses


def kiss_defaults(T_body_lidar):
    """LidarOdometry with KISS-ICP's own map and convergence settings (1 m voxels of 20 points, 1e-4)."""
    odo = LidarOdometry(T_body_lidar, max_points=10 ** 9)
    odo.config.mapping.voxel_size, odo.config.mapping.max_points_per_voxel = 1.0, 20
    odo.config.registration.convergence_criterion = 1e-4
    odo._icp = odo._new()
    return odo


def report(name, times, warmup) -> None:
    steady = np.array(times[warmup:]) * 1e3
    print(f"{name}: {np.median(steady):.1f} ms per cloud (median; p90 {np.percentile(steady, 90):.1f}), "
          f"the warm-up's second pass {1e3 * times[warmup - 1]:.0f} ms once")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()}, {__import__('os').cpu_count()} cores")
    sim = Simulation(SimConfig.from_spec(f"sim:street_canyon:11:{args.seconds}"))
    scans = []
    for k in range(sim.lidar_count):
        s = sim.lidar_scan(k)
        ok = np.isfinite(s.xyz[:, 0])
        s.xyz, s.intensity, s.times = s.xyz[ok], s.intensity[ok], s.times[ok]
        scans.append(s)
    T_bl = sim.rig.T_base("lidar")
    for name, odo in (("package settings", LidarOdometry(T_bl)), ("KISS-ICP defaults", kiss_defaults(T_bl))):
        times, poses = run(scans, odo)
        report(f"simulated OS1-64 ({len(scans[0])} points), {name}", times, odo.warmup)
        st = np.array([p.stamp for p in poses]) - sim.start
        est = np.array([p.T_frame_child for p in poses])
        true = sim.drive.pose(st)
        err = planar(inverse(est[:-1]) @ est[1:]) - planar(inverse(true[:-1]) @ true[1:])
        print(f"  scan-to-scan error (body frame): along {100 * np.median(np.abs(err[:, 0])):.1f} cm median, "
              f"{100 * np.percentile(np.abs(err[:, 0]), 90):.1f} cm p90; across "
              f"{100 * np.median(np.abs(err[:, 1])):.1f} cm; yaw {np.degrees(np.median(np.abs(err[:, 2]))):.3f} deg")
    root = shared_data_dir()
    if root is not None and (root / "radiate" / "velo_lidar").is_dir():
        from radar_lidar_calib.datasets.radiate import radiate_samples

        clouds = [s for sensor, s in radiate_samples(root / "radiate") if sensor == "lidar"]
        for name, odo in (("package settings", LidarOdometry()), ("KISS-ICP defaults", kiss_defaults(np.eye(4)))):
            times, poses = run(clouds, odo)
            report(f"RADIATE HDL-32E ({len(clouds[0])} points), {name}", times, odo.warmup)
            p = np.array([q.T_frame_child[:3, 3] for q in poses])
            speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff([q.stamp for q in poses])
            print(f"  speed {np.median(speed):.2f} m/s median ({np.percentile(speed, 10):.2f} .. "
                  f"{np.percentile(speed, 90):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

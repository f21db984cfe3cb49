"""Benchmark: polar-to-Cartesian BEV (both propagations) and LiDAR BEV. Run by hand: `make bench`.

Times a 400 x 3360 MulRan-layout scan (the demo scene's) into the default 300 x 300 x 0.5 m
grid, and a 130k-point cloud (KITTI sample points, repeated with jitter, or random points
when ../shared/data is absent). "warm" is the steady state of a running node (the geometry
tables are cached per sensor); "cold" includes building them (the first scan of a sensor).
Prints a markdown table for docs/benchmarks.md.
"""
from __future__ import annotations

import platform
import statistics
import time

import numpy as np

from radar_lidar_calib import radar
from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.datasets import samples, synthetic
from radar_lidar_calib.lidar import (lidar_bev, LidarBevStyle, LidarScan, pointcloud2_message, read_lidar_file,
                                     scan_from_pointcloud2)
from radar_lidar_calib.messages import message_types


def median_ms(fn, repeats=50, setup=None):
    times = []
    for _ in range(repeats):
        if setup:
            setup()
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def cloud_130k() -> np.ndarray:
    files = samples.sample_files().get("kitti", [])
    rng = np.random.default_rng(0)
    if files:
        pts = read_lidar_file(files[0]).xyz
        reps = int(np.ceil(130_000 / len(pts)))
        pts = np.vstack([pts + rng.normal(0, 0.02, pts.shape) for _ in range(reps)])[:130_000]
        return pts
    return np.c_[rng.uniform(-80, 80, (130_000, 2)), rng.uniform(-2, 3, 130_000)]


def main():
    grid = BevGrid()
    scan = synthetic.radar_scan(synthetic.demo_scene(), radar.PRESETS["mulran"])
    assert scan.intensity.shape == (400, 3360)
    clear = lambda: (radar._FORWARD_TABLES.items.clear(), radar._BACKWARD_MAPS.items.clear())  # noqa: E731
    rows = [
        ("radar forward propagation, warm", median_ms(lambda: radar.polar_to_bev(scan, grid, "forward"))),
        ("radar backward propagation, warm", median_ms(lambda: radar.polar_to_bev(scan, grid, "backward"))),
        ("radar forward propagation, cold", median_ms(lambda: radar.polar_to_bev(scan, grid, "forward"), 10, clear)),
        ("radar backward propagation, cold", median_ms(lambda: radar.polar_to_bev(scan, grid, "backward"), 10, clear)),
    ]
    xyz = cloud_130k()
    rows.append((f"LiDAR BEV, {len(xyz) // 1000}k points", median_ms(lambda: lidar_bev(xyz, grid, LidarBevStyle()))))
    cloud = LidarScan(xyz, np.zeros(len(xyz), np.float32), np.zeros(len(xyz)), 0.0)
    msg = pointcloud2_message(cloud, message_types("rosbags"), "t", point_step=32)
    rows.append((f"PointCloud2 decode, {len(xyz) // 1000}k points", median_ms(lambda: scan_from_pointcloud2(msg))))
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"{__import__('os').cpu_count()} cores, numpy {np.__version__}")
    n_bins = radar.bins_in_grid(scan, grid)
    order, starts, _ = radar._forward_table(scan, grid, n_bins)
    print(f"forward propagation: {np.diff(np.r_[starts, order.size]).max()} samples in the busiest cell")
    print("| stage | median ms |\n|---|---|")
    for name, ms in rows:
        print(f"| {name} | {ms:.2f} |")


if __name__ == "__main__":
    main()

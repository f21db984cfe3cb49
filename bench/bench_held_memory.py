"""A LiDAR cloud's work in a node process (decode, deskew, BEV) under glibc's own malloc policy and
under :func:`~radar_lidar_calib.nodes.common.held_working_set` (what the BEV and trajectory nodes
start with): CPU per cloud and resident memory, each policy in its own process, in turn.

    .venv/bin/python bench/bench_held_memory.py [--seconds 20] [--rounds 2]

The clouds: 40 simulated OS1-64 turns of the street canyon drive, two turns each (131 072 points,
as bench/soak.py sends them), as sensor_msgs/PointCloud2 (rosbags' classes: no ROS needed).
Resident memory is sampled after every cloud: its range after the first 50 clouds shows whether
the process holds its working set or gives it back and faults it in again.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def run(policy: str, seconds: float) -> dict:
    """In this process: ``policy`` (glibc | held) set first, then clouds for ``seconds``."""
    if policy == "held":
        from radar_lidar_calib.nodes.common import held_working_set

        assert held_working_set(), "not glibc"
    from memory_common import status_mb

    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.deskew_check import estimator_for
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import MessageDecoder
    from radar_lidar_calib.deskew import deskewed_lidar_bev
    from radar_lidar_calib.lidar import LidarBevStyle, LidarScan, pointcloud2_message
    from radar_lidar_calib.messages import message_types

    sim = Simulation(SimConfig(scene="street_canyon", duration=5.0, seed=3))
    est = estimator_for(sim, True, True)
    params = defaults()
    types = message_types("rosbags")
    msgs = []
    for k in range(5, 45):
        a, b = sim.lidar_scan(k), sim.lidar_scan(k + 1)
        xyz = np.vstack([a.xyz, b.xyz])[:131_072]
        times = a.stamp + 0.5 * (np.concatenate([a.times - a.stamp, b.times - a.stamp])[: len(xyz)])
        ok = np.isfinite(xyz[:, 0])
        msgs.append(pointcloud2_message(LidarScan(np.where(ok[:, None], xyz, 0.0), np.ones(len(xyz), np.float32),
                                                  np.where(ok, times, a.stamp), a.stamp, "lidar"), types))
    decode, grid, style = MessageDecoder(params), BevGrid.from_params(params), LidarBevStyle.from_params(params)
    T = sim.rig.T_base("lidar")

    def one(msg):
        scan = decode("lidar", msg, "/lidar/points")
        window = est.window(float(scan.times.min()), float(scan.times.max()))
        deskewed_lidar_bev(scan, window, T, grid, style, scan.stamp, float(params["deskew.time_resolution"]))

    rss, n = [], 0
    for msg in msgs[:10]:
        one(msg)
    c0, t0 = time.process_time(), time.monotonic()
    while time.monotonic() - t0 < seconds:
        for msg in msgs:
            one(msg)
            n += 1
            rss.append(status_mb())
    later = rss[50:] or rss
    return {"policy": policy, "clouds": n, "cpu_ms_per_cloud": 1e3 * (time.process_time() - c0) / n,
            "rss_mb_min": min(later), "rss_mb_max": max(later)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", choices=("glibc", "held"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(run(args.child, args.seconds)))
        return 0
    print("| policy | clouds | CPU ms per cloud | resident MB after 50 clouds (min-max) |\n|---|---|---|---|")
    for _ in range(args.rounds):
        for policy in ("glibc", "held"):
            out = subprocess.run([sys.executable, __file__, "--child", policy, "--seconds", str(args.seconds)],
                                 capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {r['policy']} | {r['clouds']} | {r['cpu_ms_per_cloud']:.2f} | "
                  f"{r['rss_mb_min']:.0f}-{r['rss_mb_max']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Deskewing accuracy on simulated drives, per trajectory mode (the table of docs/validation.md).

    .venv/bin/python bench/deskew_accuracy.py [--scene street_canyon] [--seed 0] [--duration 12]

Median errors in cm of every LiDAR point and radar sample from where it truly is (see
radar_lidar_calib/datasets/deskew_check.py), over whole sweeps and over their last 3 % (the
seam), before -> after deskewing.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.datasets.deskew_check import deskew_errors, MODE_INPUTS  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.datasets.world import SCENES  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="street_canyon", choices=SCENES)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--rig", default="mulran")
    args = ap.parse_args(argv)
    sim = Simulation(SimConfig(scene=args.scene, duration=args.duration, seed=args.seed, rig=args.rig))
    lidar = list(range(25, sim.lidar_count - 2, max(1, (sim.lidar_count - 27) // 8)))
    radar = list(range(10, sim.radar_count - 1, max(1, (sim.radar_count - 11) // 6)))
    speed = sim.drive.speed(np.array([sim.lidar_start(k) for k in lidar]))
    print(f"{args.scene}, seed {args.seed}, rig {args.rig}: {len(lidar)} LiDAR turns, {len(radar)} radar sweeps, "
          f"speed {speed.min():.1f}-{speed.max():.1f} m/s\n")
    cm = lambda a, b: f"{100 * a:.1f} -> {100 * b:.1f}"  # noqa: E731
    print("| trajectory | modes reported | LiDAR, all | LiDAR, seam | radar, all | radar, seam |")
    print("|---|---|---|---|---|---|")
    for mode in MODE_INPUTS:
        before, after = deskew_errors(sim, mode, lidar, radar)
        print(f"| {mode} | {', '.join(sorted(after.modes))} | {cm(before.lidar, after.lidar)} | "
              f"{cm(before.lidar_seam, after.lidar_seam)} | {cm(before.radar, after.radar)} | "
              f"{cm(before.radar_seam, after.radar_seam)} |")
    print(f"\nLiDAR range noise: {100 * sim.config.lidar.range_noise:.1f} cm (1 sigma)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

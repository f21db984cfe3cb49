"""Benchmark: the full-circle yaw search (phase correlation for the translation), azimuth
candidates against every 2 deg, on the same 300 x 300 pairs. Run by hand:

    python bench/bench_yaw_search.py [--pairs 6]

Pairs: the first ``--pairs`` of four simulated drives (a scene and rig each: a radar behind the
LiDAR, ahead, 3 m beside it, turned 135 deg), with their truth, and every pair of the RADIATE
sample (real radar and LiDAR; the reference is the drive's calibrated yaw, raw radar, MI) when
../shared/data is there. Prints a markdown table for docs/benchmarks.md: ms per search (median,
p90), phase correlations per search, and the yaw error (median, p90, pairs more than 5 deg off).
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.config import defaults
from radar_lidar_calib.datasets.samples import sample_files
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
from radar_lidar_calib.datasets.sources import recording_samples, simulation_samples
from radar_lidar_calib.pipeline import Calibrator
import radar_lidar_calib.register as register
from radar_lidar_calib.transforms import planar

DRIVES = (("street_canyon", "mulran"), ("open_campus", "forward"), ("parking_lot", "large_offset"),
          ("feature_poor_road", "sideways"))


def kept_pairs(cal: Calibrator, samples) -> list:
    for sensor, sample in samples:
        cal.add(sensor, sample)
    cal.flush()
    return [(p.radar_bev, p.lidar_bev) for p, _ in cal.last_pairs]


def pair_sets(n: int) -> dict:
    """{name: (pairs, reference yaw rad)}."""
    out = {}
    for scene, rig in DRIVES:
        sim = Simulation(SimConfig(scene=scene, duration=1.0 + n / 4, seed=5, rig=rig))
        cal = Calibrator({**defaults(), **sim.parameters()}, None, "phase", keep_pairs=n)
        out[f"simulated {scene}, rig {rig}"] = (kept_pairs(cal, simulation_samples(sim, pairable_only=0.05)),
                                                planar(sim.rig.T_lidar_radar)[2])
    radiate = sample_files().get("radiate")
    if radiate:
        from radar_lidar_calib.datasets.radiate import PARAMETERS

        params = {**defaults(), **PARAMETERS}
        cal = Calibrator(params, None, "mi", keep_pairs=100)
        pairs = kept_pairs(cal, recording_samples(radiate[0], params))
        out["RADIATE (real)"] = (pairs, cal.result()["yaw"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=6, help="pairs per simulated drive")
    args = ap.parse_args()
    grid = BevGrid(300, 300, 0.5)
    p = defaults()
    max_shift = p["calibration.max_lever_arm"] + p["calibration.search_window"]  # as a calibration bounds it
    calls = []
    real, bounded = cv2.phaseCorrelate, register.bounded_shift
    register.cv2.phaseCorrelate = lambda *a: calls.append(1) or real(*a)
    register.bounded_shift = lambda *a: calls.append(1) or bounded(*a)
    print("| pairs | search | n | ms per search (p90) | phase correlations | yaw error deg, median (p90) | > 5 deg |")
    print("|---|---|---|---|---|---|---|")
    for name, (pairs, reference) in pair_sets(args.pairs).items():
        for search in register.SEARCHES:
            ms, err = [], []
            del calls[:]
            for radar, lidar in pairs:
                t = time.perf_counter()
                reg = register.phase_register(radar, lidar, grid, search=search, max_shift=max_shift)
                ms.append(1e3 * (time.perf_counter() - t))
                err.append(abs(np.degrees(np.angle(np.exp(1j * (reg.yaw - reference))))))
            err = np.array(err)
            print(f"| {name} | {search} | {len(pairs)} | {np.median(ms):.1f} ({np.percentile(ms, 90):.1f}) | "
                  f"{len(calls) / len(pairs):.1f} | {np.median(err):.2f} ({np.percentile(err, 90):.2f}) | "
                  f"{int((err > 5).sum())} |", flush=True)


if __name__ == "__main__":
    main()

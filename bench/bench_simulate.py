"""How long the simulator takes: 60 s of driving into an mcap bag (and the cost of each sweep).

    .venv/bin/python bench/bench_simulate.py [--duration 60] [--scene street_canyon] [--format mcap]

Goal (issue 3): 60 s of driving in under 2 minutes on the project's 2-core machine.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import platform
import shutil
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from radar_lidar_calib.datasets.recording import write_recording  # noqa: E402
from radar_lidar_calib.datasets.simulator import SimConfig, Simulation  # noqa: E402
from radar_lidar_calib.datasets.world import SCENES  # noqa: E402


def per_sweep(fn, n):
    times = []
    for k in range(n):
        t = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--scene", default="street_canyon", choices=SCENES)
    ap.add_argument("--format", default="mcap", choices=["mcap", "sqlite3", "mulran"])
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {__import__('os').cpu_count()} cores, "
          f"numpy {np.__version__}")
    sim = Simulation(SimConfig(scene="street_canyon", duration=2.0, seed=0))
    print(f"LiDAR sweep (64 x 1024 rays): {per_sweep(lambda k: sim.lidar_sweep(k + 5), 10):.1f} ms median")
    print(f"radar sweep (400 x 3360, all artefacts): {per_sweep(lambda k: sim.radar_scan(k + 2), 5):.1f} ms median")
    out = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    try:
        t = time.perf_counter()
        sim = Simulation(SimConfig(scene=args.scene, duration=args.duration, seed=0))
        write_recording(sim, out / "rec", args.format, progress=False)
        wall = time.perf_counter() - t
        size = sum(p.stat().st_size for p in (out / "rec").rglob("*") if p.is_file())
        print(f"simulate {args.duration:.0f} s of {args.scene} -> {args.format}: {wall:.1f} s wall "
              f"({wall / args.duration:.2f} s per simulated s), {size / 1e9:.2f} GB; goal 60 s in < 120 s")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

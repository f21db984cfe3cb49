"""What a pair costs the running statistics after n pairs: ``RunningStatistics.add`` and the four
``summary`` calls the calibration node makes per pair (the time-offset compensation, the pose,
the convergence check, /diagnostics), CPU ms per pair, averaged over ``--pairs`` pairs after
``n`` (and one more) were loaded from a state file's worth of measurements (varying speed and turn rate, the
time offset estimated, the node's statistics settings); and what glibc's malloc holds in use
(mallinfo2, native memory included) per pair over them, with the shipped 128 kB mmap threshold.
After the first 1 024 pairs that is the two row arrays' 184 bytes a pair and their room to grow:
before, numpy's cache of freed buffers under 1 kB (7 of each size) fills as the fits' n-byte
temporaries sweep through the sizes, to about 4 MB (``--sweep`` shows it on its own).

    .venv/bin/python bench/bench_statistics.py [--n 1000 10000 144000] [--pairs 400] [--sweep] [--refit-pairs N]
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def measurements(n: int, start: int = 0, seed: int = 0) -> list:
    """``n`` accepted measurements of T_lidar_radar (0.2, 0, -3.12) at 4 Hz from pair ``start`` on,
    each with its twist (speed 2-8 m/s, turn rate +-0.2 rad/s) and 5 cm / 0.1 deg of scatter."""
    from radar_lidar_calib.statistics import Measurement

    rng = np.random.default_rng(seed + start)
    t = 0.25 * np.arange(start, start + n)
    vx, wz = -(5 + 3 * np.sin(t / 20)), 0.2 * np.sin(t / 7)
    noise = rng.normal(size=(n, 3)) * [0.05, 0.05, np.radians(0.1)]
    return [Measurement(float(t[i]), 0.2 + noise[i, 0], noise[i, 1], -3.12 + noise[i, 2], 0.5, True,
                        vx=float(vx[i]), vy=0.0, wz=float(wz[i])) for i in range(n)]


def in_use_bytes() -> float:
    """Bytes glibc's malloc holds in use (its arenas and its mmaps); nan without glibc."""
    import ctypes

    class Mallinfo2(ctypes.Structure):
        _fields_ = [(k, ctypes.c_size_t) for k in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                   "fsmblks", "uordblks", "fordblks", "keepcost")]
    try:
        f = ctypes.CDLL(None).mallinfo2
    except AttributeError:
        return float("nan")
    f.restype = Mallinfo2
    m = f()
    return float(m.uordblks + m.hblkhd)


def numpy_cache_sweep() -> float:
    """MB held in use after making and freeing 8 bool arrays of every size from 1 to 1 099 bytes."""
    before = in_use_bytes()
    for n in range(1, 1100):
        arrays = [np.zeros(n, bool) for _ in range(8)]
        del arrays
    return (in_use_bytes() - before) / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1000, 10000, 144000],
                    help="pairs already in (144 000: 10 h of a 4 Hz radar)")
    ap.add_argument("--pairs", type=int, default=400, help="pairs timed after them")
    ap.add_argument("--sweep", action="store_true", help="also numpy's small-buffer cache on its own")
    ap.add_argument("--refit-pairs", type=int, default=None,
                    help="StatisticsConfig.refit_pairs (a large one: a fit after every pair)")
    args = ap.parse_args()
    from radar_lidar_calib.nodes.common import fixed_mmap_threshold
    from radar_lidar_calib.pipeline import statistics_config
    from radar_lidar_calib.statistics import RunningStatistics

    fixed_mmap_threshold()  # the calibration node's policy
    if args.sweep:
        print(f"numpy's small-buffer cache: {numpy_cache_sweep():+.2f} MB in use after bool arrays of 1-1 099 bytes, "
              "all freed")
    print(f"{'pairs in':>9} {'add ms':>8} {'4 summaries ms':>15} {'fits':>5} {'fitted':>8} {'in use B/pair':>14}")
    for n in args.n:
        config = statistics_config({})
        if args.refit_pairs:
            config.refit_pairs = args.refit_pairs
        stats = RunningStatistics(config)
        stats.load(measurements(n))
        stats.add(measurements(1, start=n)[0])  # the row arrays double here (load made them n long), not below
        new = measurements(args.pairs, start=n + 1)
        fitted, fits = stats.fitted, 0
        add = summ = 0.0
        before = in_use_bytes()
        for m in new:
            m.accepted = False
            t0 = time.process_time()
            stats.add(m)
            t1 = time.process_time()
            for _ in range(4):
                stats.summary()
            summ += time.process_time() - t1
            add += t1 - t0
            fits += stats.fitted != fitted
            fitted = stats.fitted
        grown = (in_use_bytes() - before) / args.pairs
        print(f"{n:>9} {1e3 * add / args.pairs:>8.2f} {1e3 * summ / args.pairs:>15.2f} {fits:>5} {stats.fitted:>8} "
              f"{grown:>14.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

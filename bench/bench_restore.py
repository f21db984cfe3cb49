"""The calibration node's state with N measurements: writing and reading the state file (time and
Python's peak traced memory) and ``Calibrator.restore``, with the accept decisions the state file
keeps (loaded as they are) and without them (a version-1 file without decisions: every measurement
gated again, with a fresh estimate after each; timed on ``--n-gated`` of them, as it grows as n^2).

    .venv/bin/python bench/bench_restore.py [--n 20000] [--n-gated 2000]
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time
import tracemalloc

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def write_version1(path, result: dict, state: dict) -> None:
    """A version-1 state file: the whole document, measurements as YAML lists, through PyYAML
    (``read_state`` still reads it; this writer is here only to measure it)."""
    import yaml

    from radar_lidar_calib.state_file import _clean, _DUMPER

    doc = {"version": 1, "T_lidar_radar": _clean({k: v for k, v in result.items() if k != "pairs"}),
           "state": _clean({**state, "measurements": [[*row[:5], int(row[5])] for row in state["measurements"].tolist()]})}
    Path(path).write_text(yaml.dump(doc, Dumper=_DUMPER, sort_keys=False, default_flow_style=None, width=10_000))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="measurements (20 000: 83 minutes of 4 Hz pairs)")
    ap.add_argument("--n-gated", type=int, default=2000, help="measurements for the restore that gates them again")
    args = ap.parse_args()
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.state_file import read_state, write_state

    rng = np.random.default_rng(0)
    t = np.arange(args.n) * 0.25
    # accepted pairs of a drive at 7.5 - 12.5 m/s (a backwards LiDAR), compensated with the time offset
    rows = np.column_stack([t, 0.2 + 0.05 * rng.normal(size=args.n), 0.02 + 0.05 * rng.normal(size=args.n),
                            -3.12 + 0.002 * rng.normal(size=args.n), np.full(args.n, 0.3), np.ones(args.n),
                            -(10 + 2.5 * np.sin(t / 4)), 0.02 * rng.normal(size=args.n), 0.1 * np.sin(t / 3),
                            np.zeros(args.n)])
    saved = Calibrator(defaults())
    saved.restore({"measurements": rows})
    state = saved.state()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "state.yaml"
        for label, run in (("write", lambda: write_state(path, saved.result(with_pairs=False), saved.state())),
                           ("read", lambda: read_state(path)),
                           ("write version 1 (YAML lists)",
                            lambda: write_version1(path, saved.result(with_pairs=False), saved.state())),
                           ("read version 1", lambda: read_state(path))):
            t = time.perf_counter()
            run()
            wall = time.perf_counter() - t
            tracemalloc.start()
            run()
            peak = tracemalloc.get_traced_memory()[1] / 1e6
            tracemalloc.stop()
            print(f"{label} the state file of {args.n} measurements ({path.stat().st_size / 1e6:.1f} MB): "
                  f"{wall:.2f} s, peak traced {peak:.1f} MB", flush=True)
    few = Calibrator(defaults())
    few.restore({"measurements": rows[: args.n_gated]})
    for label, st, want in (("with the decisions", state, saved),
                            ("gated again (version-1 files without them)",
                             {**state, "measurements": [r[:5] for r in state["measurements"][: args.n_gated]]}, few)):
        cal = Calibrator(defaults())
        t = time.perf_counter()
        cal.restore(st)
        wall = time.perf_counter() - t
        assert cal.result()["pairs_used"] == want.result()["pairs_used"]
        print(f"restore {len(st['measurements'])} measurements, {label}: {wall:.2f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What a restart costs: the time from starting ``calibration_node`` on a state file to its first
published ``~/extrinsic`` (the state file's accepted calibration), for state files of several sizes
(and a node started on a file that is not a state file, which is moved aside: the time until the node runs).

    .venv/bin/python bench/bench_restart.py [--sizes 0 1000 20000] [--repeat 3]

Each state file holds accepted pairs of a simulated-like drive (7.5 - 12.5 m/s, turning now and
then); 20 000 pairs are 83 minutes of a 4 Hz radar. The node runs as its own process with the
package's defaults (node.input scans, no sensor data), and this script listens for the latched
extrinsic with transient-local QoS.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BIN = Path(sys.executable).parent


def state_file(path: Path, n: int) -> Path:
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.publication import FixedParts, from_summary
    from radar_lidar_calib.state_file import write_state

    rng = np.random.default_rng(0)
    t = np.arange(n) * 0.25
    rows = np.column_stack([t, 0.2 + 0.05 * rng.normal(size=n), 0.02 + 0.05 * rng.normal(size=n),
                            -3.12 + 0.002 * rng.normal(size=n), np.full(n, 0.3), np.ones(n),
                            -(10 + 2.5 * np.sin(t / 4)), 0.02 * rng.normal(size=n), 0.1 * np.sin(t / 3), np.zeros(n)])
    cal = Calibrator(defaults())
    cal.restore({"measurements": rows})
    accepted = from_summary(cal.stats.summary(), FixedParts(), "converged", float(t[-1])) if n else None
    return write_state(path, cal.result(with_pairs=False),
                       {**cal.state(), "accepted": accepted.record() if accepted is not None else None})


def first_extrinsic(state: Path, timeout: float = 120.0) -> float:
    """Seconds from the node's start to its first latched extrinsic (nan if none came)."""
    from geometry_msgs.msg import TransformStamped
    import rclpy

    from radar_lidar_calib.nodes.common import latched_qos

    t0 = time.monotonic()
    node = subprocess.Popen([str(BIN / "calibration_node"), "--ros-args", "-p", "node.input:=scans",
                             "-p", f"node.state_file:={state}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    got = []
    rclpy.init()
    listener = rclpy.create_node("restart_bench")
    listener.create_subscription(TransformStamped, "/radar_lidar_calibration/extrinsic",
                                 lambda msg: got.append(time.monotonic()), latched_qos())
    try:
        while not got and time.monotonic() - t0 < timeout and node.poll() is None:
            rclpy.spin_once(listener, timeout_sec=0.05)
    finally:
        listener.destroy_node()
        rclpy.try_shutdown()
        os.killpg(node.pid, signal.SIGINT)
        node.wait(timeout=60)
    return got[0] - t0 if got else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 20000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 40))
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            path = state_file(Path(tmp) / f"state_{n}.yaml", n)
            times = []
            for _ in range(args.repeat):
                state_copy = Path(tmp) / "state.yaml"
                state_copy.write_bytes(path.read_bytes())
                times.append(first_extrinsic(state_copy))
            print(f"{n} measurements ({path.stat().st_size / 1e6:.2f} MB): first extrinsic {np.median(times):.2f} s "
                  f"after the start (median of {len(times)}; {', '.join(f'{t:.2f}' for t in times)})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

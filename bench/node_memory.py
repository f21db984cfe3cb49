"""The calibration node in one process, fed BEVs and poses through its own callbacks (no other
nodes, no transport): its resident memory and Python's traced memory over time, and with
``--trace`` the allocations that grew most (tracemalloc). For issue 8's residual growth.

    .venv/bin/python bench/node_memory.py [--minutes 6] [--trace]

Registration is phase correlation on the raw radar here (its worker is a child process, not
counted), so a pair is cheap and many pairs pass in a few minutes.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time
import tracemalloc

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from memory_common import pose_batch, status_mb, synthetic_bevs  # noqa: E402 (bench/, the script's folder)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=6.0)
    ap.add_argument("--trace", action="store_true", help="tracemalloc: the allocations that grew most")
    ap.add_argument("--trim", type=float, default=0.0,
                    help="call glibc's malloc_trim(0) every TRIM s (0: never): growth that it takes back is "
                         "free memory the heap kept (fragmentation), what stays is held")
    args = ap.parse_args()
    import rclpy

    from radar_lidar_calib.messages import image_message, message_types
    from radar_lidar_calib.nodes.calibration_node import CalibrationNode
    from radar_lidar_calib.nodes.common import fixed_mmap_threshold, release_free_memory

    fixed_mmap_threshold()  # as the executables do
    T = message_types("rclpy")
    rclpy.init(args=["node_memory", "--ros-args", "-p", "calibration.initial_guess:=[0.2, 0.0, -3.12]",
                     "-p", "calibration.translator:=none", "-p", "calibration.method:=phase"])
    node = CalibrationNode()
    lidar, radar = synthetic_bevs(node.grid.shape)
    if args.trace:
        tracemalloc.start(25)
    base, start, k, trimmed = None, time.time(), 0, time.time()
    try:
        while time.time() - start < args.minutes * 60:
            t = 1.6e9 + 0.01 * k  # 100 Hz poses, 20 Hz LiDAR BEVs, 4 Hz radar BEVs
            if k % 5 == 4:  # in batches of 50 ms, as trajectory_node sends them
                node.callbacks["pose"](pose_batch(t, T))
            if k % 5 == 0:
                node.callbacks["lidar_bev"](image_message(lidar, t - 0.05, "lidar", T))
            if k % 25 == 0:
                node.callbacks["radar_bev"](image_message(radar, t, "radar", T))
            if k % 100 == 0:
                time.sleep(0.1)
                if args.trim and time.time() - trimmed > args.trim:
                    release_free_memory()  # as the nodes' trim timer does
                    trimmed = time.time()
            if k % 3000 == 0:
                traced = tracemalloc.get_traced_memory()[0] / 1e6 if args.trace else float("nan")
                print(f"{(time.time() - start) / 60:.1f} min: pairs {node.reg.counts['pairs_processed']}, dropped "
                      f"{node.reg.counts['pairs_dropped']}, RSS {status_mb():.1f} MB, traced {traced:.2f} MB", flush=True)
                if args.trace and k == 6000:
                    base = tracemalloc.take_snapshot()
            k += 1
        if base is not None:
            for stat in tracemalloc.take_snapshot().compare_to(base, "traceback")[:5]:
                print(stat)
                print("\n".join(stat.traceback.format()[-6:]))
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

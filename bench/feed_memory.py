"""Resident memory of one subscriber process fed synthetic BEVs over DDS, to tell the transport from
the node (issue 8): ``--mode bare`` is a bare rclpy subscriber to the calibration node's topics,
``--mode node`` the calibration_node executable itself (MI on the raw radar, state file every 10 s);
``--stalls N`` stops it N times during warm-up (SIGSTOP), so its bounded queues fill early.

    .venv/bin/python bench/feed_memory.py --mode bare|node [--minutes 15] [--domain 42]

A thread here publishes, in real time, a 300 x 300 float32 LiDAR BEV at 20 Hz (360 kB), a radar BEV
at 4 Hz and odometry at 100 Hz (parked: every pair is the same registration, so pairs come fast).
Every 10 s it prints the subscriber's VmRSS and RssAnon (MB), its CPU seconds so far and the node's
pairs_processed. ``--lidar-side 1024`` (bare) makes the LiDAR image 4 MB, a 128k-point cloud's
size: with and without ``RMW_FASTRTPS_USE_QOS_FROM_XML=0`` it gives the CPU the package's Fast
DDS profile costs (a payload allocated per message, not reused).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from memory_common import (cpu_seconds, pose_batch, stall, stall_times, status_mb, stop_processes,  # noqa: E402, I100 (bench/)
                           synthetic_bevs, warm_up_s)

TOPICS = ("/lidar/bev", "/radar/bev", "/radar/bev_raw")


def feed(stop: threading.Event, lidar_side: int = 300) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from radar_lidar_calib.messages import image_message, message_types

    T = message_types("rclpy")
    node = rclpy.create_node("feed_memory_stream")
    qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
    lidar, radar = synthetic_bevs((300, 300))
    if lidar_side != 300:  # a bigger LiDAR image (the bare subscriber only): the transport's cost per MB
        lidar = np.resize(lidar, (lidar_side, lidar_side))
    pub_lidar, pub_radar = (node.create_publisher(T.Image, t, qos) for t in TOPICS[:2])
    pub_pose = node.create_publisher(T.msg("nav_msgs/msg/Path"), "/trajectory/batch", qos)
    t0, k = time.time(), 0
    while not stop.is_set():
        t = t0 + 0.01 * k
        if t > time.time():
            time.sleep(t - time.time())
        if k % 5 == 4:  # 100 Hz poses in batches of 50 ms, as trajectory_node sends them
            pub_pose.publish(pose_batch(t, T))
        if k % 5 == 0:
            pub_lidar.publish(image_message(lidar, t - 0.05, "lidar", T))
        if k % 25 == 0:
            pub_radar.publish(image_message(radar, t, "radar", T))
        k += 1
    node.destroy_node()


def bare_subscriber() -> None:
    """A subscriber that takes every message and keeps nothing (the node's QoS, its trim timer)."""
    import rclpy

    from radar_lidar_calib.messages import message_types
    from radar_lidar_calib.nodes.common import fastdds_profile, fixed_mmap_threshold, release_free_memory, sensor_qos

    fixed_mmap_threshold()
    fastdds_profile()  # as the calibration node's process (RMW_FASTRTPS_USE_QOS_FROM_XML=0: rmw's own defaults)
    rclpy.init()
    T = message_types("rclpy")
    node = rclpy.create_node("feed_memory_bare")
    qos = {"node.sensor_qos": "reliable"}
    for topic in TOPICS:
        node.create_subscription(T.Image, topic, lambda m: np.frombuffer(m.data, np.uint8).sum(), sensor_qos(qos, 20))
    node.create_subscription(T.msg("nav_msgs/msg/Path"), "/trajectory/batch", lambda m: None, sensor_qos(qos, 100))
    node.create_timer(30.0, release_free_memory)
    rclpy.spin(node)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("bare", "node", "_bare_subscriber"), required=True)
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--domain", type=int, default=42, help="ROS_DOMAIN_ID, apart from other runs")
    ap.add_argument("--stalls", type=int, default=0,
                    help="stop the subscriber (SIGSTOP) for STALL_S this many times, from 60 s on, 30 s apart: "
                         "its queues and the transport's then fill to their bounds during warm-up, so what "
                         "grows after is not a high-water mark")
    ap.add_argument("--stall-s", type=float, default=3.0)
    ap.add_argument("--lidar-side", type=int, default=300,
                    help="--mode bare: the LiDAR image's side (1024: 4 MB, a 128k-point cloud's size)")
    args = ap.parse_args()
    if args.mode == "_bare_subscriber":
        bare_subscriber()
        return 0
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    state = Path(tempfile.mkdtemp()) / "state.yaml"
    cmd = [sys.executable, __file__, "--mode", "_bare_subscriber"] if args.mode == "bare" else [
        str(Path(sys.executable).parent / "calibration_node"), "--ros-args",
        "-p", "calibration.initial_guess:=[0.2, 0.0, -3.12]", "-p", "node.sensor_qos:=reliable",
        "-p", f"node.state_file:={state}", "-p", "node.state_period:=10.0"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy

    rclpy.init()
    diag: dict = {}
    listener = rclpy.create_node("feed_memory_listener")
    listener.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
        {kv.key: kv.value for s in m.status for kv in s.values}), 10)
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor()
    executor.add_node(listener)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    stop = threading.Event()
    time.sleep(5)
    feeder = threading.Thread(target=feed, args=(stop, args.lidar_side if args.mode == "bare" else 300), daemon=True)
    feeder.start()
    start = time.monotonic()
    stalls = stall_times(args.stalls)
    samples: list[tuple[float, float]] = []  # (s, VmRSS MB)
    try:
        while time.monotonic() - start < args.minutes * 60 and proc.poll() is None:
            if stalls and time.monotonic() - start >= stalls[0]:
                stalls.pop(0)
                stall(proc.pid, args.stall_s)
            samples.append((time.monotonic() - start, status_mb(proc.pid, "VmRSS")))
            print(f"{samples[-1][0]:6.0f} s  RSS {samples[-1][1]:6.1f} MB  anon "
                  f"{status_mb(proc.pid, 'RssAnon'):6.1f} MB  CPU {cpu_seconds(proc.pid):6.1f} s  "
                  f"pairs {diag.get('pairs_processed', '-')}", flush=True)
            time.sleep(10)
        warm = warm_up_s(args.stalls)
        t, rss = np.array([s for s in samples if s[0] >= warm]).reshape(-1, 2).T
        if len(t) >= 3:
            print(f"after {warm:.0f} s: RSS {rss[0]:.1f} -> {rss[-1]:.1f} MB (min {rss.min():.1f}, max "
                  f"{rss.max():.1f}), slope {np.polyfit(t / 60.0, rss, 1)[0]:+.3f} MB/min", flush=True)
    finally:
        stop.set()
        feeder.join(timeout=10)
        stop_processes([proc], timeout=60)
        executor.shutdown()
        spinner.join(timeout=10)
        listener.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A separate subscriber process for the end-to-end test: waits for the latched
/radar_lidar_calibration/extrinsic, follows /diagnostics until no pair is pending (and at least
MIN_SECONDS have passed, and 2 s since the file DONE exists where one is named: the player has
finished), then prints the last extrinsic and diagnostics (every node's, by name,
in "nodes") as one JSON line, with the CLOCK_MONOTONIC time (s, the same in every process) the first extrinsic came.

    extrinsic_listener.py [TIMEOUT] [MIN_SECONDS] [DONE]"""
import json
import math
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def main():
    timeout = float(sys.argv[1]) if len(sys.argv) > 1 else 120.0
    least = time.monotonic() + (float(sys.argv[2]) if len(sys.argv) > 2 else 0.0)
    done = Path(sys.argv[3]) if len(sys.argv) > 3 else None
    rclpy.init()
    node = rclpy.create_node("extrinsic_listener")
    got = {}
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_tf(msg):
        got.setdefault("first_extrinsic_monotonic", time.monotonic())
        q = msg.transform.rotation
        got["extrinsic"] = {"x": msg.transform.translation.x, "y": msg.transform.translation.y,
                            "yaw": 2 * math.atan2(q.z, q.w), "frame_id": msg.header.frame_id,
                            "child_frame_id": msg.child_frame_id, "count": got.get("extrinsic", {}).get("count", 0) + 1}

    def on_diag(msg):
        for s in msg.status:
            got.setdefault("nodes", {})[s.name.split(":")[0]] = {kv.key: kv.value for kv in s.values}
            if s.name.startswith("radar_lidar_calibration"):
                got["diagnostics"] = {kv.key: kv.value for kv in s.values}
                got["idle"] = got.get("idle", 0) + 1 if got["diagnostics"]["pairs_pending"] == "0" and got["diagnostics"].get("inbox", "0") == "0" else 0

    node.create_subscription(TransformStamped, "/radar_lidar_calibration/extrinsic", on_tf, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    end = time.monotonic() + timeout
    seen_done = []

    def finished():  # and 2 s after DONE: every node's /diagnostics (1 s apart) has counted the last messages
        if done is not None and not seen_done and done.exists():
            seen_done.append(time.monotonic())
        return (done is None or (seen_done and time.monotonic() > seen_done[0] + 2.0)) and time.monotonic() > least

    while time.monotonic() < end and not ("extrinsic" in got and got.get("idle", 0) >= 3 and finished()):
        rclpy.spin_once(node, timeout_sec=0.2)
    print(json.dumps(got), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

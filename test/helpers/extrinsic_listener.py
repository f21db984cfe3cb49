"""A separate subscriber process for the end-to-end tests, as a fusion stack subscribes: the accepted
/radar_lidar_calibration/extrinsic (transient local), the running ~/estimate, the latched
~/calibration_state, and /diagnostics. It follows /diagnostics until no pair is pending (and at
least MIN_SECONDS have passed, and 2 s since the file DONE exists where one is named: the player
has finished), then prints one JSON line: the last running estimate ("estimate"), every accepted
extrinsic received ("extrinsics", each with the CLOCK_MONOTONIC time it came, the same in every
process), the calibration states in order ("states"), the last diagnostics of the calibration node
("diagnostics") and of every node by name ("nodes"), and every status level seen per node since
the first converged status, with the time it came ("levels_after_converged"). With WAIT_EXTRINSIC it stops at the first
extrinsic (and state) instead, and says when the extrinsic's publisher matched ("matched_monotonic").

    extrinsic_listener.py [TIMEOUT] [MIN_SECONDS] [DONE] [WAIT_EXTRINSIC]
"""
import json
import math
from pathlib import Path
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def _yaw(q):
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def main():
    timeout = float(sys.argv[1]) if len(sys.argv) > 1 else 120.0
    least = time.monotonic() + (float(sys.argv[2]) if len(sys.argv) > 2 else 0.0)
    done = Path(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[3] != "-" else None
    wait_extrinsic = len(sys.argv) > 4 and sys.argv[4] == "1"
    rclpy.init()
    node = rclpy.create_node("extrinsic_listener")
    got = {"extrinsics": [], "states": [], "levels_after_converged": {}}
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

    def on_tf(msg):
        t, q = msg.transform.translation, msg.transform.rotation
        got["extrinsics"].append({"x": t.x, "y": t.y, "z": t.z, "qx": q.x, "qy": q.y, "qz": q.z, "qw": q.w,
                                  "yaw": _yaw(q), "frame_id": msg.header.frame_id,
                                  "child_frame_id": msg.child_frame_id, "monotonic": time.monotonic()})

    def on_estimate(msg):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        got.setdefault("first_estimate_monotonic", time.monotonic())
        got["estimate"] = {"x": p.x, "y": p.y, "yaw": _yaw(q), "frame_id": msg.header.frame_id,
                           "count": got.get("estimate", {}).get("count", 0) + 1}

    def on_state(msg):
        values = {kv.key: kv.value for kv in msg.values}
        got["states"].append({"state": msg.message, "level": msg.level[0], "monotonic": time.monotonic(), **values})

    def on_diag(msg):
        for s in msg.status:
            name = s.name.split(":")[0]
            values = {kv.key: kv.value for kv in s.values}
            got.setdefault("nodes", {})[name] = {**values, "level": s.level[0], "message": s.message}
            if s.name.startswith("radar_lidar_calibration"):
                got["diagnostics"] = {**values, "level": s.level[0], "message": s.message}
                got["idle"] = got.get("idle", 0) + 1 if values["pairs_pending"] == "0" and values.get("inbox", "0") == "0" else 0
                if values.get("converged") == "True":
                    got.setdefault("converged_monotonic", time.monotonic())
            if "converged_monotonic" in got:
                got["levels_after_converged"].setdefault(name, []).append([s.level[0], time.monotonic(), s.message])

    sub = node.create_subscription(TransformStamped, "/radar_lidar_calibration/extrinsic", on_tf, qos)
    node.create_subscription(PoseWithCovarianceStamped, "/radar_lidar_calibration/estimate", on_estimate, qos)
    node.create_subscription(DiagnosticStatus, "/radar_lidar_calibration/calibration_state", on_state, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    end = time.monotonic() + timeout
    seen_done = []

    def finished():  # and 2 s after DONE: every node's /diagnostics (1 s apart) has counted the last messages
        if wait_extrinsic:  # and the state, which comes on a topic of its own
            return bool(got["extrinsics"] and got["states"])
        if done is not None and not seen_done and done.exists():
            seen_done.append(time.monotonic())
        return ((done is None or (seen_done and time.monotonic() > seen_done[0] + 2.0)) and time.monotonic() > least
                and ("estimate" in got or got["extrinsics"]) and got.get("idle", 0) >= 3)

    while time.monotonic() < end and not finished():
        rclpy.spin_once(node, timeout_sec=0.05 if wait_extrinsic else 0.2)
        if "matched_monotonic" not in got and sub.get_publisher_count():
            got["matched_monotonic"] = time.monotonic()
    print(json.dumps(got), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

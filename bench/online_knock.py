"""The four node processes at rate 1 on a knock: the Why of the issue "Online for the vehicle's life".
Run by hand:

    .venv/bin/python bench/online_knock.py [--seed 7] [--duration 60] [--knock 30] [--out DIR] [-p NAME:=VALUE ...]

Two runs of the chain (trajectory_node, radar_bev_node, lidar_bev_node, calibration_node; default
parameters, a state file):

1. **A knock while driving**: a simulated street whose radar mount moves at ``--knock`` s by +10 cm,
   -5 cm and +1.5 deg (on base_link), played at rate 1. It prints when ~/calibration_state and the
   calibration node's /diagnostics level changed, and every accepted calibration on ~/extrinsic with
   its distance from the mounting before and after the knock, and the pair rate's mode (calibrating,
   or watching once converged) as /diagnostics said it.
2. **A restart on a stale state file**: the nodes calibrate a drive and save their state; then the
   radar is moved by the same amounts (a drive whose mount changed 0.1 s in), and the nodes start
   again on that file. It prints when the disagreement was detected (s of driving from the first
   radar sweep) and what ~/extrinsic carried meanwhile.

Times are seconds of data time from the drive's start: wall-clock time, placed on the bag's clock by
the first IMU sample heard (at rate 1 the two run alike). ``~/estimate`` and ``~/extrinsic`` are
placed between the two mountings (0 the old one, 1 the new one): between 0.2 and 0.8 is a blend.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from memory_common import stop_processes  # noqa: E402, I100 (bench/, the script's folder)

BIN = Path(sys.executable).parent
CHAIN = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node")
CALIBRATION = "radar_lidar_calibration"
KNOCK = (0.10, -0.05, 1.5)
PARAMS: list = []  # -p NAME:=VALUE given, for every node


class Watcher:
    """~/calibration_state, ~/extrinsic and the calibration node's /diagnostics, with wall times."""

    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from geometry_msgs.msg import TransformStamped
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.rclpy = rclpy
        self.node = rclpy.create_node("online_knock_bench")
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(DiagnosticStatus, f"/{CALIBRATION}/calibration_state", self.on_state, latched)
        self.node.create_subscription(TransformStamped, f"/{CALIBRATION}/extrinsic", self.on_extrinsic, latched)
        from geometry_msgs.msg import PoseWithCovarianceStamped

        self.node.create_subscription(PoseWithCovarianceStamped, f"/{CALIBRATION}/estimate", self.on_estimate, latched)
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Imu

        self.node.create_subscription(Imu, "/imu/data", self.on_imu, qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 50)
        self.reset()
        self.running = True
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def reset(self):
        self.states, self.extrinsics, self.levels, self.last, self.estimates = [], [], [], {}, []
        self.modes = []  # (wall time, the pair rate's mode) at each change, from /diagnostics
        self.first_imu = None  # (wall time, header stamp s) of the first IMU sample the bag played

    def on_imu(self, msg):
        if self.first_imu is None:
            self.first_imu = (time.monotonic(), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

    def t0(self, start_time: float) -> float:
        """The wall time at which the bag's data time was ``start_time`` (s, the drive's start)."""
        wall, stamp = self.first_imu
        return wall - (stamp - start_time)

    def on_estimate(self, msg):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.estimates.append((time.monotonic(), p.x, p.y, yaw))

    def spin(self):
        while self.running and self.rclpy.ok():
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def on_state(self, msg):
        self.states.append((time.monotonic(), msg.message))

    def on_extrinsic(self, msg):
        t, q = msg.transform.translation, msg.transform.rotation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.extrinsics.append((time.monotonic(), t.x, t.y, yaw))

    def on_diag(self, msg):
        for s in msg.status:
            if s.name.startswith(CALIBRATION):
                values = {kv.key: kv.value for kv in s.values}
                self.last = values
                if not self.modes or self.modes[-1][1] != values.get("pair_mode"):
                    self.modes.append((time.monotonic(), values.get("pair_mode")))
                if not self.levels or self.levels[-1][1] != s.level[0] or self.levels[-1][2] != values.get("segment"):
                    self.levels.append((time.monotonic(), s.level[0], values.get("segment"), s.message[:160]))

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()


def simulate(out: Path, seed: int, duration: float, change: tuple | None):
    from radar_lidar_calib.datasets.recording import read_ground_truth, write_recording
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation

    if not (out / "bag").exists():
        write_recording(Simulation(SimConfig(scene="street_canyon", seed=seed, duration=duration,
                                             mount_change=change or ())), out, "mcap", progress=False)
    return read_ground_truth(out / "ground_truth.yaml")


def play(rec: Path, state: Path, watcher: Watcher, logs: Path, name: str, start_time: float) -> float:
    """The chain on ``rec`` at rate 1 with ``state`` as its state file; the wall time at which the data
    time was ``start_time`` (the drive's start, by the first IMU sample heard)."""
    args = ["--ros-args", "--params-file", str(rec / "params.yaml"), "-p", f"node.state_file:={state}",
            *[a for p in PARAMS for a in ("-p", p)]]
    files = {n: open(logs / f"{name}_{n}.log", "w") for n in CHAIN}
    procs = {n: subprocess.Popen([str(BIN / n), *args], stdout=files[n], stderr=subprocess.STDOUT,
                                 start_new_session=True) for n in CHAIN}
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not watcher.last:
            time.sleep(0.2)
        time.sleep(2.0)  # the registration workers start
        watcher.reset()
        subprocess.run([str(BIN / "bag_player"), str(rec / "bag"), "--wait-for-subscribers", "10", "--quiet"],
                       check=True, timeout=600, capture_output=True)
        time.sleep(3.0)
    finally:
        stop_processes(procs.values())  # SIGINT: the state is saved
        for f in files.values():
            f.close()
    return watcher.t0(start_time)


def along(e, before, after) -> float:
    """Where a published (x, y, yaw) lies from the mounting before (0) to the one after (1): its
    projection on the step, x and y in cm and yaw in units of 0.1 deg alike."""
    scale = np.array([100.0, 100.0, math.degrees(1.0) * 10])
    step = np.array([after[0] - before[0], after[1] - before[1], math.remainder(after[2] - before[2], 2 * math.pi)])
    off = np.array([e[0] - before[0], e[1] - before[1], math.remainder(e[2] - before[2], 2 * math.pi)])
    return float(np.dot(off * scale, step * scale) / np.dot(step * scale, step * scale))


def planar_distance(e, mount) -> str:
    return f"{100 * (e[1] - mount[0]):+.1f} cm, {100 * (e[2] - mount[1]):+.1f} cm, " \
           f"{math.degrees(math.remainder(e[3] - mount[2], 2 * math.pi)):+.3f} deg"


def report(title: str, watcher: Watcher, t0: float, before, after, t_change: float) -> dict:
    print(f"\n## {title}\n")
    print(f"the change at {t_change:.2f} s of the bag; truth before {before}, after {after}\n")
    for t, state in watcher.states:
        print(f"- {t - t0:7.2f} s  ~/calibration_state: {state}")
    for t, level, segment, message in watcher.levels:
        print(f"- {t - t0:7.2f} s  /diagnostics level {level}, segment {segment}: {message}")
    for t, mode in watcher.modes:
        print(f"- {t - t0:7.2f} s  pair rate: {mode}")
    for t, *e in watcher.extrinsics:
        d_old, d_new = planar_distance((t, *e), before), planar_distance((t, *e), after)
        print(f"- {t - t0:7.2f} s  ~/extrinsic: from the old mounting {d_old}; from the new {d_new}; "
              f"{along(e, before, after):.2f} of the way")
    error = [t - t0 for t, level, _, _ in watcher.levels if level == 2]
    pending = [t - t0 for t, s in watcher.states if s == "change_pending"]
    # a blend: between 0.2 and 0.8 of the way from the old mounting to the new one
    blend = lambda items: sum(0.2 < along(e, before, after) < 0.8 for _, *e in items)  # noqa: E731
    detected = error[0] + t0 if error else math.inf
    estimates_after = [e for e in watcher.estimates if e[0] > detected]
    modes_before = [m for t, m in watcher.modes if t - t0 <= t_change]
    out = {"pair_mode_at_change": modes_before[-1] if modes_before else None,
           "error_after_change_s": (error[0] - t_change) if error else None,
           "pending_after_change_s": (pending[0] - t_change) if pending else None,
           "extrinsics": len(watcher.extrinsics), "extrinsics_blended": blend(watcher.extrinsics),
           "estimates_after_detection": len(estimates_after), "estimates_blended": blend(estimates_after),
           "estimates_blended_from_the_change_to_its_detection": blend(
               [e for e in watcher.estimates if t0 + t_change < e[0] <= detected]),
           "final_state": watcher.states[-1][1] if watcher.states else None,
           "final_extrinsic_from_new": planar_distance(watcher.extrinsics[-1], after) if watcher.extrinsics else None}
    print(f"\n{json.dumps(out)}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--knock", type=float, default=30.0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("-p", dest="params", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of every node (e.g. pairing.watch_period:=1.0)")
    args = ap.parse_args()
    PARAMS.extend(args.params)
    out = args.out or Path(tempfile.mkdtemp(prefix="online_knock_"))
    out.mkdir(parents=True, exist_ok=True)
    import rclpy

    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    rclpy.init()
    watcher = Watcher()
    results = {}
    try:
        truth = simulate(out / "knock", args.seed, args.duration, (args.knock, *KNOCK))
        state = out / "knock_state.yaml"
        state.unlink(missing_ok=True)
        t0 = play(out / "knock", state, watcher, out, "knock", truth.doc["start_time"])
        c = truth.doc["changes"][0]
        results["knock"] = report("A knock while driving", watcher, t0, truth.planar,
                                  truth.planar_at(c["stamp"]), c["stamp"] - truth.doc["start_time"])
        # a restart on a stale state file
        state = out / "stale_state.yaml"
        state.unlink(missing_ok=True)
        first = simulate(out / "before", args.seed + 1, 40.0, None)
        play(out / "before", state, watcher, out, "before", first.doc["start_time"])
        moved = simulate(out / "moved", args.seed + 2, 40.0, (0.1, *KNOCK))
        t0 = play(out / "moved", state, watcher, out, "moved", moved.doc["start_time"])
        c = moved.doc["changes"][0]
        results["stale"] = report("A restart on a stale state file", watcher, t0, first.planar,
                                  moved.planar_at(c["stamp"]), c["stamp"] - moved.doc["start_time"])
    finally:
        watcher.close()
        rclpy.try_shutdown()
    (out / "online_knock.json").write_text(json.dumps(results, indent=1))
    print(f"\nresults: {out / 'online_knock.json'}; logs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

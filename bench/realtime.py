"""Real time: a simulated drive played at rate 1 into the four node processes (the chain) and into
calibration_stack (one process), with default parameters. Run by hand:

    .venv/bin/python bench/realtime.py [--duration 20] [--scene street_canyon] [--seed 11]
                                      [--deployments chain stack] [--out DIR] [-p NAME:=VALUE ...]

The drive: a 4 Hz radar, a 10 Hz 64 x 1024 LiDAR, a 100 Hz IMU and 10 Hz odometry
(`simulate`'s defaults), written as an mcap bag and played by ``bag_player``. For each
deployment it prints the time to the first running estimate, ~/estimate (from the start of the playback and
from the first pair's data: the first radar sweep and the LiDAR turn after it), the pairs
registered per second after it, the CPU per process (% of one core over the playback; the
registration worker apart), and per stage the messages that arrived against those sent, and
what each stage dropped (from each node's /diagnostics). ``-p`` adds a parameter to every node.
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
from memory_common import children, cpu_seconds, stop_processes  # noqa: E402, I100 (bench/, the script's folder)

BIN = Path(sys.executable).parent
CHAIN = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node")
CALIBRATION = "radar_lidar_calibration"


def machine_times() -> np.ndarray:
    """/proc/stat's jiffies of all cores: (user+nice+system+irq+softirq, idle+iowait, steal). Steal
    is the time the hypervisor ran others on this machine's cores: a shared VM's slow spells."""
    v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    return np.array([v[0] + v[1] + v[2] + v[5] + v[6], v[3] + v[4], v[7]], float)


class Listener:
    """The running estimate, latched ~/estimate (wall time of the first; ~/extrinsic carries only an
    accepted calibration), and every node's last /diagnostics, with the calibration node's
    pairs_processed over time."""

    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseWithCovarianceStamped
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.rclpy = rclpy
        self.node = rclpy.create_node("realtime_bench")
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.first_estimate, self.estimate = None, None
        self.status: dict[str, dict] = {}
        self.processed: list[tuple[float, int]] = []
        self.node.create_subscription(PoseWithCovarianceStamped, f"/{CALIBRATION}/estimate", self.on_estimate, latched)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 50)
        self.running = True
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self):
        while self.running and self.rclpy.ok():
            self.rclpy.spin_once(self.node, timeout_sec=0.1)

    def on_estimate(self, msg):
        now = time.monotonic()
        if self.first_estimate is None:
            self.first_estimate = now
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.estimate = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))

    def on_diag(self, msg):
        for s in msg.status:
            name = s.name.split(":")[0]
            self.status[name] = {kv.key: kv.value for kv in s.values} | {"_level": s.level[0], "_message": s.message}
            if name == CALIBRATION:
                self.processed.append((time.monotonic(), int(self.status[name]["pairs_processed"])))

    def reset(self):
        self.first_estimate, self.estimate, self.status, self.processed = None, None, {}, []

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()


def bag_counts(bag: Path) -> tuple[dict, float, float]:
    """Messages per topic, the bag's duration (s) and the bag time (s from its start) of the
    first pair's data: the end of the first radar sweep's message and the LiDAR turn after it."""
    from rosbags.highlevel import AnyReader

    counts, first_radar, first_pair = {}, None, None
    with AnyReader([bag]) as reader:
        start = reader.start_time
        for conn, t, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            rel = (t - start) * 1e-9
            if conn.topic == "/radar/polar" and first_radar is None:
                first_radar = rel
            if conn.topic == "/lidar/points" and first_radar is not None and first_pair is None and rel > first_radar:
                first_pair = rel
        duration = (reader.end_time - start) * 1e-9
    return counts, duration, first_pair if first_pair is not None else 0.0


def run_deployment(kind: str, rec: Path, extra: list[str], listener: Listener, log_dir: Path,
                   profile: bool = False) -> dict:
    ros_args = ["--ros-args", "--params-file", str(rec / "params.yaml"), *extra]
    names = CHAIN if kind == "chain" else ("calibration_stack",)
    logs = {n: open(log_dir / f"{kind}_{n}.log", "w") for n in names}
    procs = {n: subprocess.Popen([str(BIN / n), *ros_args], stdout=logs[n], stderr=subprocess.STDOUT,
                                 start_new_session=True) for n in names}
    listener.reset()
    counts, duration, first_pair = bag_counts(rec / "bag")
    try:
        expected = {"trajectory_node", "radar_bev_node", "lidar_bev_node", CALIBRATION}
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not expected <= set(listener.status):
            time.sleep(0.2)
        time.sleep(1.0)  # the registration worker starts
        for n, p in procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"{n} exited ({p.returncode}): see {log_dir / f'{kind}_{n}.log'}")
        pids = {n: p.pid for n, p in procs.items()}
        workers = {n: children(p.pid) for n, p in procs.items()}
        cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()} | {
            f"{n} (worker)": sum(cpu_seconds(c) for c in w) for n, w in workers.items() if w}
        spies = [subprocess.Popen(["py-spy", "record", "--pid", str(pid), "--subprocesses", "--format", "raw",
                                   "--rate", "50", "--nonblocking", "-o", str(log_dir / f"{kind}_{n}.profile.txt"),
                                   "--duration", str(int(duration + 5))], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL) for n, pid in pids.items()] if profile else []
        listener.reset()
        import resource

        player0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        machine0 = machine_times()
        t0 = time.monotonic()
        played = subprocess.run([str(BIN / "bag_player"), str(rec / "bag"), "--wait-for-subscribers", "10", "--quiet"],
                                capture_output=True, text=True, timeout=duration + 120)
        t_end = time.monotonic()
        player1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        busy, idle, steal = machine_times() - machine0
        if played.returncode:
            raise RuntimeError(f"bag_player: {played.stderr.strip()}")
        workers = {n: sorted(set(w) | set(children(pids[n]))) for n, w in workers.items()}  # made on the first pair
        cpu1 = {n: cpu_seconds(pid) for n, pid in pids.items()} | {
            f"{n} (worker)": sum(cpu_seconds(c) for c in w) for n, w in workers.items() if w}
        wall = t_end - t0
        cpu0["bag_player"] = player0.ru_utime + player0.ru_stime
        cpu1["bag_player"] = player1.ru_utime + player1.ru_stime
        # the pairs still queued are registered: then the last counts
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            s = listener.status.get(CALIBRATION, {})
            if s.get("pairs_pending") == "0" and s.get("inbox") == "0":
                break
            time.sleep(0.5)
        time.sleep(1.5)
        status = {k: dict(v) for k, v in listener.status.items()}
        for spy in spies:
            spy.wait(timeout=60)
    finally:
        stop_processes(procs.values())
        for f in logs.values():
            f.close()
    cal = status.get(CALIBRATION, {})
    first = listener.first_estimate
    # the playback started when its first message went out: about t0 (+ the player's own start)
    start_play = t0 + max(0.0, wall - duration)
    series = [(t, n) for t, n in listener.processed if t <= t_end]
    after = [(t, n) for t, n in series if first is not None and t >= first]
    spans = len(after) >= 2 and after[-1][0] > after[0][0]
    rate = (after[-1][1] - after[0][1]) / (after[-1][0] - after[0][0]) if spans else float("nan")
    return {
        "deployment": kind, "wall_s": wall, "bag_s": duration,
        "first_estimate_s": (first - start_play) if first else float("nan"),
        "first_estimate_after_first_pair_s": (first - start_play - first_pair) if first else float("nan"),
        "pairs_per_s_after_first": rate,
        "pairs_processed": int(cal.get("pairs_processed", 0)), "pairs_used": int(cal.get("pairs_used", 0)),
        "pairs_dropped": int(cal.get("pairs_dropped", 0)), "pairs_bootstrap": int(cal.get("pairs_bootstrap", 0)),
        "radar_scans": counts.get("/radar/polar", 0),
        "cpu_percent": {n: 100 * (cpu1[n] - cpu0.get(n, 0.0)) / wall for n in cpu1},
        "sent": counts, "status": status, "estimate": listener.estimate,
        "pairs_processed_over_time": [(round(t - start_play, 2), n) for t, n in series],
        "machine_percent": {k: 100 * v / (busy + idle + steal)
                            for k, v in (("busy", busy), ("idle", idle), ("steal", steal))},
    }


def stages(r: dict) -> list[tuple[str, str, str]]:
    """(stage, arrived of sent, dropped) rows from the nodes' /diagnostics."""
    st, sent = r["status"], r["sent"]
    traj, rbev, lbev, cal = (st.get(n, {}) for n in ("trajectory_node", "radar_bev_node", "lidar_bev_node", CALIBRATION))
    g = lambda d, k: int(d.get(k, 0))  # noqa: E731
    rows = [("trajectory_node /imu/data", f"{g(traj, 'received_imu')} of {sent.get('/imu/data', 0)}", ""),
            ("trajectory_node /odom", f"{g(traj, 'received_odom')} of {sent.get('/odom', 0)}", ""),
            ("radar_bev_node /radar/polar", f"{g(rbev, 'received')} of {sent.get('/radar/polar', 0)}",
             f"{g(rbev, 'dropped')} waiting for poses"),
            ("lidar_bev_node /lidar/points", f"{g(lbev, 'received')} of {sent.get('/lidar/points', 0)}",
             f"{g(lbev, 'dropped')} waiting for poses")]
    for topic, node, key in (("/radar/bev_raw", rbev, "published_raw"), ("/radar/bev", rbev, "published"),
                             ("/lidar/bev", lbev, "published"), ("/trajectory/batch", traj, "batches_published")):
        published = g(node, key)
        rows.append((f"calibration node {topic}", f"{g(cal, f'received {topic}')} of {published}", ""))
    rows.append(("calibration node front end", "", f"{g(cal, 'inbox_dropped')} scans (inbox full)"))
    rows.append(("calibration node pairs", f"{g(cal, 'pairs_processed')} registered of {r['radar_scans']} radar scans",
                 f"{g(cal, 'pairs_dropped')} (queue full)"))
    bad = {name: sum(int(v) for k, v in d.items() if k.startswith("bad_input ")) for name, d in
           (("trajectory_node", traj), ("radar_bev_node", rbev), ("lidar_bev_node", lbev), ("calibration node", cal))}
    rows.append(("bad input refused", "", ", ".join(f"{n} {c}" for n, c in bad.items())))
    return rows


def drive_recording(args, prefix: str) -> tuple[Path, Path]:
    """The bench's folder (``args.out`` or a new temporary one) and in it ``rec/``, the simulated drive
    of ``args.scene``, ``args.seed`` and ``args.duration`` as an mcap bag (made once, kept in
    ``args.out``); rclpy started on a ROS domain of the bench's own."""
    import rclpy

    out = args.out or Path(tempfile.mkdtemp(prefix=prefix))
    out.mkdir(parents=True, exist_ok=True)
    rec = out / "rec"
    if not (rec / "bag").exists():
        from radar_lidar_calib.datasets.recording import write_recording
        from radar_lidar_calib.datasets.simulator import SimConfig, Simulation

        write_recording(Simulation(SimConfig(scene=args.scene, duration=args.duration, seed=args.seed)), rec, "mcap",
                        progress=False)
    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 50))
    rclpy.init()
    return out, rec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--scene", default="street_canyon")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--deployments", nargs="+", default=["chain", "stack"], choices=["chain", "stack"])
    ap.add_argument("--out", type=Path, default=None, help="keep the recording and the logs here")
    ap.add_argument("--profile", action="store_true",
                    help="py-spy (on PATH) samples every process: collapsed stacks in OUT/KIND_NODE.profile.txt")
    ap.add_argument("-p", dest="params", action="append", default=[], metavar="NAME:=VALUE")
    args = ap.parse_args()
    out, rec = drive_recording(args, "realtime_")
    import rclpy

    listener = Listener()
    extra = [a for p in args.params for a in ("-p", p)]
    results = []
    try:
        for kind in args.deployments:
            results.append(run_deployment(kind, rec, extra, listener, out, args.profile))
    finally:
        listener.close()
        rclpy.try_shutdown()
    print(f"\n{args.scene} seed {args.seed}, {args.duration:.0f} s at rate 1; {os.cpu_count()} cores; "
          f"parameters: defaults{' ' + ' '.join(args.params) if args.params else ''}\n")
    print("| deployment | first estimate after the first pair (s) | from the start (s) | pairs/s after it | "
          "registered / radar scans | dropped pairs | CPU % of a core | machine busy / idle / stolen % |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        cpu = ", ".join(f"{n} {v:.0f}" for n, v in r["cpu_percent"].items())
        m = r["machine_percent"]
        print(f"| {r['deployment']} | {r['first_estimate_after_first_pair_s']:.1f} | {r['first_estimate_s']:.1f} | "
              f"{r['pairs_per_s_after_first']:.2f} | {r['pairs_processed']} / {r['radar_scans']} | "
              f"{r['pairs_dropped']} | {cpu} | {m['busy']:.0f} / {m['idle']:.0f} / {m['steal']:.0f} |")
    for r in results:
        print(f"\n{r['deployment']}: messages per stage (arrived of sent) and drops\n")
        print("| stage | arrived | dropped |\n|---|---|---|")
        for row in stages(r):
            print("| " + " | ".join(row) + " |")
    (out / "realtime.json").write_text(json.dumps(results, indent=1, default=str))
    print(f"\nresults: {out / 'realtime.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak: the four nodes as separate processes under a real-time stream of a 20 Hz, 128k-point LiDAR,
a 4 Hz radar, a 100 Hz IMU and 10 Hz odometry, for MINUTES; memory and latency over time.

    .venv/bin/python bench/soak.py [--minutes 30] [--out soak.csv] [--stalls 8]

The stream is a parked vehicle in the simulated street canyon (the same scans again with new
stamps, so every pair is a real registration): LiDAR clouds are two OS1-64 turns (131 072
points) with their times squeezed into 0.05 s. Every 10 s it samples each node's resident memory
(/proc/PID/status VmRSS, the registration worker included; the calibration node also without it)
and the calibration node's
/diagnostics (latency, pairs processed and dropped); at the end it prints the resident memory
after warm-up (the first 2 minutes) against the end, and the latency's median and maximum.
``--stalls N`` stops the nodes in turn during warm-up (see :func:`memory_common.stall`): every
bounded queue then reaches its high-water mark before the memory after warm-up is judged.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path
import subprocess
import sys
import threading
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from memory_common import (children, stall, stall_times, status_mb,  # noqa: E402, I100 (bench/, the script's folder)
                           stop_processes, warm_up_s)

NODES = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node")


def rss_mb(pid: int, with_children: bool = True) -> float:
    """Resident memory (MB) of ``pid`` and (``with_children``) its children (the registration worker)."""
    return float(np.nansum([status_mb(p) for p in [pid] + (children(pid) if with_children else [])]))


def rss_slope(rows: list[dict], node: str) -> tuple[float, float]:
    """Least-squares slope (MB/min) of ``node``'s resident memory over the samples ``rows``, and its
    standard error (MB/min): a memory that swings between samples has a slope that says little."""
    from scipy.stats import linregress

    if len(rows) < 3:
        return float("nan"), float("nan")
    mb = np.array([r[f"rss_mb {node}"] for r in rows])
    if np.ptp(mb) == 0:  # not one page moved (linregress's standard error is then nan)
        return 0.0, 0.0
    fit = linregress(np.array([r["t_s"] for r in rows]) / 60.0, mb)
    return float(fit.slope), float(fit.stderr)


feed_lag = [0.0]  # s the stream is behind real time (the largest so far)
#: accepted pairs after which the calibration node's memory is judged again: the statistics' fits make
#: temporaries of n bytes and 8n bytes, and numpy keeps up to 7 freed buffers of every size under 1 kB
#: for reuse (its small-buffer cache), so the first 1 024 pairs fill that cache to its bound, about
#: 4 MB (bench_statistics.py measures it), a high-water mark like the queues' that the stalls fill
NUMPY_CACHE_PAIRS = 1024


def stream(stop: threading.Event, params: dict):
    """Publish the parked stream in real time until ``stop``."""
    import rclpy

    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.imu import imu_message, ImuSample
    from radar_lidar_calib.lidar import LidarScan, pointcloud2_message
    from radar_lidar_calib.messages import image_message, message_types
    from radar_lidar_calib.odometry import odometry_message, OdometrySample
    from radar_lidar_calib.radar import polar_image, RadarLayout

    sim = Simulation(SimConfig(scene="street_canyon", duration=1.0, seed=3))
    layout = RadarLayout.from_params(params)
    turns = [sim.lidar_scan(k) for k in (0, 1)]
    xyz = np.vstack([t.xyz for t in turns])
    ok = np.isfinite(xyz[:, 0])
    xyz = np.where(ok[:, None], xyz, 0.0)[: 131_072]
    rel = np.concatenate([t.times - t.stamp for t in turns])[: len(xyz)] * 0.5
    radar = sim.radar_scan(1)
    polar = polar_image(radar, layout)
    T = message_types("rclpy")
    node = rclpy.create_node("soak_stream")
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {"radar": node.create_publisher(T.Image, "/radar/polar", qos),
            "lidar": node.create_publisher(T.PointCloud2, "/lidar/points", qos),
            "imu": node.create_publisher(T.msg("sensor_msgs/msg/Imu"), "/imu/data", QoSProfile(depth=200)),
            "odom": node.create_publisher(T.msg("nav_msgs/msg/Odometry"), "/odom", qos)}
    t0 = time.time()
    k = 0
    while not stop.is_set():
        t = t0 + 0.01 * k
        delay = t - time.time()
        if delay > 0:
            time.sleep(delay)
        else:
            feed_lag[0] = max(feed_lag[0], -delay)
        pubs["imu"].publish(imu_message(ImuSample(t, np.zeros(3), np.array([0.0, 0.0, 9.80665])), T))
        if k % 10 == 0:
            pubs["odom"].publish(odometry_message(OdometrySample(t, np.eye(4)), T))
        if k % 5 == 0:  # 20 Hz
            scan = LidarScan(xyz, np.ones(len(xyz), np.float32), t - 0.05 + rel, t - 0.05, "lidar")
            pubs["lidar"].publish(pointcloud2_message(scan, T))
        if k % 25 == 0:  # 4 Hz, stamped at the sweep's end
            pubs["radar"].publish(image_message(polar, t, "radar", T))
        k += 1
    node.destroy_node()


def main() -> int:
    import rclpy

    from radar_lidar_calib.config import defaults

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--out", default="soak.csv")
    ap.add_argument("--stalls", type=int, default=0,
                    help="stop one node at a time (SIGSTOP, the nodes in turn) for STALL_S, this many times, "
                         "from 60 s on, 30 s apart: every node's queues and transport histories fill to their "
                         "bounds during warm-up, so growth after it is not a high-water mark; warm-up then "
                         "ends a minute after the last stall")
    ap.add_argument("--stall-s", type=float, default=3.0)
    args = ap.parse_args()
    bindir = Path(sys.executable).parent
    params = defaults()
    ros = ["--ros-args", "-p", "calibration.initial_guess:=[0.2, 0.0, -3.12]", "-p", "node.sensor_qos:=reliable",
           "-p", f"node.state_file:={args.out}.state.yaml", "-p", "node.state_period:=10.0"]
    logs = {n: open(f"{args.out}.{n}.log", "w") for n in NODES}  # a node that dies says why here
    procs = {n: subprocess.Popen([str(bindir / n), *ros], stdout=logs[n], stderr=subprocess.STDOUT,
                                 start_new_session=True) for n in NODES}
    rclpy.init()
    from diagnostic_msgs.msg import DiagnosticArray

    diag = {}
    listener = rclpy.create_node("soak_listener")
    listener.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
        {kv.key: kv.value for s in m.status for kv in s.values}), 10)
    stop = threading.Event()
    feeder = threading.Thread(target=stream, args=(stop, params), daemon=True)
    time.sleep(5)
    feeder.start()
    rows = []
    start = time.monotonic()
    next_sample = start
    stalls = [(t, NODES[k % len(NODES)]) for k, t in enumerate(stall_times(args.stalls))]  # (s after start, node)
    warm_s = warm_up_s(args.stalls)
    try:
        while time.monotonic() - start < args.minutes * 60:
            rclpy.spin_once(listener, timeout_sec=0.2)
            if stalls and time.monotonic() - start >= stalls[0][0]:
                stall(procs[stalls.pop(0)[1]].pid, args.stall_s)
            if time.monotonic() >= next_sample:
                next_sample += 10.0
                dead = [n for n, p in procs.items() if p.poll() is not None]
                row = {"t_s": round(time.monotonic() - start, 1), "dead": " ".join(dead),
                       "feed_lag_s": round(feed_lag[0], 2),
                       **{f"rss_mb {n}": round(rss_mb(p.pid), 1) for n, p in procs.items()},
                       "rss_mb calibration_node alone": round(rss_mb(procs["calibration_node"].pid, False), 1),
                       # of which shared memory (Fast DDS's segments, as far as touched)
                       "shmem_mb calibration_node alone": round(status_mb(procs["calibration_node"].pid, "RssShmem"), 1),
                       **{k: diag.get(k, "") for k in ("latency_ms_mean", "latency_ms_max", "pairs_processed",
                                                       "pairs_dropped", "pairs_used", "inbox", "inbox_dropped")}}
                row["rss_mb calibration_node private"] = round(row["rss_mb calibration_node alone"]
                                                               - row["shmem_mb calibration_node alone"], 1)
                rows.append(row)
                print(row, flush=True)
    finally:
        stop.set()
        feeder.join(timeout=10)
        stop_processes(procs.values(), timeout=60)
        listener.destroy_node()
        rclpy.try_shutdown()
    with open(args.out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    warm = [r for r in rows if r["t_s"] >= warm_s] or rows
    print(f"\n{args.minutes:g} min, {args.stalls} stalls of {args.stall_s:g} s; resident memory after warm-up "
          f"({warm_s / 60:.1f} min) -> end, MB:")
    for n in [*NODES, "calibration_node alone", "calibration_node private"]:  # private: without shared memory
        at = {m: next((r[f"rss_mb {n}"] for r in rows if r["t_s"] >= 60 * m), None) for m in (2, 10, 20, 30)}
        print(f"  {n}: {warm[0][f'rss_mb {n}']} -> {rows[-1][f'rss_mb {n}']} (max {max(r[f'rss_mb {n}'] for r in warm)}); "
              f"at 2/10/20/30 min {' / '.join(str(v) for v in at.values())}; slope after warm-up "
              "{:+.2f} +- {:.2f} MB/min, over the second half {:+.2f} +- {:.2f}".format(
                  *rss_slope(warm, n), *rss_slope(warm[len(warm) // 2:], n)))
    full = [r for r in warm if r["pairs_used"] not in ("", None) and int(r["pairs_used"]) >= NUMPY_CACHE_PAIRS]
    if len(full) >= 3:
        print(f"  once the statistics held {NUMPY_CACHE_PAIRS} pairs (from {full[0]['t_s'] / 60:.1f} min; numpy's "
              "small-buffer cache full): " + "; ".join("{} {:+.2f} +- {:.2f} MB/min".format(n, *rss_slope(full, n)) for n in (
                  "calibration_node", "calibration_node alone", "calibration_node private")))
    lat = [float(r["latency_ms_mean"]) for r in warm if r["latency_ms_mean"] not in ("", "nan")]
    lat_max = [float(r["latency_ms_max"]) for r in warm if r["latency_ms_max"] not in ("", "nan")]
    if lat:
        print(f"  pair latency (mean of the last 200, sampled every 10 s): median {np.median(lat):.0f} ms, "
              f"largest {max(lat_max):.0f} ms")
    print(f"  pairs processed {rows[-1]['pairs_processed']}, dropped {rows[-1]['pairs_dropped']}, "
          f"used {rows[-1]['pairs_used']}; scans dropped before the front end {rows[-1]['inbox_dropped']}")
    died = {n: next((r["t_s"] for r in rows if n in r["dead"].split()), None) for n in NODES}
    print("  processes that died: " + (", ".join(f"{n} at {t} s (see {args.out}.{n}.log)" for n, t in died.items()
                                                 if t is not None) or "none"))
    print(f"  the stream's largest lag behind real time: {max(r['feed_lag_s'] for r in rows):.2f} s")
    print(f"  samples: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

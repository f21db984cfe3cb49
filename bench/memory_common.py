"""What the benches that run the nodes share: a process's /proc status in MB, its CPU seconds and
children, the synthetic BEV pair the memory benches feed, stalling a process, and stopping the
node processes."""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time

import numpy as np


def pose_batch(t: float, types):
    """trajectory_node's batch at ``t`` s (nav_msgs/Path): the 5 poses of 50 ms at 100 Hz, identity."""
    from radar_lidar_calib.odometry import path_message

    return path_message(t - 0.01 * np.arange(4, -1, -1), np.repeat(np.eye(4)[None], 5, axis=0), "odom", types)


def status_mb(pid: int | str = "self", key: str = "VmRSS") -> float:
    """``key`` (VmRSS, RssAnon, ...) of /proc/PID/status in MB; NaN when the process is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds process ``pid`` has used (its own threads, not its children); NaN
    when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def children(pid: int) -> list[int]:
    """The processes ``pid`` started, and theirs (e.g. the calibration node's registration workers)."""
    out = []
    for task in Path("/proc").glob("[0-9]*"):
        try:
            if int((task / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(task.name))
                out += children(int(task.name))
        except (OSError, ValueError, IndexError):
            pass
    return out


def stop_processes(procs, timeout: float = 30.0) -> None:
    """SIGINT to each process group of ``procs`` (Popen, started with start_new_session) still
    running, then SIGKILL to those not gone within ``timeout`` s."""
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def synthetic_bevs(shape: tuple[int, int], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(LiDAR BEV, radar BEV), float32: 500 lit cells, and the same 2 rows off, dimmer, with noise
    (a parked vehicle: every pair registers alike, so pairs come fast)."""
    rng = np.random.default_rng(seed)
    lidar = np.zeros(shape, np.float32)
    lidar[rng.integers(0, shape[0], 500), rng.integers(0, shape[1], 500)] = 1.0
    radar = np.roll(lidar, 2, 0) * 0.8 + 0.05 * rng.random(shape).astype(np.float32)
    return lidar, radar


def stall(pid: int, seconds: float) -> None:
    """Stop process ``pid`` (all its threads, its transport's too) for ``seconds``, as a starved
    node is: its peers keep publishing, and what piles up meets every bound (the transport's
    histories, the node's queues). Done during warm-up, the high-water marks are reached then,
    and what grows after them is not one."""
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


def stall_times(n: int) -> list[float]:
    """s after the start of the ``n`` stalls of ``--stalls n``: from 60 s on, 30 s apart."""
    return [60.0 + 30.0 * k for k in range(n)]


def warm_up_s(n: int) -> float:
    """s of warm-up with ``n`` stalls: 2 minutes, or a minute after the last stall."""
    return max([120.0] + [t + 60.0 for t in stall_times(n)])

"""Registration off the node's threads, without rclpy: the bounded queue's drop policy, the worker
processes and their signal handling, and the front-end thread's bound on waiting scans."""
import os
from pathlib import Path
import signal
import threading
import time
from types import SimpleNamespace

import numpy as np

from radar_lidar_calib.config import defaults
from radar_lidar_calib.frontend import BevPair
from radar_lidar_calib.workers import FrontThread, Registrations, spawning_quietly


def _registrations(**params):
    taken, reports = [], []

    def take(pair, reg, ready):
        taken.append((pair.stamp, reg))
        return []

    reg = Registrations({**defaults(), **params}, lambda pair: None, take, lambda exc, where: reports.append(where),
                        hold=lambda: params.get("hold", 0))
    return reg, taken, reports


def test_when_registration_is_slower_the_oldest_waiting_pair_is_dropped_and_counted():
    blank = np.zeros((300, 300), np.float32)
    pairs = [BevPair(float(k), blank, blank, float(k), float(k), "none") for k in range(5)]
    held, _, _ = _registrations(hold=8)  # the bootstrap's 8 pairs: none is dropped
    reg, _, _ = _registrations()  # default node.max_pending_pairs: 2
    try:
        seen = {}
        for name, r in (("held", held), ("reg", reg)):
            with r.wake:  # the workers cannot take one meanwhile: registration is "slower" than the input
                for p in pairs:
                    r.put(p)
                r.put_first([BevPair(9.0, blank, blank, 9.0, 9.0, "none")])  # drawn again: never dropped
                seen[name] = ([p.stamp for _, p in r.queue], [p.stamp for p in r.redo], r.counts["pairs_dropped"])
        assert seen["held"] == ([0.0, 1.0, 2.0, 3.0, 4.0], [9.0], 0)
        assert seen["reg"] == ([3.0, 4.0], [9.0], 3)
    finally:
        held.close()
        reg.close()


def test_two_registration_workers_register_every_queued_pair_once():
    """node.registration_workers 2: two threads and two worker processes share the queue; every pair
    is taken in once, and the count of pairs in flight returns to zero."""
    reg, taken, reports = _registrations(**{"node.registration_workers": 2, "node.max_pending_pairs": 20})
    try:
        rng = np.random.default_rng(0)
        lidar = np.zeros((300, 300), np.float32)
        lidar[rng.integers(0, 300, 400), rng.integers(0, 300, 400)] = 1.0
        for k in range(6):
            reg.put(BevPair(float(k), np.roll(lidar, 2, axis=0), lidar, float(k), float(k), "none"))
        end = time.monotonic() + 120
        while time.monotonic() < end and reg.counts["pairs_processed"] < 6:
            time.sleep(0.1)
        assert len(reg.threads) == 2 and reg.counts["pairs_processed"] == 6 and reg.pending == 0
        assert sorted(s for s, _ in taken) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0] and not reports
        assert all(abs(r.x - 1.0) < 0.3 and abs(r.y) < 0.3 for _, r in taken), taken  # 2 rows down: 1 m
        assert len(reg.pool._processes) == 2 and reg.warm_s() not in ("starting",)
    finally:
        reg.close()


def test_the_workers_are_spawned_from_a_thread_of_their_own(monkeypatch):
    """A SIGINT to the caller's main thread raises there: a spawn it interrupted between starting a worker
    and writing it its preparation data left a worker reading an empty pipe, whose traceback ("EOFError:
    Ran out of input") showed in the log of calibration_stack stopped while it started. No spawn runs
    on the caller's thread."""
    from radar_lidar_calib import workers

    spawned = []

    class Recording(workers.ProcessPoolExecutor):
        def __init__(self, *args, **kwargs):
            spawned.append(threading.current_thread().name)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(workers, "ProcessPoolExecutor", Recording)
    reg, _, _ = _registrations()
    try:
        reg.starter.join(timeout=60)
        assert spawned == ["registration_start"] and reg.pool is not None
    finally:
        reg.close()


def test_registration_workers_start_ignoring_sigint_and_the_caller_keeps_its_handler():
    """While the workers are spawned the caller's own SIGINT handler stays (a Ctrl-C then is its stop,
    not lost), and the workers start with SIGINT ignored (the disposition they are exec'd with, so
    Python installs no KeyboardInterrupt while they import); afterwards multiprocessing spawns this
    Python again."""
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing
    from multiprocessing import spawn

    def handler(*_):
        pass

    before, python = signal.signal(signal.SIGINT, handler), spawn.get_executable()
    try:
        with spawning_quietly():
            assert signal.getsignal(signal.SIGINT) is handler
            pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            pid = pool.submit(os.getpid).result(timeout=60)
        status = Path(f"/proc/{pid}/status").read_text()
        ignored = int(next(line for line in status.splitlines() if line.startswith("SigIgn:")).split()[1], 16)
        assert ignored & (1 << (signal.SIGINT - 1))
        assert spawn.get_executable() == python
        pool.shutdown()
    finally:
        signal.signal(signal.SIGINT, before)


def test_the_front_thread_bounds_the_waiting_scans_but_never_the_motion():
    gate = threading.Event()
    fed = []

    def feed(sensor, sample):
        gate.wait(30)  # the front end is busy
        fed.append(sensor)
        if sample == "bad":
            raise ValueError("a sample that cannot be used")
        return [], []

    reports = []
    sink = SimpleNamespace(put=lambda pair: None, put_first=lambda pairs: list(pairs))
    front = FrontThread(feed, sink, lambda exc, topic: reports.append(topic), scans=("radar",), waiting=3)
    try:
        kept = [front.put("radar", "/radar", k) for k in range(6)] + [front.put("imu", "/imu", k) for k in range(50)]
        # one scan may already be in the feed; at most 3 more wait, the rest are dropped; no IMU sample is
        assert kept[:3] == [True] * 3 and sum(kept[:6]) <= 4 and all(kept[6:]) and front.dropped == 6 - sum(kept[:6])
        front.put("imu", "/imu", "bad")
        gate.set()
        end = time.monotonic() + 10
        while time.monotonic() < end and len(fed) < sum(kept) + 1:
            time.sleep(0.05)
        assert fed.count("imu") == 51 and reports == ["/imu"]
    finally:
        front.close()

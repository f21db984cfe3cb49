"""Registration off the caller's threads: a bounded queue of pairs and worker processes that
register them (:func:`~.pipeline.register_in_worker`), for the calibration node.

- The queue holds at most ``node.max_pending_pairs`` pairs: when it is full the **oldest waiting
  pair is dropped** (and counted), so the newest data is used and the queue never grows. While the
  bootstrap runs it holds the bootstrap's pairs (``hold()``): the bootstrap drops none. Pairs drawn
  again (:meth:`Registrations.put_first`) go before the queue's and are never dropped.
- ``node.registration_workers`` threads each take a pair, ask ``start_of(pair)`` where its
  registration starts, register it in a worker process and hand the result to ``take(pair, reg,
  ready)``, which returns pairs to draw again (put first). A failure costs that pair (``report``); a
  pool that broke is made again, after a growing wait when its workers die young.
- The workers are spawned with SIGINT ignored from their first instruction (a shell's
  ``trap '' INT``, kept through ``exec``), so a Ctrl-C to the process group is the node's stop, not
  theirs, and the caller's own SIGINT handler stays in place; they start (and register a synthetic
  pair) at once, from a thread of their own, so the first real pair waits for no import and no
  signal to the caller's main thread interrupts a spawn.
"""
from __future__ import annotations

import atexit
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
import contextlib
import functools
import multiprocessing
import os
import shlex
import shutil
import signal
import sys
import tempfile
import threading
import time

from .pipeline import init_registration_worker, register_in_worker, warm_registration_worker

_SPAWN_LOCK = threading.Lock()  # multiprocessing's spawn executable is one for the process
#: s a registration may take before its worker is taken for lost
REGISTRATION_TIMEOUT = 300.0


@functools.cache
def _python_ignoring_sigint() -> str | None:
    """Path of an executable that runs this Python with SIGINT ignored from its first instruction, in
    a private temporary folder removed at exit; None where that folder cannot hold executables."""
    folder = tempfile.mkdtemp(prefix="radar_lidar_calib-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    if not os.path.exists("/bin/sh") or os.statvfs(folder).f_flag & getattr(os, "ST_NOEXEC", 0):
        return None
    path = os.path.join(folder, "python")
    with open(path, "w") as f:
        f.write(f"#!/bin/sh\ntrap '' INT\nexec {shlex.quote(sys.executable)} \"$@\"\n")
    os.chmod(path, 0o700)
    return path


@contextlib.contextmanager
def spawning_quietly():
    """While worker processes are spawned: they start with SIGINT ignored (:func:`_python_ignoring_sigint`),
    the caller's SIGINT handler stays, and the main script is hidden from multiprocessing (a worker
    imports the package's functions, not rclpy and the node again). Where no such executable can be
    made, SIGINT is ignored in this process meanwhile instead (main thread only)."""
    from multiprocessing import spawn

    import __main__

    main_thread = threading.current_thread() is threading.main_thread()
    with _SPAWN_LOCK:
        quiet = _python_ignoring_sigint()
        python = spawn.get_executable()
        if quiet is not None:
            spawn.set_executable(quiet)
        ignoring = quiet is None and main_thread
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if ignoring else None
        script = __main__.__dict__.pop("__file__", None) if getattr(__main__, "__spec__", None) is None else None
        try:
            yield
        finally:
            if script is not None:
                __main__.__file__ = script
            if ignoring:
                signal.signal(signal.SIGINT, old)
            spawn.set_executable(python)


class Registrations:
    """The queue, the worker threads and the worker processes (module docstring)."""

    def __init__(self, params: dict, start_of, take, report, hold=lambda: 0):
        self.params = dict(params)
        self.start_of, self.take, self.report, self.hold = start_of, take, report, hold
        self.wake = threading.Condition()
        self.queue: deque = deque()  # (monotonic time queued, pair)
        self.redo: deque = deque()  # pairs drawn again: before the queue's, never dropped
        self.registering = 0  # pairs in the workers now
        self.counts = {"pairs_dropped": 0, "pairs_processed": 0}
        self.running = True
        self.pool = None
        self.pool_lock = threading.Lock()
        self.warm = None  # the workers' warm-ups (futures)
        self.pool_started, self.pool_backoff = 0.0, 0.0
        # the workers are spawned from a thread of their own, never the caller's: a SIGINT to the
        # caller's main thread raises there, and a spawn it interrupts between starting a worker and
        # writing it its preparation data leaves a worker that reads an empty pipe ("EOFError: Ran
        # out of input", a traceback in the log of a node stopped while it starts)
        # not a daemon: an exit while it spawns waits for the spawn (then concurrent.futures stops the pool)
        self.starter = threading.Thread(target=self._start, name="registration_start")
        self.threads = [threading.Thread(target=self._work, name=f"registration_{k}", daemon=True)
                        for k in range(int(params["node.registration_workers"]))]
        for t in (self.starter, *self.threads):
            t.start()

    # ------------------------------------------------------------------ input

    def put(self, pair) -> None:
        """Queue ``pair``; when the queue is full the oldest waiting one goes (counted)."""
        limit = max(int(self.params["node.max_pending_pairs"]), int(self.hold()))
        with self.wake:
            while len(self.queue) >= limit:
                self.queue.popleft()
                self.counts["pairs_dropped"] += 1
            self.queue.append((time.monotonic(), pair))
            self.wake.notify()

    def put_first(self, pairs) -> None:
        """Pairs drawn again: registered before the queue's, never dropped."""
        pairs = list(pairs)
        if pairs:
            with self.wake:
                self.redo.extend(pairs)
                self.wake.notify_all()

    @property
    def pending(self) -> int:
        """Pairs waiting or in a worker."""
        return len(self.queue) + len(self.redo) + self.registering

    def warm_s(self):
        """s the workers took to start and warm up; 'starting' until then."""
        warm = self.warm
        if warm is None or not all(w.done() for w in warm):
            return "starting"
        try:
            return round(max(w.result() for w in warm), 2)
        except Exception as exc:  # noqa: BLE001 -- a worker that failed: the pairs' errors say the rest
            return f"failed: {type(exc).__name__}"

    # ------------------------------------------------------------------ the workers

    def _pool(self) -> ProcessPoolExecutor:
        with self.pool_lock:
            if self.pool is None and self.running:
                self.pool_started = time.monotonic()
                n = int(self.params["node.registration_workers"])
                with spawning_quietly():
                    self.pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=init_registration_worker,
                                                    initargs=(self.params,))
                    self.warm = [self.pool.submit(warm_registration_worker) for _ in range(n)]
            return self.pool

    def _start(self) -> None:
        try:
            self._pool()
        except RuntimeError as exc:  # "cannot schedule new futures after interpreter shutdown": a stop while starting
            if self.running and not sys.is_finalizing():
                self.report(exc, "registration")
        except Exception as exc:  # noqa: BLE001 -- the first pair tries again, and says so
            self.report(exc, "registration")

    def _stop_pool(self, pool=None) -> None:
        """Stop the workers (all of them: a broken pool cannot be mended); ``pool``: only if it is
        still that one (another thread may have made a new one meanwhile)."""
        with self.pool_lock:
            if pool is not None and self.pool is not pool:
                return
            pool, self.pool = self.pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)

    def _next(self):
        with self.wake:
            while self.running and not self.queue and not self.redo:
                self.wake.wait(0.5)
            if not self.running:
                return None
            self.registering += 1
            return (time.monotonic(), self.redo.popleft()) if self.redo else self.queue.popleft()

    def _work(self) -> None:
        while True:
            job = self._next()
            if job is None:
                return
            ready, pair = job
            submitting, pool = False, None
            try:
                start = self.start_of(pair)
                submitting = True
                pool = self._pool()
                future = pool.submit(register_in_worker, pair.radar_bev, pair.lidar_bev, start)
                submitting = False
                reg = future.result(timeout=REGISTRATION_TIMEOUT)
            except Exception as exc:  # a failed registration (or a lost worker, made again) costs one pair
                with self.wake:
                    self.registering -= 1
                if not self.running:
                    return
                self.report(exc, "registration")
                if submitting or isinstance(exc, (BrokenProcessPool, TimeoutError)):
                    self._restart(pool)
                continue
            try:
                redo = self.take(pair, reg, ready)
                self.counts["pairs_processed"] += 1
            except Exception as exc:  # taking it in or publishing after shutdown
                redo = []
                if self.running:
                    self.report(exc, "publishing")
            with self.wake:
                self.registering -= 1
            self.put_first(redo or [])

    def _restart(self, pool) -> None:
        """A pool that failed may still hold the pair (a submit that raised keeps its work item): it
        goes, and a new one is made, after a growing wait if it died young."""
        lived = time.monotonic() - self.pool_started
        self._stop_pool(pool)
        if lived < 10.0:  # a worker that cannot even start: do not spawn one per pair
            self.pool_backoff = min(2.0 * self.pool_backoff or 1.0, 30.0)
            until = time.monotonic() + self.pool_backoff
            with self.wake:  # new pairs wake it; only a stop cuts the wait short
                while self.running and time.monotonic() < until:
                    self.wake.wait(until - time.monotonic())
        else:
            self.pool_backoff = 0.0

    def close(self) -> None:
        """Stop the threads and the workers; a pair in flight is given up."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        self.starter.join(timeout=30)  # a spawn under way ends before its workers are stopped
        self._stop_pool()
        for t in self.threads:
            t.join(timeout=30)


class FrontThread:
    """Decoded samples fed to a front end in a thread of its own, so the subscription callbacks only
    decode and queue: ``feed(sensor, sample)`` returns (new pairs, pairs drawn again), which go to
    ``registrations``. At most ``waiting`` of the ``scans`` wait; more are dropped and counted
    (``dropped``), while IMU, odometry and poses always go on (deskewing needs every one). A sample
    that fails costs itself (``report(exc, topic)``)."""

    def __init__(self, feed, registrations: Registrations, report, scans=(), waiting: int = 16):
        import queue

        self.feed, self.reg, self.report = feed, registrations, report
        self.scans, self.waiting = frozenset(scans), int(waiting)
        self.inbox: queue.Queue = queue.Queue()
        self.scans_waiting, self.dropped = 0, 0
        self._lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._run, name="front_end", daemon=True)
        self.thread.start()

    def put(self, sensor: str, topic: str, sample) -> bool:
        """Queue one sample; False when it is a scan and too many wait (dropped, counted)."""
        if sensor in self.scans:
            with self._lock:
                if self.scans_waiting >= self.waiting:
                    self.dropped += 1
                    return False
                self.scans_waiting += 1
        self.inbox.put((sensor, topic, sample))
        return True

    def _run(self) -> None:
        import queue

        while self.running:
            try:
                sensor, topic, sample = self.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if sensor in self.scans:
                with self._lock:
                    self.scans_waiting -= 1
            try:
                pairs, redo = self.feed(sensor, sample)
            except Exception as exc:  # never lose the node (or the estimate) to one bad sample
                self.report(exc, topic)
                continue
            self.reg.put_first(redo)
            for pair in pairs:
                self.reg.put(pair)

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=30)

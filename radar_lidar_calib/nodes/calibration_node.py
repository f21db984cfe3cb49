"""calibration_node (node ``radar_lidar_calibration``): radar polar images, LiDAR clouds, IMU and
odometry in; the running estimate of T_lidar_radar out. It drives the same
:class:`~..pipeline.Calibrator` as ``radar-lidar-calib calibrate``.

- The subscription callbacks only decode and queue; a front-end thread feeds the motion front
  end (pairs under ``t_max``, deskew, BEVs), so the executor never waits on computation.
  Translation and registration run in ``node.registration_workers`` worker processes (each
  driven by a thread; started and warmed up with the node, so the first pair waits for no
  import), fed by a queue of at most
  ``node.max_pending_pairs`` pairs: when it is full the **oldest waiting pair is dropped** (and
  counted), so the newest data is used, the queue never grows and the executor never stalls.
  During the bootstrap it holds ``bootstrap_pairs``: the bootstrap drops none.
- Published (``~`` = ``/radar_lidar_calibration``): ``~/extrinsic`` (TransformStamped) and
  ``~/extrinsic_pose`` (PoseWithCovarianceStamped), latched; ``~/measurement`` per accepted pair;
  ``/diagnostics`` every ``node.diagnostics_period``; debug images ``~/debug/{radar_bev,
  translated,lidar_bev,overlay}``; ``/tf_static`` when tf2_msgs is importable.
- ``node.state_file``: saved atomically on convergence, every ``node.state_period`` s and on
  shutdown; restored at start (the estimate is published at once and the statistics go on).
- The radar's time offset: estimated with the extrinsic; the one pairs are compensated with goes
  out latched on ``~/time_offset`` (std_msgs/Float64, s; radar_bev_node deskews with it).
- ``/radar/bev_raw`` is subscribed to only while the radar's mounting is unknown (radar_bev_node
  draws raw BEVs only for a subscriber).
- Every pair counts: once the bootstrap has found the radar's mounting, the pairs drawn before it
  (at most ``KEEP_SOURCES``) are registered again, deskewed -- from their kept scans
  (``node.input: scans``), or (``bev``) as radar_bev_node publishes its held scans deskewed.
"""
from __future__ import annotations

import atexit
import contextlib
import functools
import math
import multiprocessing
import os
import queue
import shlex
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
from rclpy.node import Node

from ..bev import BevGrid, to_uint8
from ..datasets.sources import DEFAULT_TOPICS, MessageDecoder, msgtype_of
from ..errors import ConfigError, DecodeError
from ..messages import image_message, message_types
from ..pipeline import (KEEP_SOURCES, Calibrator, init_registration_worker, register_in_worker,
                        warm_registration_worker)
from ..plots import overlay_image
from ..state_file import move_aside, read_state, write_state
from ..transforms import quaternion
from .common import (BadInput, bad_input_warning, declare_parameters, latched_qos, main_for, sensor_qos,
                     steady_timer, trajectory_batch_topic)

NAME = "radar_lidar_calibration"
#: the inputs that are scans (or BEVs); at most SCANS_WAITING of them wait for the front end, the
#: rest are dropped and counted (IMU, odometry and poses always go on: deskewing needs every one)
SCANS = ("radar", "lidar", "radar_bev_raw", "radar_bev", "lidar_bev")
SCANS_WAITING = 16


_SPAWN_LOCK = threading.Lock()  # multiprocessing's spawn executable is one for the process


@functools.cache
def _python_ignoring_sigint() -> str | None:
    """Path of an executable that runs this Python with SIGINT ignored from its first instruction (a
    shell's ``trap '' INT``, kept through ``exec``; Python then installs no KeyboardInterrupt), in a
    private temporary folder removed at exit; None where that folder cannot hold executables."""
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
def _spawning_quietly():
    """While the registration workers are spawned: they start with SIGINT ignored (through
    :func:`_python_ignoring_sigint`), so a Ctrl-C to the process group while they import is not their
    end, nor a traceback in the log, and the node's own SIGINT handler stays in place (none is lost);
    and the node's script hidden from multiprocessing (the worker imports the package's functions,
    not rclpy and the node again: a second less). Where no such executable can be made, SIGINT is
    ignored in this process meanwhile instead (main thread only)."""
    import __main__
    from multiprocessing import spawn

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


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


class CalibrationNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NAME, **kwargs)
        p = declare_parameters(self)
        self.params = p
        self.types = message_types("rclpy")
        self.log = self.get_logger()
        from ..translate import make_translator

        self.grid = BevGrid.from_params(p)
        translator = make_translator(p["calibration.translator"], self.grid, p["calibration.model"] or None)
        self.cal = Calibrator(p, translator, p["calibration.method"])
        self.state_path = p["node.state_file"] or None
        self.state_moved = None  # where an unreadable or foreign state file went
        if self.state_path:
            self._restore(translator)
        self.decode = MessageDecoder(p)
        self.bad = BadInput(self.log)
        self.lock = threading.Lock()  # the Calibrator's statistics (worker) against the publishers
        self.queue: deque = deque()
        self.wake = threading.Condition()
        self.counts = {"pairs_dropped": 0, "pairs_processed": 0, "messages": 0, "inbox_dropped": 0}
        self.inbox: queue.Queue = queue.Queue()  # decoded samples for the front end (scans bounded below)
        self.scans_waiting = 0
        self.latency: deque = deque(maxlen=200)  # s, pair ready -> estimate published
        self.last_stamp = 0.0
        self.saved_converged = False
        self.running = True

        msg = self.types.msg
        latched = latched_qos()
        self.pub_tf = self.create_publisher(msg("geometry_msgs/msg/TransformStamped"), "~/extrinsic", latched)
        self.pub_pose = self.create_publisher(msg("geometry_msgs/msg/PoseWithCovarianceStamped"), "~/extrinsic_pose",
                                              latched)
        self.pub_meas = self.create_publisher(msg("geometry_msgs/msg/PoseWithCovarianceStamped"), "~/measurement", 10)
        self.pub_diag = self.create_publisher(msg("diagnostic_msgs/msg/DiagnosticArray"), "/diagnostics", 10)
        self.pub_debug = {k: self.create_publisher(self.types.Image, f"~/debug/{k}", 2)
                          for k in ("radar_bev", "translated", "lidar_bev", "overlay")}
        self.pub_static = None
        if p["node.publish_tf_static"]:
            try:
                from tf2_msgs.msg import TFMessage

                self.pub_static = self.create_publisher(TFMessage, "/tf_static", latched)
            except ImportError:
                self.log.info("tf2_msgs is not importable: /tf_static is not published (~/extrinsic is)")
        self.callbacks = {}  # sensor -> subscription callback (the tests feed them directly)
        self.arrived: dict[str, float] = {}  # topic -> monotonic time of its last good message
        self.received: dict[str, int] = {}  # topic -> messages that arrived (good or bad)
        self.last_mode = None
        self.pub_mount = self.create_publisher(msg("geometry_msgs/msg/TransformStamped"), "~/radar_mount", latched)
        self.published_mount = None
        self.pub_offset = self.create_publisher(msg("std_msgs/msg/Float64"), "~/time_offset", latched)
        self.published_offset = None
        self.held: dict = {}  # radar stamp -> a bootstrap pair's scans, until its deskewed radar BEV comes (bev)
        self.early: dict = {}  # radar stamp -> a deskewed BEV of before the mounting that came before its pair asked
        self.raw_newest = -math.inf  # s: the newest raw radar BEV taken (bev)
        self.redo: deque = deque()  # pairs drawn again: registered before the queue's, never dropped
        self.bev_front = None
        self.raw_subscription = self.raw_timer = None  # /radar/bev_raw, while the radar's mounting is unknown
        if p["node.input"] == "bev":
            from ..frontend import BevFrontEnd

            self.bev_front = BevFrontEnd(p)
            self.bev_front.keep_sources = self.cal.frontend.keep_sources  # the bootstrap's pairs, to redo
            self.bev_front.time_offset = self.cal.frontend.time_offset  # a restored one included
            for sensor, topic in (("radar_bev_raw", "/radar/bev_raw"), ("radar_bev", "/radar/bev"),
                                  ("lidar_bev", "/lidar/bev")):
                self.callbacks[sensor] = self._callback(sensor, topic)
                if sensor == "radar_bev_raw" and self.cal.frontend.estimate is not None:
                    continue  # the mounting is known (a guess or a restored state): the raw BEVs are not needed
                sub = self.create_subscription(self.types.Image, topic, self.callbacks[sensor], sensor_qos(p, 20))
                if sensor == "radar_bev_raw":
                    self.raw_subscription = sub
                    self.raw_timer = steady_timer(self, 0.5, self._drop_raw_subscription)
            self.callbacks["pose"] = self._callback("pose", trajectory_batch_topic(p))
            self.create_subscription(msg("nav_msgs/msg/Path"), trajectory_batch_topic(p), self.callbacks["pose"],
                                     sensor_qos(p, 100))
        for sensor, topic in DEFAULT_TOPICS.items() if self.bev_front is None else ():
            # deep queues: a callback busy with a pair (or a GIL held by registration) must not cost samples
            depth = {"imu": 2000, "odom": 400, "lidar": 20, "radar": 10}[sensor]
            self.callbacks[sensor] = self._callback(sensor, topic)
            self.create_subscription(msg(msgtype_of(sensor, self.resolve_topic_name(topic))), topic,
                                     self.callbacks[sensor], sensor_qos(p, depth))
        steady_timer(self, float(p["node.diagnostics_period"]), self.publish_diagnostics)
        self.save_lock = threading.Lock()
        self.saver = None
        self.stopped = threading.Event()  # set by close(): the saver's wait ends
        if self.state_path:  # its own thread: a YAML dump and an fsync never hold up the executor
            self.saver = threading.Thread(target=self._save_periodically, name="state_saver", daemon=True)
            self.saver.start()
        self.pool = None
        self.pool_lock = threading.Lock()
        self.warm = None  # the workers' warm-ups (futures): their s in /diagnostics once done
        self.registering = 0  # the pairs in the workers now: pending as much as the queued ones
        self.pool_started, self.pool_backoff = 0.0, 0.0  # s: when the worker was made; wait before the next
        self._pool()
        self.front = threading.Thread(target=self._front, name="front_end", daemon=True)
        self.workers = [threading.Thread(target=self._work, name=f"registration_{k}", daemon=True)
                        for k in range(int(p["node.registration_workers"]))]
        self.front.start()
        for worker in self.workers:
            worker.start()
        if self.cal.stats.used:
            self.publish_estimate()
        self.publish_mount()  # an initial guess or a restored estimate: radar_bev_node deskews at once
        self.publish_time_offset()

    def _restore(self, translator) -> None:
        """The state file, restored; an unreadable or foreign one is moved aside (or, with
        ``node.state_file_policy: strict``, the node does not start)."""
        try:
            state = read_state(self.state_path)
            if state is None:
                return
            saved = state.get("configuration") or {}
            mine = self.cal.configuration()
            differ = [f"{k} {saved[k]!r} (this node: {mine[k]!r})" for k in mine if k in saved and saved[k] != mine[k]]
            if differ:
                raise ConfigError(f"{self.state_path}: a state file of another configuration: {', '.join(differ)}")
            self.cal.restore(state)
        except Exception as exc:  # noqa: BLE001 -- unreadable, foreign, or not restorable: never the node's end
            cause = exc if isinstance(exc, ConfigError) else ConfigError(
                f"{self.state_path}: cannot be restored ({type(exc).__name__}: {exc})")
            if self.params["node.state_file_policy"] == "strict":
                raise cause from exc
            self.cal = Calibrator(self.params, translator, self.params["calibration.method"])
            try:
                self.state_moved = move_aside(self.state_path)
            except OSError as err:  # e.g. a read-only folder: the file stays, and is not written over
                self.log.error(f"{cause}; it cannot be moved aside ({err}): starting fresh, without a state file")
                self.state_path = None
                return
            self.log.error(f"{cause}; moved aside to {self.state_moved}; starting fresh")
            return
        self.log.info(f"restored {len(state.get('measurements', []))} measurements from {self.state_path}: "
                      f"estimate {np.round(self.cal.stats.estimate, 4).tolist()}")

    # ------------------------------------------------------------------ input (executor thread)

    def _callback(self, sensor: str, topic: str):
        def callback(msg):
            name = self.resolve_topic_name(topic)
            self.received[name] = self.received.get(name, 0) + 1
            try:
                sample = self._decode(sensor, msg, name)
            except Exception as exc:  # noqa: BLE001 -- a bad message costs itself, never the node
                self.bad.report(exc, name)
                return
            self.counts["messages"] += 1
            self.arrived[name] = time.monotonic()
            if sensor in SCANS:
                with self.wake:
                    if self.scans_waiting >= SCANS_WAITING:  # the front end is behind: scans go, motion stays
                        self.counts["inbox_dropped"] += 1
                        return
                    self.scans_waiting += 1
            self.inbox.put((sensor, name, sample))

        return callback

    def _decode(self, sensor: str, msg, topic: str):
        if sensor in ("radar_bev_raw", "radar_bev", "lidar_bev"):
            from ..messages import stamp_seconds
            from ..radar import image_array

            image = image_array(msg, topic)
            if image.shape != self.grid.shape:
                raise DecodeError(topic, "height x width", f"{image.shape[0]} x {image.shape[1]}",
                                  f"the BEV grid's {self.grid.shape[0]} x {self.grid.shape[1]}")
            if image.dtype.kind == "f" and not np.all(np.isfinite(image)):
                raise DecodeError(topic, "data", "non-finite pixels", "finite values in [0, 1]")
            return stamp_seconds(msg.header.stamp), image.astype(np.float32, copy=False)
        if sensor == "pose":  # a batch
            return [(o.stamp, o.T_frame_child) for o in self.decode("path", msg, topic)]
        return self.decode(sensor, msg, topic)

    def _front_add(self, sensor: str, sample) -> list:
        """One sample into the front end: the scans' (node.input scans) or the BEVs' (bev)."""
        if self.bev_front is None:
            add = {"radar": "add_radar", "lidar": "add_lidar", "imu": "add_imu", "odom": "add_odometry"}[sensor]
            return getattr(self.cal.frontend, add)(sample)
        if sensor == "pose":
            return self.bev_front.add_poses(sample)
        stamp, data = sample
        if sensor == "lidar_bev":
            return self.bev_front.add_lidar_bev(stamp, data)
        mount_known = self.cal.frontend.estimate is not None
        with self.lock:
            held = self.held.pop(stamp, None) if sensor == "radar_bev" else None
        if held is not None:  # a bootstrap pair's radar, now deskewed: registered before the queue's
            with self.wake:
                self.redo.append(self.bev_front.redraw(held, data))
                self.wake.notify()
            return []
        if (sensor == "radar_bev") != mount_known:
            return []  # before the mounting is known the raw BEVs count, after it the deskewed ones
        if sensor == "radar_bev_raw":
            self.raw_newest = max(self.raw_newest, stamp)
        elif stamp <= self.raw_newest:
            # a scan of before the mounting, deskewed now: its pair was formed raw (and, still queued,
            # will be drawn again with this BEV), so it is not paired again: its old stamp would
            # reset the pairing
            with self.lock:
                self.early[stamp] = data
                while len(self.early) > KEEP_SOURCES:
                    self.early.pop(min(self.early))
            return []
        return self.bev_front.add_radar_bev(stamp, data, sensor == "radar_bev")

    # ------------------------------------------------------------------ front end (its own thread)

    def _front(self) -> None:
        """Pairs, deskew and BEVs, off the executor: the callbacks only decode and queue."""
        while self.running:
            try:
                sensor, name, sample = self.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if sensor in SCANS:
                with self.wake:
                    self.scans_waiting -= 1
            try:
                pairs = self._front_add(sensor, sample)
                self._redraw()
            except Exception as exc:  # never lose the node (or the estimate) to one bad sample
                self.bad.report(exc, name)
                continue
            for pair in pairs:
                self._enqueue(pair)

    def _redraw(self) -> None:
        """The pairs the Calibrator wants drawn again (deskewed, once the mounting is known), drawn
        here from their kept scans (node.input scans; in bev mode they wait in :attr:`held`)."""
        if self.bev_front is not None or not self.cal.redo:
            return
        with self.lock:
            sources, self.cal.redo = self.cal.redo, []
        pairs = [self.cal.frontend.draw(src) for src in sources]
        with self.wake:
            self.redo.extend(pairs)
            self.wake.notify()

    def _hold(self) -> list:
        """(bev, under the lock) the pairs to draw again wait for radar_bev_node's deskewed BEVs of
        their scans, which it publishes once it gets the mounting: held before that is published.
        Returns those whose deskewed BEV came already (a pair still queued when it came)."""
        self.bev_front.keep_sources = self.cal.frontend.keep_sources
        ready = []
        if self.cal.redo:
            for src in self.cal.redo:
                image = self.early.pop(src.radar_stamp, None)
                if image is not None:
                    ready.append(self.bev_front.redraw(src, image))
                else:
                    self.held[src.radar_stamp] = src
            self.cal.redo = []
            while len(self.held) > KEEP_SOURCES:
                self.held.pop(min(self.held))
        return ready

    def _enqueue(self, pair) -> None:
        """Queue a pair for registration; when the queue is full the oldest waiting one goes (counted).
        During the bootstrap the queue holds its pairs: none of them is dropped."""
        limit = int(self.params["node.max_pending_pairs"])
        if self.cal.bootstrap is not None:
            limit = max(limit, self.cal.bootstrap_pairs)
        with self.wake:
            while len(self.queue) >= limit:
                self.queue.popleft()
                self.counts["pairs_dropped"] += 1
            self.queue.append((time.monotonic(), pair))
            self.wake.notify()

    # ------------------------------------------------------------------ registration (worker thread)

    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and not self.queue and not self.redo:
                    self.wake.wait(0.5)
                if not self.running:
                    return
                ready, pair = (time.monotonic(), self.redo.popleft()) if self.redo else self.queue.popleft()
                self.registering += 1
            submitting = False  # an error while submitting is the pool's, not the registration's
            pool = None
            try:
                with self.lock:
                    start = self.cal.start(pair)
                submitting = True
                pool = self._pool()
                future = pool.submit(register_in_worker, pair.radar_bev, pair.lidar_bev, start)
                submitting = False
                reg = future.result(timeout=300)
                with self.lock:
                    m = self.cal.take(pair, reg.x, reg.y, reg.yaw, reg.score, reg.radar, reg.fallback)
                    misfit = self.cal.misfit_once()
                    if misfit:
                        self.get_logger().warning(misfit)
                    redrawn = []
                    if self.bev_front is not None:  # the BEV pairs are compensated with the same time offset
                        self.bev_front.time_offset = self.cal.frontend.time_offset
                        redrawn = self._hold()
                    self.counts["pairs_processed"] += 1
                    self.last_stamp = max(self.last_stamp, pair.stamp)
                with self.wake:
                    self.registering -= 1
                    if redrawn:
                        self.redo.extend(redrawn)
                        self.wake.notify_all()
            except Exception as exc:  # a failed registration (or a lost worker, made again) costs one pair
                with self.wake:
                    self.registering -= 1
                if not self.running:
                    return
                self.bad.report(exc, "registration")
                if submitting or isinstance(exc, (BrokenProcessPool, TimeoutError)):
                    # a pool that failed may still hold the pair (a submit that raised keeps its
                    # work item): it goes, and a new one is made (after a wait, if it died young)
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
                continue
            try:
                if pair.mode != self.last_mode:
                    if self.last_mode is not None:  # e.g. the IMU stopped: deskewing falls back, and says so
                        self.log.warning(f"deskew: {self.last_mode} -> {pair.mode} (modes: imu+odometry > imu > "
                                         "odometry > none; a sensor stopped or came back)")
                    self.last_mode = pair.mode
                if m.accepted:
                    self.publish_measurement(m)
                    self.publish_estimate()
                self.publish_mount()
                self.publish_time_offset()
                self.latency.append(time.monotonic() - ready)
                if self.get_parameter("node.debug_images").value:  # dynamic: read each time
                    self.publish_debug(pair, reg.radar)
                if self.state_path and not self.saved_converged and self.converged():
                    self.saved_converged = True
                    self.save_state()
                    self.log.info(f"converged after {self.cal.stats.used} pairs; state saved to {self.state_path}")
            except Exception as exc:  # publishing after shutdown, or a debug image gone wrong
                if not self.running:
                    return
                self.bad.report(exc, "publishing")

    def _pool(self) -> ProcessPoolExecutor:
        """The registration worker processes (``node.registration_workers``): translation and
        registration run there, so they hold no lock the executor and the front end need (the
        GIL included); with two (the default), one registers while the node takes in the other's
        result, and the worker is not idle in between."""
        with self.pool_lock:
            if self.pool is None and self.running:
                self.pool_started = time.monotonic()
                n = int(self.params["node.registration_workers"])
                with _spawning_quietly():
                    self.pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=init_registration_worker,
                                                    initargs=(dict(self.params),))
                    # started now, not on the first pair: imports and a model take seconds, the bootstrap's pairs none
                    self.warm = [self.pool.submit(warm_registration_worker) for _ in range(n)]
            return self.pool

    def _warm_s(self):
        """s the registration workers took to start and warm up; 'starting' until then."""
        warm = self.warm
        if warm is None or not all(w.done() for w in warm):
            return "starting"
        try:
            return round(max(w.result() for w in warm), 2)
        except Exception as exc:  # noqa: BLE001 -- a worker that failed: the pairs' errors say the rest
            return f"failed: {type(exc).__name__}"

    def _stop_pool(self, pool=None) -> None:
        """Stop the workers (all of them: a broken pool cannot be mended); ``pool``: only if it is
        still that one (another registration thread may have made a new one meanwhile)."""
        with self.pool_lock:
            if pool is not None and self.pool is not pool:
                return
            pool, self.pool = self.pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)

    def converged(self) -> bool:
        with self.lock:
            return bool(self.cal.stats.summary()["converged"])

    # ------------------------------------------------------------------ output

    def _header(self, stamp: float):
        return self.types.header(stamp, str(self.params["lidar_frame"]))

    def _pose(self, x: float, y: float, yaw: float):
        msg = self.types.msg
        qx, qy, qz, qw = yaw_quaternion(yaw)
        return msg("geometry_msgs/msg/Pose")(position=msg("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
                                             orientation=msg("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw))

    @staticmethod
    def covariance6(cov3) -> list[float]:
        """6 x 6 (x, y, z, roll, pitch, yaw) from the 3 x 3 of (x, y, yaw); z, roll and pitch are not
        estimated: variance 1e6 (unknown)."""
        c = np.diag([0.0, 0.0, 1e6, 1e6, 1e6, 0.0])
        cov3 = np.asarray(cov3, float)
        unknown = ~np.isfinite(np.diag(cov3))
        cov3 = np.nan_to_num(cov3, nan=0.0, posinf=0.0, neginf=0.0)  # unknown: no correlation ...
        cov3[np.diag_indices(3)] = np.where(unknown, 1e6, np.diag(cov3))  # ... and a huge variance
        idx = [0, 1, 5]
        for i, a in enumerate(idx):
            for j, b in enumerate(idx):
                c[a, b] = cov3[i, j]
        return c.ravel().tolist()

    def publish_estimate(self) -> None:
        with self.lock:
            s = self.cal.stats.summary()
            stamp = self.last_stamp or self.cal.stats.last_stamp or 0.0
        x, y, yaw = s["estimate"]
        if not all(np.isfinite([x, y, yaw])):
            return
        msg = self.types.msg
        tf = msg("geometry_msgs/msg/TransformStamped")(header=self._header(stamp),
                                                       child_frame_id=str(self.params["radar_frame"]))
        tf.transform.translation.x, tf.transform.translation.y = float(x), float(y)
        q = yaw_quaternion(yaw)
        tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w = q
        pose = msg("geometry_msgs/msg/PoseWithCovarianceStamped")(header=self._header(stamp))
        pose.pose.pose = self._pose(x, y, yaw)
        pose.pose.covariance = self.covariance6(s["covariance"])
        self.pub_tf.publish(tf)
        self.pub_pose.publish(pose)
        if self.pub_static is not None:
            from tf2_msgs.msg import TFMessage

            self.pub_static.publish(TFMessage(transforms=[tf]))

    def publish_mount(self) -> None:
        """``~/radar_mount`` (latched): the T_lidar_radar radar_bev_node deskews with (the bootstrap's,
        then the running estimate), when it moved by more than 1 cm or 0.05 deg."""
        est = self.cal.frontend.estimate
        if est is None:
            return
        old = self.published_mount
        if old is not None and abs(est[0] - old[0]) < 0.01 and abs(est[1] - old[1]) < 0.01 \
                and abs(math.remainder(est[2] - old[2], 2 * math.pi)) < math.radians(0.05):
            return
        self.published_mount = tuple(est)
        tf = self.types.msg("geometry_msgs/msg/TransformStamped")(header=self._header(self.last_stamp),
                                                                  child_frame_id=str(self.params["radar_frame"]))
        tf.transform.translation.x, tf.transform.translation.y = float(est[0]), float(est[1])
        q = yaw_quaternion(est[2])
        tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w = q
        self.pub_mount.publish(tf)

    def publish_time_offset(self) -> None:
        """``~/time_offset`` (latched, s): the radar's time offset the pairs are compensated with."""
        offset = float(self.cal.frontend.time_offset)
        if self.published_offset is not None and offset == self.published_offset:
            return
        self.published_offset = offset
        self.pub_offset.publish(self.types.msg("std_msgs/msg/Float64")(data=offset))

    def publish_measurement(self, m) -> None:
        with self.lock:
            std = np.nan_to_num(np.asarray(self.cal.stats.summary()["std"], float), nan=1e3)
        pose = self.types.msg("geometry_msgs/msg/PoseWithCovarianceStamped")(header=self._header(m.stamp))
        pose.pose.pose = self._pose(m.x, m.y, m.yaw)
        pose.pose.covariance = self.covariance6(np.diag(std ** 2))  # the per-pair spread so far
        self.pub_meas.publish(pose)

    def publish_debug(self, pair, radar) -> None:
        stamp, frame = pair.stamp, str(self.params["lidar_frame"])
        for key, image in (("radar_bev", pair.radar_bev), ("translated", radar), ("lidar_bev", pair.lidar_bev)):
            if image is not None and self.pub_debug[key].get_subscription_count():
                self.pub_debug[key].publish(image_message(to_uint8(np.clip(image, 0, 1), 1.0), stamp,
                                                          str(self.params["radar_frame"]) if key != "lidar_bev"
                                                          else frame, self.types))
        if radar is not None and self.pub_debug["overlay"].get_subscription_count():
            with self.lock:
                est = self.cal.stats.estimate
            if np.all(np.isfinite(est)):
                rgb = overlay_image(pair.lidar_bev, radar, self.grid, est)
                msg = self.types.Image(header=self.types.header(stamp, frame), height=rgb.shape[0], width=rgb.shape[1],
                                       encoding="rgb8", is_bigendian=0, step=rgb.shape[1] * 3,
                                       data=rgb.tobytes())
                self.pub_debug["overlay"].publish(msg)

    def diagnostics_values(self) -> dict:
        """The running statistics and counters /diagnostics carries (strings by key)."""
        with self.lock:
            s = self.cal.stats.summary()
            modes = dict(self.cal.modes)
            boot = len(self.cal.skipped)
        est, std = s["estimate"], s["std"]
        lat = np.array(self.latency) if self.latency else np.zeros(1)
        pairer = (self.bev_front or self.cal.frontend).pairer
        values = {
            "x": est[0], "y": est[1], "yaw_deg": math.degrees(est[2]) if np.isfinite(est[2]) else float("nan"),
            "mean_x": s["mean"][0], "mean_y": s["mean"][1],
            "mean_yaw_deg": math.degrees(s["mean"][2]) if np.isfinite(s["mean"][2]) else float("nan"),
            "std_x": std[0], "std_y": std[1], "std_yaw_deg": math.degrees(std[2]) if np.isfinite(std[2]) else float("nan"),
            "time_offset_ms": 1e3 * s["time_offset"], "time_offset_std_ms": 1e3 * s["time_offset_std"],
            "time_offset_compensated_ms": 1e3 * float(self.cal.frontend.time_offset),
            "time_offset_observable": s["time_offset_observable"],
            "time_offset_in_window": s["time_offset_in_window"],
            "advice": self.cal.advice(s),
            "translator_fallbacks": self.cal.fallbacks["fallbacks"], "translator_guarded": self.cal.fallbacks["guarded"],
            "standard_error_x": s["standard_error"][0], "standard_error_y": s["standard_error"][1],
            "range_bias_sensitivity_x": s["range_bias_sensitivity"][0],
            "range_bias_sensitivity_y": s["range_bias_sensitivity"][1],
            "pairs_used": s["pairs_used"], "pairs_rejected": s["pairs_rejected"], "pairs_bootstrap": boot,
            "converged": s["converged"], "pairs_processed": self.counts["pairs_processed"],
            "pairs_dropped": self.counts["pairs_dropped"], "pairs_pending": len(self.queue) + self.registering,
            "latency_ms_mean": 1e3 * float(lat.mean()), "latency_ms_max": 1e3 * float(lat.max()),
            "deskew_modes": modes, "messages": self.counts["messages"], "inbox": self.inbox.qsize(),
            "inbox_dropped": self.counts["inbox_dropped"], "worker_ready_s": self._warm_s(),
        }
        for k, v in getattr(pairer, "counts", {}).items():
            values[f"pairing_{k}"] = v
        if self.bev_front is None:  # the node's own trajectory fusion
            traj = self.cal.frontend.trajectory
            for k, v in traj.dropped.items():
                values[f"trajectory_dropped_{k}"] = v
            values["trajectory_resets"] = traj.resets
        else:
            values["pose_buffer_resets"] = self.bev_front.poses.resets
        for k, v in self.decode.dropped_points.items():
            values[f"non-finite points dropped {k}"] = v
        now = time.monotonic()
        for topic, t in list(self.arrived.items()):
            values[f"age_s {topic}"] = round(now - t, 2)
        for topic, n in list(self.received.items()):
            values[f"received {topic}"] = n
        for k, v in self.bad.snapshot().items():
            values[f"bad_input {k}"] = v
        if self.state_moved:
            values["state_file_moved_aside"] = str(self.state_moved)
        return values

    def _drop_raw_subscription(self) -> None:
        """(timer) Once the radar's mounting is known, /radar/bev_raw is not taken any more:
        radar_bev_node then draws no raw BEV for a topic nobody takes."""
        if self.cal.frontend.estimate is not None:
            self.destroy_subscription(self.raw_subscription)
            self.destroy_timer(self.raw_timer)
            self.raw_subscription = self.raw_timer = None

    def publish_diagnostics(self) -> None:
        msg = self.types.msg
        values = self.diagnostics_values()
        stale = [k[6:] for k, v in values.items() if k.startswith("age_s ") and v > 2.0]
        text = "converged" if values["converged"] else f"calibrating ({values['pairs_used']} pairs used)"
        if values["advice"]:
            text += f"; {values['advice']}"
        if self.state_moved:
            text += f"; the state file could not be restored and was moved aside to {self.state_moved}"
        if stale:
            text += f"; no message for over 2 s on {', '.join(stale)}"
        bad = bad_input_warning(self.bad)
        if bad:
            text += f"; {bad}"
        status = msg("diagnostic_msgs/msg/DiagnosticStatus")(
            level=bytes([0 if values["converged"] and not stale and not bad else 1]), name=f"{NAME}: T_lidar_radar",
            message=text,
            hardware_id=f"{self.params['lidar_frame']}->{self.params['radar_frame']}",
            values=[msg("diagnostic_msgs/msg/KeyValue")(key=k, value=str(v)) for k, v in values.items()])
        arr = msg("diagnostic_msgs/msg/DiagnosticArray")(header=self.types.header(0.0, ""), status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def _save_periodically(self) -> None:
        """The saver thread: the state file every ``node.state_period`` s until :meth:`close` (one
        thread for the node's life, not one per save)."""
        period = float(self.params["node.state_period"])
        while not self.stopped.wait(period):
            try:
                self.save_state()
            except Exception as exc:  # noqa: BLE001 -- the next save comes whatever happened
                self.bad.report(exc, f"state file {self.state_path}")

    def save_state(self) -> None:
        """Write the state file (atomically); one writer at a time, each with a fresh snapshot."""
        if not self.state_path:
            return
        with self.save_lock:
            with self.lock:
                result, state = self.cal.result(with_pairs=False), self.cal.state()
            try:
                write_state(self.state_path, result, state)
            except OSError as exc:  # e.g. a full disk: the old file stays whole, the estimate stays in memory
                self.bad.report(exc, f"state file {self.state_path}")

    def close(self) -> None:
        """Stop the worker and save the state (called on shutdown)."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        self._stop_pool()  # a pair in flight is given up: the statistics stay as they are
        self.front.join(timeout=30)
        for worker in self.workers:
            worker.join(timeout=30)
        self.stopped.set()
        if self.saver is not None:
            self.saver.join(timeout=30)
        self.save_state()


def main(argv=None) -> int:
    return main_for(CalibrationNode, argv, NAME, free_payloads=True)

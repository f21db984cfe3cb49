"""calibration_node (node ``radar_lidar_calibration``): radar polar images, LiDAR clouds, IMU and
odometry in; the running estimate of T_lidar_radar out. It drives the same
:class:`~..pipeline.Calibrator` as ``radar-lidar-calib calibrate``.

- The subscription callbacks only decode and queue; a front-end thread feeds the motion front
  end (pairs under ``t_max``, deskew, BEVs), so the executor never waits on computation.
  Translation and registration run in a worker process (driven by a thread), fed by a queue of at most
  ``node.max_pending_pairs`` pairs: when it is full the **oldest waiting pair is dropped** (and
  counted), so the newest data is used, the queue never grows and the executor never stalls.
- Published (``~`` = ``/radar_lidar_calibration``): ``~/extrinsic`` (TransformStamped) and
  ``~/extrinsic_pose`` (PoseWithCovarianceStamped), latched; ``~/measurement`` per accepted pair;
  ``/diagnostics`` every ``node.diagnostics_period``; debug images ``~/debug/{radar_bev,
  translated,lidar_bev,overlay}``; ``/tf_static`` when tf2_msgs is importable.
- ``node.state_file``: saved atomically on convergence, every ``node.state_period`` s and on
  shutdown; restored at start (the estimate is published at once and the statistics go on).
"""
from __future__ import annotations

import math
import multiprocessing
import queue
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
from rclpy.node import Node

from ..bev import BevGrid, to_uint8
from ..datasets.sources import DEFAULT_TOPICS, MSGTYPES, MessageDecoder
from ..errors import ConfigError
from ..messages import image_message, message_types
from ..pipeline import Calibrator, init_registration_worker, register_in_worker
from ..plots import overlay_image
from ..state_file import read_state, write_state
from ..transforms import quaternion
from .common import BadInput, declare_parameters, latched_qos, main_for, sensor_qos

NAME = "radar_lidar_calibration"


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
        if self.state_path:
            state = read_state(self.state_path)
            if state is not None:
                self.cal.restore(state)
                self.log.info(f"restored {len(state.get('measurements', []))} measurements from {self.state_path}: "
                              f"estimate {np.round(self.cal.stats.estimate, 4).tolist()}")
        self.decode = MessageDecoder(p)
        self.bad = BadInput(self.log)
        self.lock = threading.Lock()  # the Calibrator's statistics (worker) against the publishers
        self.queue: deque = deque()
        self.wake = threading.Condition()
        self.counts = {"pairs_dropped": 0, "pairs_processed": 0, "messages": 0, "inbox_dropped": 0}
        self.inbox: queue.Queue = queue.Queue(maxsize=20000)  # decoded samples for the front end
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
        self.arrived: dict[str, float] = {}  # sensor -> monotonic time of its last good message
        self.last_mode = None
        for sensor, topic in DEFAULT_TOPICS.items():
            # deep queues: a callback busy with a pair (or a GIL held by registration) must not cost samples
            depth = {"imu": 2000, "odom": 400, "lidar": 20, "radar": 10}[sensor]
            self.callbacks[sensor] = self._callback(sensor, topic)
            self.create_subscription(msg(MSGTYPES[sensor]), topic, self.callbacks[sensor], sensor_qos(p, depth))
        self.create_timer(float(p["node.diagnostics_period"]), self.publish_diagnostics)
        if self.state_path:
            self.create_timer(float(p["node.state_period"]), self.save_state)
        self.pool = None
        self._pool()
        self.front = threading.Thread(target=self._front, name="front_end", daemon=True)
        self.worker = threading.Thread(target=self._work, name="registration", daemon=True)
        self.front.start()
        self.worker.start()
        if self.cal.stats.used:
            self.publish_estimate()

    # ------------------------------------------------------------------ input (executor thread)

    def _callback(self, sensor: str, topic: str):
        def callback(msg):
            name = self.resolve_topic_name(topic)
            try:
                sample = self.decode(sensor, msg, name)
            except (ValueError, ConfigError) as exc:
                self.bad.report(exc, name)
                return
            self.counts["messages"] += 1
            self.arrived[sensor] = time.monotonic()
            try:
                self.inbox.put_nowait((sensor, name, sample))
            except queue.Full:
                self.counts["inbox_dropped"] += 1

        return callback

    # ------------------------------------------------------------------ front end (its own thread)

    def _front(self) -> None:
        """Pairs, deskew and BEVs, off the executor: the callbacks only decode and queue."""
        add = {"radar": "add_radar", "lidar": "add_lidar", "imu": "add_imu", "odom": "add_odometry"}
        while self.running:
            try:
                sensor, name, sample = self.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            try:
                pairs = getattr(self.cal.frontend, add[sensor])(sample)
            except Exception as exc:  # never lose the node (or the estimate) to one bad sample
                self.bad.report(exc, name)
                continue
            for pair in pairs:
                self._enqueue(pair)

    def _enqueue(self, pair) -> None:
        with self.wake:
            while len(self.queue) >= int(self.params["node.max_pending_pairs"]):
                self.queue.popleft()
                self.counts["pairs_dropped"] += 1
            self.queue.append((time.monotonic(), pair))
            self.wake.notify()

    # ------------------------------------------------------------------ registration (worker thread)

    def _work(self) -> None:
        while True:
            with self.wake:
                while self.running and not self.queue:
                    self.wake.wait(0.5)
                if not self.running:
                    return
                ready, pair = self.queue.popleft()
            try:
                with self.lock:
                    start = self.cal.start()
                x, y, yaw, score, radar = self._pool().submit(register_in_worker, pair.radar_bev, pair.lidar_bev,
                                                              start).result()
                with self.lock:
                    m = self.cal.take(pair, x, y, yaw, score, radar)
                    self.counts["pairs_processed"] += 1
                    self.last_stamp = pair.stamp
            except Exception as exc:  # a failed registration (or a lost worker, made again) costs one pair
                self.bad.report(exc, "registration")
                if isinstance(exc, BrokenProcessPool):
                    self.pool = None
                continue
            if pair.mode != self.last_mode:
                if self.last_mode is not None:  # e.g. the IMU stopped: deskewing falls back, and says so
                    self.log.warning(f"deskew: {self.last_mode} -> {pair.mode} (modes: imu+odometry > imu > "
                                     "odometry > none; a sensor stopped or came back)")
                self.last_mode = pair.mode
            if m.accepted:
                self.publish_measurement(m)
                self.publish_estimate()
            self.latency.append(time.monotonic() - ready)
            if self.params["node.debug_images"]:
                self.publish_debug(pair, radar)
            if self.state_path and not self.saved_converged and self.converged():
                self.saved_converged = True
                self.save_state()
                self.log.info(f"converged after {self.cal.stats.used} pairs; state saved to {self.state_path}")

    def _pool(self) -> ProcessPoolExecutor:
        """The registration worker process: translation and registration run there, so they hold
        no lock the executor and the front end need (the GIL included)."""
        if self.pool is None:
            self.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=init_registration_worker, initargs=(dict(self.params),))
        return self.pool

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
        cov3 = np.nan_to_num(np.asarray(cov3, float), nan=1e6)
        idx = [0, 1, 5]
        for i, a in enumerate(idx):
            for j, b in enumerate(idx):
                c[a, b] = cov3[i, j]
        return c.ravel().tolist()

    def publish_estimate(self) -> None:
        with self.lock:
            s = self.cal.stats.summary()
            stamp = self.last_stamp or (self.cal.stats.measurements[-1].stamp if self.cal.stats.measurements else 0.0)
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
        pairer = self.cal.frontend.pairer
        values = {
            "x": est[0], "y": est[1], "yaw_deg": math.degrees(est[2]) if np.isfinite(est[2]) else float("nan"),
            "mean_x": s["mean"][0], "mean_y": s["mean"][1],
            "mean_yaw_deg": math.degrees(s["mean"][2]) if np.isfinite(s["mean"][2]) else float("nan"),
            "std_x": std[0], "std_y": std[1], "std_yaw_deg": math.degrees(std[2]) if np.isfinite(std[2]) else float("nan"),
            "pairs_used": s["pairs_used"], "pairs_rejected": s["pairs_rejected"], "pairs_bootstrap": boot,
            "converged": s["converged"], "pairs_processed": self.counts["pairs_processed"],
            "pairs_dropped": self.counts["pairs_dropped"], "pairs_pending": len(self.queue),
            "latency_ms_mean": 1e3 * float(lat.mean()), "latency_ms_max": 1e3 * float(lat.max()),
            "deskew_modes": modes, "messages": self.counts["messages"], "inbox": self.inbox.qsize(),
            "inbox_dropped": self.counts["inbox_dropped"],
        }
        for k, v in getattr(pairer, "counts", {}).items():
            values[f"pairing_{k}"] = v
        traj = self.cal.frontend.trajectory
        for k, v in traj.dropped.items():
            values[f"trajectory_dropped_{k}"] = v
        values["trajectory_resets"] = traj.resets
        for k, v in self.decode.dropped_points.items():
            values[f"non-finite points dropped {k}"] = v
        now = time.monotonic()
        for sensor, t in self.arrived.items():
            values[f"age_s {DEFAULT_TOPICS[sensor]}"] = round(now - t, 2)
        for k, v in self.bad.counts.items():
            values[f"bad_input {k}"] = v
        return values

    def publish_diagnostics(self) -> None:
        msg = self.types.msg
        values = self.diagnostics_values()
        stale = [k[6:] for k, v in values.items() if k.startswith("age_s ") and v > 2.0]
        text = "converged" if values["converged"] else f"calibrating ({values['pairs_used']} pairs used)"
        if stale:
            text += f"; no message for over 2 s on {', '.join(stale)}"
        status = msg("diagnostic_msgs/msg/DiagnosticStatus")(
            level=bytes([0 if values["converged"] and not stale else 1]), name=f"{NAME}: T_lidar_radar",
            message=text,
            hardware_id=f"{self.params['lidar_frame']}->{self.params['radar_frame']}",
            values=[msg("diagnostic_msgs/msg/KeyValue")(key=k, value=str(v)) for k, v in values.items()])
        arr = msg("diagnostic_msgs/msg/DiagnosticArray")(header=self.types.header(0.0, ""), status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def save_state(self) -> None:
        if not self.state_path:
            return
        with self.lock:
            result, state = self.cal.result(), self.cal.state()
        try:
            write_state(self.state_path, result, state)
        except OSError as exc:  # e.g. a full disk: the old file stays whole, the estimate stays in memory
            self.bad.report(exc, f"state file {self.state_path}")

    def close(self) -> None:
        """Stop the worker and save the state (called on shutdown)."""
        with self.wake:
            self.running = False
            self.wake.notify_all()
        self.front.join(timeout=30)
        self.worker.join(timeout=30)
        if self.pool is not None:
            self.pool.shutdown(wait=False, cancel_futures=True)
        self.save_state()


def main(argv=None) -> int:
    return main_for(CalibrationNode, argv, NAME)

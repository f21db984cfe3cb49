"""calibration_node (node ``radar_lidar_calibration``): radar and LiDAR BEVs (or scans), IMU,
odometry or poses in; T_lidar_radar out. A thin edge over the core: the same
:class:`~..pipeline.Calibrator` as ``radar-lidar-calib calibrate``, registration in worker
processes behind a bounded queue (:class:`~..workers.Registrations`), what is published as accepted
(:class:`~..publication.Publication`), the diagnostics' rule (:mod:`..health`).

- The subscription callbacks only decode and queue; a front-end thread feeds the motion front end
  (pairs under ``t_max``, deskew, BEVs), so the executor never waits on computation.
- Published (``~`` = ``/radar_lidar_calibration``): ``~/extrinsic`` (TransformStamped),
  ``~/extrinsic_pose`` (PoseWithCovarianceStamped) and ``/tf_static``: the **accepted** calibration
  only (``node.publish: accepted``), whole (z, roll, pitch from ``calibration.fixed``), latched;
  ``~/estimate`` the running estimate after every accepted pair; ``~/calibration_state`` (latched
  DiagnosticStatus: none, calibrating, accepted, change_pending, with the accepted calibration's
  values); ``~/measurement`` per accepted pair; ``/diagnostics``; debug images.
- ``node.state_file``: saved atomically on convergence, every ``node.state_period`` s and on
  shutdown, with the URDF joint, sensor-kit YAML and static_transform_publisher line beside it
  once converged (:mod:`..exports`); restored at start (its accepted calibration published at once).
- ``~/time_offset`` and ``~/radar_mount`` (latched): the offset and mounting radar_bev_node deskews
  with. ``/radar/bev_raw`` is taken only while the mounting is unknown.
- A detected change of the mounting or time offset (:mod:`..segments`) is logged as an error and
  flags the accepted calibration ``change_pending`` (/diagnostics at ERROR) until the new segment
  converges; ``~/new_segment`` (std_srvs/Trigger): "I re-mounted the radar", a new segment now.
- ``~/pair_period`` (latched Float64, s; 0: every pair): the pair rate (:mod:`..pair_rate`): every
  pair while calibrating (or one per ``pairing.calibrating_period`` once a segment has started, while
  no change builds), one per ``pairing.watch_period`` once converged; the BEV nodes draw only the scans of
  those pairs.
"""
from __future__ import annotations

from collections import deque
import math
import threading
import time

import numpy as np
from rclpy.node import Node

from .common import (bad_input_warning, BadInput, declare_parameters, latched_qos, main_for, sensor_qos, steady_timer,
                     trajectory_batch_topic)
from .. import health
from ..bev import BevGrid, to_uint8
from ..datasets.sources import DEFAULT_TOPICS, MessageDecoder, msgtype_of
from ..errors import DecodeError
from ..exports import write_exports
from ..messages import image_message, message_types, pose_message, status_message, transform_message
from ..pipeline import Calibrator, KEEP_SOURCES
from ..plots import overlay_image
from ..publication import Calibration, FixedParts, from_record, from_summary, Publication
from ..segments import describe
from ..state_file import restore, write_state
from ..transforms import matrix_from_planar
from ..workers import FrontThread, Registrations

NAME = "radar_lidar_calibration"
#: the inputs that are scans (or BEVs); at most SCANS_WAITING of them wait for the front end, the
#: rest are dropped and counted (IMU, odometry and poses always go on: deskewing needs every one)
SCANS = ("radar", "lidar", "radar_bev_raw", "radar_bev", "lidar_bev")
SCANS_WAITING = 16
#: the topics' own periods (s) the diagnostics judge them by, from the parameters
PERIODS = {"radar": "radar.scan_period", "radar_bev": "radar.scan_period", "radar_bev_raw": "radar.scan_period",
           "lidar": "lidar.scan_period", "lidar_bev": "lidar.scan_period"}


class CalibrationNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NAME, **kwargs)
        p = self.params = declare_parameters(self)
        self.types, self.log = message_types("rclpy"), self.get_logger()
        from ..translate import make_translator

        self.grid = BevGrid.from_params(p)
        translator = make_translator(p["calibration.translator"], self.grid, p["calibration.model"] or None)
        self.cal = Calibrator(p, translator, p["calibration.method"])
        self.fixed = FixedParts.from_params(p)
        self.state_path, self.state_moved = p["node.state_file"] or None, None
        initial = self._restore(translator) if self.state_path else None
        if initial is None and self.cal.initial is not None:
            initial = Calibration(*self.cal.initial, source="initial_guess", fixed=self.fixed)
        self.publication = Publication(p["node.publish"], self.fixed, initial)
        self.decode, self.bad, self.inputs = MessageDecoder(p), BadInput(self.log), health.Inputs()
        self.lock = threading.Lock()  # the Calibrator and the publication (registration threads) against the rest
        self.counts = {"messages": 0}
        self.latency: deque = deque(maxlen=200)  # s, pair ready -> estimate published
        self.last_stamp, self.saved_converged, self.last_mode = 0.0, False, None
        self.published_mount = self.published_offset = self.published_state = None

        msg, latched = self.types.msg, latched_qos()
        Transform, Pose = msg("geometry_msgs/msg/TransformStamped"), msg("geometry_msgs/msg/PoseWithCovarianceStamped")
        self.pub_tf = self.create_publisher(Transform, "~/extrinsic", latched)
        self.pub_pose = self.create_publisher(Pose, "~/extrinsic_pose", latched)
        self.pub_state = self.create_publisher(msg("diagnostic_msgs/msg/DiagnosticStatus"), "~/calibration_state",
                                               latched)
        self.pub_static = None
        if p["node.publish_tf_static"]:
            try:
                from tf2_msgs.msg import TFMessage

                self.pub_static = self.create_publisher(TFMessage, "/tf_static", latched)
            except ImportError:
                self.log.info("tf2_msgs is not importable: /tf_static is not published (~/extrinsic is)")
        self.publish_accepted(self.publication.accepted)  # the restored or CAD one: before anything else
        self.publish_state()
        self.pub_estimate = self.create_publisher(Pose, "~/estimate", latched)  # a late subscriber gets the latest
        self.pub_meas = self.create_publisher(Pose, "~/measurement", 10)
        self.pub_diag = self.create_publisher(msg("diagnostic_msgs/msg/DiagnosticArray"), "/diagnostics", 10)
        self.pub_debug = {k: self.create_publisher(self.types.Image, f"~/debug/{k}", 2)
                          for k in ("radar_bev", "translated", "lidar_bev", "overlay")}
        self.pub_mount = self.create_publisher(Transform, "~/radar_mount", latched)
        self.pub_offset = self.create_publisher(msg("std_msgs/msg/Float64"), "~/time_offset", latched)
        self.pub_period = self.create_publisher(msg("std_msgs/msg/Float64"), "~/pair_period", latched)
        self.published_period, self.period_lock = None, threading.Lock()  # threads that publish it, one at a time
        self.callbacks = {}  # sensor -> subscription callback (the tests feed them directly)
        self.bev_in = None  # node.input bev: the BEVs' routing (frontend.BevInput)
        self.raw_subscription = self.raw_timer = None  # /radar/bev_raw, while the radar's mounting is unknown
        if p["node.input"] == "bev":
            from ..frontend import BevInput

            self.bev_in = BevInput(p, KEEP_SOURCES)
            self.bev_in.front.keep_sources = self.cal.frontend.keep_sources  # the bootstrap's pairs, to redo
            self.bev_in.front.time_offset = self.cal.frontend.time_offset  # a restored one included
            for sensor, topic in (("radar_bev_raw", "/radar/bev_raw"), ("radar_bev", "/radar/bev"),
                                  ("lidar_bev", "/lidar/bev")):
                if sensor == "radar_bev_raw" and self.cal.frontend.estimate is not None:
                    continue  # the mounting is known (a guess or a restored state): the raw BEVs are not needed
                sub = self._subscribe(sensor, topic, self.types.Image, 20)
                if sensor == "radar_bev_raw":
                    self.raw_subscription = sub
                    self.raw_timer = steady_timer(self, 0.5, self._drop_raw_subscription)
            self._subscribe("pose", trajectory_batch_topic(p), msg("nav_msgs/msg/Path"), 100)
        for sensor, topic in DEFAULT_TOPICS.items() if self.bev_in is None else ():
            # deep queues: a callback busy with a pair (or a GIL held by registration) must not cost samples
            depth = {"imu": 2000, "odom": 400, "lidar": 20, "radar": 10}[sensor]
            self._subscribe(sensor, topic, msg(msgtype_of(sensor, self.resolve_topic_name(topic))), depth)
        steady_timer(self, float(p["node.diagnostics_period"]), self.publish_diagnostics)
        self.save_lock, self.saver, self.stopped = threading.Lock(), None, threading.Event()
        if self.state_path:  # its own thread: a YAML dump and an fsync never hold up the executor
            self.saver = threading.Thread(target=self._save_periodically, name="state_saver", daemon=True)
            self.saver.start()
        if self.cal.stats.used:
            self.publish_running(self.cal.stats.summary())
        self.publish_mount()  # an initial guess or a restored estimate: radar_bev_node deskews at once
        self.publish_time_offset()
        self.publish_pair_period()
        (self.cal.frontend if self.bev_in is None else self.bev_in.front).select = self._wants
        self.alarms_told, self.undone_told = self.cal.alarms, len(self.cal.undone)
        from std_srvs.srv import Trigger

        self.create_service(Trigger, "~/new_segment", self._new_segment)
        # last: a SIGINT while the node is made fails the steps above (rclpy's handler shut the context
        # down), and main_for closes only the nodes it made, so nothing may run yet that needs close()
        hold = lambda: self.cal.bootstrap_pairs if self.cal.bootstrap is not None else 0  # noqa: E731
        self.reg = Registrations(p, self._start_of, self._take, self.bad.report, hold)
        self.front = FrontThread(self._front_add, self.reg, self.bad.report, SCANS, SCANS_WAITING)

    def _subscribe(self, sensor: str, topic: str, msg_type, depth: int):
        self.callbacks[sensor] = self._callback(sensor, topic)
        self.inputs.take(self.resolve_topic_name(topic), float(self.params.get(PERIODS.get(sensor, ""), 0.0)))
        return self.create_subscription(msg_type, topic, self.callbacks[sensor], sensor_qos(self.params, depth))

    def _restore(self, translator) -> Calibration | None:
        """The state file restored (:func:`~..state_file.restore`); its accepted calibration, None if it
        has none. Restored partly, the Calibrator is made again fresh."""
        state, self.state_moved, why = restore(self.cal, self.state_path, self.params["node.state_file_policy"] == "strict")
        if why:
            self.log.error(why)
            self.cal = Calibrator(self.params, translator, self.params["calibration.method"])
            self.state_path = self.state_path if self.state_moved else None
        if state is None:
            return None
        self.log.info(f"restored {len(state.get('measurements', []))} measurements from {self.state_path}: "
                      f"estimate {np.round(self.cal.stats.estimate, 4).tolist()}")
        accepted, summary = from_record(state.get("accepted") or {}, self.fixed), self.cal.stats.summary()
        if accepted is None and summary["converged"]:  # a file of before the accepted calibration was saved
            accepted = from_summary(summary, self.fixed, "state_file", self.cal.stats.last_stamp or 0.0)
        return accepted

    # ------------------------------------------------------------------ input (executor thread)

    def _callback(self, sensor: str, topic: str):
        def callback(msg):
            name = self.resolve_topic_name(topic)
            self.inputs.count(name)
            try:
                sample = self._decode(sensor, msg, name)
            except Exception as exc:  # noqa: BLE001 -- a bad message costs itself, never the node
                self.bad.report(exc, name)
                return
            self.counts["messages"] += 1
            self.inputs.arrive(name)
            self.front.put(sensor, name, sample)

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

    def _front_add(self, sensor: str, sample) -> tuple[list, list]:
        """One sample into the front end, the scans' (node.input scans) or the BEVs' (bev): (new pairs,
        pairs drawn again)."""
        if self.bev_in is not None:
            return self.bev_in.add(sensor, sample, self.cal.frontend.estimate is not None)
        add = {"radar": "add_radar", "lidar": "add_lidar", "imu": "add_imu", "odom": "add_odometry"}[sensor]
        pairs, redo = getattr(self.cal.frontend, add)(sample), []
        if self.cal.redo:  # drawn again from their kept scans
            with self.lock:
                sources, self.cal.redo = self.cal.redo, []
            redo = [self.cal.frontend.draw(src) for src in sources]
        return pairs, redo

    def _wants(self, pair) -> bool:
        """(front thread) Whether a ready pair is drawn and registered: the pair rate (:mod:`..pair_rate`)."""
        with self.lock:
            wanted = self.cal.wants(pair)
        self.publish_pair_period()
        return wanted

    # ------------------------------------------------------------------ registration (worker threads)

    def _start_of(self, pair):
        with self.lock:
            return self.cal.start(pair)

    def _take(self, pair, reg, ready) -> list:
        """A pair's registration into the statistics, and what it changes published; the pairs to
        draw again."""
        with self.lock:
            m = self.cal.take(pair, reg.x, reg.y, reg.yaw, reg.score, reg.radar, reg.fallback)
            misfit = self.cal.misfit_once()
            redrawn = []
            if self.bev_in is not None:  # the BEV pairs are compensated with the same time offset
                self.bev_in.front.time_offset = self.cal.frontend.time_offset
                redrawn = self.bev_in.hold(self.cal.redo, self.cal.frontend.keep_sources)
                self.cal.redo = []
            self.last_stamp = max(self.last_stamp, pair.stamp)
            summary = self.cal.stats.summary()
            changes = self._changes_since()
            accepted = self.publication.update(summary, self.last_stamp, hold=self.cal.change_building())
        for line in changes:
            self.log.error(line)
        if misfit:
            self.log.warning(misfit)
        if pair.mode != self.last_mode:
            if self.last_mode is not None:  # e.g. the IMU stopped: deskewing falls back, and says so
                self.log.warning(f"deskew: {self.last_mode} -> {pair.mode} (modes: imu+odometry > imu > odometry > "
                                 "none; a sensor stopped or came back)")
            self.last_mode = pair.mode
        if m.accepted:
            self.publish_measurement(m, summary)
            self.publish_running(summary)
        if accepted is not None:
            self.publish_accepted(accepted)
            if self.state_path and accepted.source == "converged":
                write_exports(self.state_path.rsplit(".", 1)[0], accepted, self.params)
        self.publish_state()
        self.publish_mount()
        self.publish_time_offset()
        self.publish_pair_period()  # a suspected change: every pair again, at once
        self.latency.append(time.monotonic() - ready)
        if self.get_parameter("node.debug_images").value:  # dynamic: read each time
            self.publish_debug(pair, reg.radar)
        if self.state_path and not self.saved_converged and summary["converged"]:
            self.saved_converged = True
            self.save_state()
            self.log.info(f"converged after {summary['pairs_used']} pairs; state saved to {self.state_path}")
        return redrawn

    def _changes_since(self) -> list[str]:
        """(under the lock) The lines of the changes not told yet; each flags the accepted calibration."""
        fresh = self.cal.alarms - self.alarms_told
        records = self.cal.change_records()[-fresh:] if fresh > 0 else []
        undone = self.cal.undone[self.undone_told:]
        self.alarms_told, self.undone_told = self.cal.alarms, len(self.cal.undone)
        for _ in records:
            self.publication.change()
        return [describe(r) for r in records] + [
            f"the change at {u['stamp']:.3f} s was not confirmed by the pairs after it: undone, the segments "
            "are one again" for u in undone]

    def _new_segment(self, request, response):
        """(service ~/new_segment) The operator re-mounted the radar: a new segment from now."""
        with self.lock:
            self.cal.new_segment(self.last_stamp or None)
            lines = self._changes_since()
        for line in lines:
            self.log.error(line)
        self.publish_state()
        response.success, response.message = True, lines[-1] if lines else "a new segment"
        return response

    # ------------------------------------------------------------------ output

    def _frames(self):
        return str(self.params["lidar_frame"]), str(self.params["radar_frame"])

    def publish_accepted(self, cal: Calibration | None) -> None:
        """The accepted calibration on ~/extrinsic, ~/extrinsic_pose and /tf_static."""
        if cal is None:
            return
        parent, child = self._frames()
        tf = transform_message(cal.matrix(), cal.stamp, parent, child, self.types)
        self.pub_tf.publish(tf)
        self.pub_pose.publish(pose_message(cal.matrix(), cal.covariance6(), cal.stamp, parent, self.types))
        if self.pub_static is not None:
            from tf2_msgs.msg import TFMessage

            self.pub_static.publish(TFMessage(transforms=[tf]))

    def publish_state(self) -> None:
        """~/calibration_state (latched) when it changed: the state word and the accepted calibration."""
        with self.lock:
            record = self.publication.record()
        if record == self.published_state:
            return
        self.published_state = record
        level = {"accepted": 0, "change_pending": 2}.get(record["state"], 1)
        self.pub_state.publish(status_message(f"{NAME}: calibration state", level, record["state"], record,
                                              self.types, "->".join(self._frames())))

    def publish_running(self, summary: dict) -> None:
        running = from_summary(summary, self.fixed, "running", self.last_stamp or self.cal.stats.last_stamp or 0.0)
        if running is not None:
            self.pub_estimate.publish(pose_message(running.matrix(), running.covariance6(), running.stamp,
                                                   self._frames()[0], self.types))

    def publish_mount(self) -> None:
        """``~/radar_mount`` (latched): the T_lidar_radar radar_bev_node deskews with (the bootstrap's,
        then the running estimate), when it moved by more than 1 cm or 0.05 deg."""
        est, old = self.cal.frontend.estimate, self.published_mount
        if est is None or (old is not None and abs(est[0] - old[0]) < 0.01 and abs(est[1] - old[1]) < 0.01
                           and abs(math.remainder(est[2] - old[2], 2 * math.pi)) < math.radians(0.05)):
            return
        self.published_mount = tuple(est)
        self.pub_mount.publish(transform_message(matrix_from_planar(*est), self.last_stamp, *self._frames(), self.types))

    def publish_time_offset(self) -> None:
        """``~/time_offset`` (latched, s): the radar's time offset the pairs are compensated with."""
        offset = float(self.cal.frontend.time_offset)
        if offset != self.published_offset:
            self.published_offset = offset
            self.pub_offset.publish(self.types.msg("std_msgs/msg/Float64")(data=offset))

    def publish_pair_period(self) -> None:
        """``~/pair_period`` (latched, s; 0: every pair): the pair rate's period now, which the BEV nodes
        draw at, when it changed; the BEV topics are judged stale against it."""
        with self.period_lock:  # the mode judged and published together: the latched value is the last mode's
            with self.lock:
                self.cal.set_pair_mode()
                period = float(self.cal.rate.period)
            if period == self.published_period:
                return
            self.published_period = period
            self.pub_period.publish(self.types.msg("std_msgs/msg/Float64")(data=period))
            for sensor, topic in (("radar_bev", "/radar/bev"), ("lidar_bev", "/lidar/bev")):
                name = self.resolve_topic_name(topic)
                if self.bev_in is not None and name in self.inputs.expected:
                    self.inputs.take(name, max(float(self.params[PERIODS[sensor]]), period))

    def publish_measurement(self, m, summary: dict) -> None:
        std = np.nan_to_num(np.asarray(summary["std"], float), nan=1e3)  # the per-pair spread so far
        one = Calibration(m.x, m.y, m.yaw, np.diag(std ** 2), fixed=self.fixed)
        self.pub_meas.publish(pose_message(one.matrix(), one.covariance6(), m.stamp, self._frames()[0], self.types))

    def publish_debug(self, pair, radar) -> None:
        stamp, (lidar_frame, radar_frame) = pair.stamp, self._frames()
        for key, image in (("radar_bev", pair.radar_bev), ("translated", radar), ("lidar_bev", pair.lidar_bev)):
            if image is not None and self.pub_debug[key].get_subscription_count():
                self.pub_debug[key].publish(image_message(to_uint8(np.clip(image, 0, 1), 1.0), stamp,
                                                          radar_frame if key != "lidar_bev" else lidar_frame, self.types))
        if radar is not None and self.pub_debug["overlay"].get_subscription_count():
            with self.lock:
                est = self.cal.stats.estimate
            if np.all(np.isfinite(est)):
                rgb = overlay_image(pair.lidar_bev, radar, self.grid, est)
                self.pub_debug["overlay"].publish(self.types.Image(
                    header=self.types.header(stamp, lidar_frame), height=rgb.shape[0], width=rgb.shape[1],
                    encoding="rgb8", is_bigendian=0, step=rgb.shape[1] * 3, data=rgb.tobytes()))

    def diagnostics_values(self) -> dict:
        """The running statistics and counters /diagnostics carries (strings by key)."""
        with self.lock:
            values = health.calibration_values(self.cal, self.bev_in and self.bev_in.front, self.decode, self.publication)
        lat = np.array(self.latency) if self.latency else np.zeros(1)
        values.update({**self.reg.counts, "pairs_pending": self.reg.pending, "latency_ms_mean": 1e3 * float(lat.mean()),
                       "latency_ms_max": 1e3 * float(lat.max()), "messages": self.counts["messages"],
                       "inbox": self.front.inbox.qsize(), "inbox_dropped": self.front.dropped,
                       "worker_ready_s": self.reg.warm_s(), **self.inputs.values(),
                       **{f"bad_input {k}": v for k, v in self.bad.snapshot().items()}})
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
            self.inputs.drop(self.resolve_topic_name("/radar/bev_raw"))

    def publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        with self.lock:
            modes, pending = dict(self.cal.modes), self.publication.change_pending
        level, reasons = health.level(values["converged"], self.inputs.stale(), bad_input_warning(self.bad), pending,
                                      health.ego_motion_missing(modes))
        text = "converged" if values["converged"] else f"calibrating ({values['pairs_used']} pairs used)"
        extra = [values["advice"]] if values["advice"] else []
        if self.state_moved:
            extra.append(f"the state file could not be restored and was moved aside to {self.state_moved}")
        status = status_message(f"{NAME}: T_lidar_radar", level, "; ".join([text, *extra, *reasons]), values,
                                self.types, "->".join(self._frames()))
        arr = self.types.msg("diagnostic_msgs/msg/DiagnosticArray")(header=self.types.header(0.0, ""), status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def _save_periodically(self) -> None:
        """The saver thread: the state file every ``node.state_period`` s until :meth:`close`."""
        while not self.stopped.wait(float(self.params["node.state_period"])):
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
                accepted = self.publication.accepted
                result = self.cal.result(with_pairs=False)
                state = {**self.cal.state(), "accepted": accepted.record() if accepted is not None else None}
            try:
                write_state(self.state_path, result, state)
            except OSError as exc:  # e.g. a full disk: the old file stays whole, the estimate stays in memory
                self.bad.report(exc, f"state file {self.state_path}")

    def close(self) -> None:
        """Stop the workers and save the state (called on shutdown)."""
        self.reg.close()  # a pair in flight is given up: the statistics stay as they are
        self.front.close()
        self.stopped.set()
        if self.saver is not None:
            self.saver.join(timeout=30)
        self.save_state()


def main(argv=None) -> int:
    return main_for(CalibrationNode, argv, NAME, free_payloads=True)

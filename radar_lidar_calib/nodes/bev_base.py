"""The part both BEV nodes share: a scan waits (bounded) until trajectory_node's poses cover it,
is deskewed to its own stamp along a B-spline through them, and its BEV goes out as a 32FC1
``sensor_msgs/Image`` (row 0 forward, column 0 left, the sensor at the centre; header.stamp = the
scan's stamp, frame_id = the sensor's frame).

The calibration node's latched ``/radar_lidar_calibration/pair_period`` (s; 0 or never heard: every
scan) is the pair rate (:mod:`..pair_rate`): once it watches, only the scans of the pairs it will
register are decoded and drawn (:meth:`BevNode.wanted`), the rest counted as ``skipped``."""
from __future__ import annotations

from collections import deque
import time

import numpy as np
from rclpy.node import Node

from .common import (BadInput, declare_parameters, latched_qos, publish_node_diagnostics, sensor_qos, steady_timer,
                     trajectory_batch_topic)
from ..bev import BevGrid
from ..datasets.sources import MessageDecoder, msgtype_of
from ..health import Inputs
from ..messages import image_message, message_types, stamp_seconds
from ..trajectory import PoseBuffer, Window

#: s (of data) a scan waits for the trajectory to cover it before it goes out un-deskewed
COVER_TIMEOUT = 1.0
#: s (of wall time) it waits when no newer data comes at all (the end of a replay)
WALL_TIMEOUT = 5.0
#: scans that may wait for the trajectory at once (at least: pairing.queue_size)
PENDING_SCANS = 24
#: depth of the scan subscription's queue
SCAN_DEPTH = 10
#: s of wall time one :meth:`BevNode.flush` may spend drawing scans before it hands the executor back
#: (the rest wait for the next pose batch, scan or timer): a backlog drawn in one callback (the
#: scans that waited for the trajectory's start, 0.5-1 s of work on a loaded machine) kept the
#: executor from taking the clouds that came meanwhile, and past the queue's depth they were lost
FLUSH_BUDGET = 0.1


class BevNode(Node):
    sensor = ""  # radar | lidar
    in_topic = ""
    frame_param = ""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        p = declare_parameters(self)
        self.params = p
        self.types = message_types("rclpy")
        self.grid = BevGrid.from_params(p)
        self.decode = MessageDecoder(p)
        self.bad = BadInput(self.get_logger())
        self.inputs = Inputs()  # what /diagnostics judges stale: the scans, and the poses when deskewing
        self.poses = PoseBuffer()
        # scans waiting for the trajectory: COVER_TIMEOUT s of a 20 Hz LiDAR (a shorter queue dropped
        # clouds whenever the poses came late on a loaded machine, long before they timed out)
        self.pending: deque = deque(maxlen=max(int(p["pairing.queue_size"]), PENDING_SCANS))
        self.deskew = bool(p["deskew.enabled"])
        self.counts = {"received": 0, "poses_received": 0, "published": 0, "deskewed": 0, "not_deskewed": 0,
                       "dropped": 0, "skipped": 0}
        self.pair_period = 0.0  # s: the calibration node's pair rate (0: every scan)
        self.create_subscription(self.types.msg("std_msgs/msg/Float64"), "/radar_lidar_calibration/pair_period",
                                 self.on_pair_period, latched_qos())
        self.pub = self.create_publisher(self.types.Image, f"{self.sensor}/bev", 10)
        self.pub_diag = self.create_publisher(self.types.msg("diagnostic_msgs/msg/DiagnosticArray"), "/diagnostics", 10)
        steady_timer(self, float(p["node.diagnostics_period"]), self.publish_diagnostics)
        # 10 deep: the scans that waited for the trajectory's start go out in one flush, during which
        # 5 (0.5 s of a 10 Hz LiDAR) overflowed on a loaded machine
        in_type = msgtype_of(self.sensor, self.resolve_topic_name(self.in_topic))  # CompressedImage on .../compressed
        self.create_subscription(self.types.msg(in_type), self.in_topic, self.on_scan, sensor_qos(p, SCAN_DEPTH))
        self.inputs.take(self.resolve_topic_name(self.in_topic), float(p[f"{self.sensor}.scan_period"]))
        if self.deskew:
            self.inputs.take(self.resolve_topic_name(trajectory_batch_topic(p)), 0.05)
            self.create_subscription(self.types.msg("nav_msgs/msg/Path"), trajectory_batch_topic(p),
                                     self.on_poses, sensor_qos(p, 100))
            steady_timer(self, 0.5, self.flush)

    # subclasses: the scan's time span and its deskewed BEV
    def span(self, scan) -> tuple[float, float]:
        raise NotImplementedError

    def bev(self, scan, window: Window) -> tuple[np.ndarray, bool]:
        raise NotImplementedError

    def wanted(self, stamp: float) -> bool:
        """Whether the scan stamped ``stamp`` (s) may be in a pair the calibration node registers."""
        return True

    def on_pair_period(self, msg) -> None:
        value = float(msg.data)
        if np.isfinite(value) and value >= 0:
            self.pair_period = value

    def on_scan(self, msg) -> None:
        topic = self.resolve_topic_name(self.in_topic)
        self.counts["received"] += 1
        self.inputs.count(topic)
        if self.pair_period > 0:
            try:
                wanted = self.wanted(stamp_seconds(msg.header.stamp))
            except Exception:  # noqa: BLE001 -- a broken header: decoded, and reported there
                wanted = True
            if not wanted:  # not drawn, never decoded: the calibration node watches
                self.counts["skipped"] += 1
                self.inputs.arrive(topic)
                return
        try:
            scan = self.decode(self.sensor, msg, topic)
        except Exception as exc:  # noqa: BLE001 -- a bad message costs itself, never the node
            self.bad.report(exc, topic)
            return
        self.inputs.arrive(topic)
        if len(self.pending) == self.pending.maxlen:
            self.counts["dropped"] += 1
            self.get_logger().warning(f"{topic}: a scan dropped waiting for the trajectory "
                                      f"({self.counts['dropped']} so far)", throttle_duration_sec=10.0)
        self.pending.append((time.monotonic(), scan, self.span(scan)))  # the span once, not per pose
        self.flush()

    def on_poses(self, msg) -> None:
        topic = self.resolve_topic_name(trajectory_batch_topic(self.params))
        self.counts["poses_received"] += len(msg.poses)
        self.inputs.count(topic)
        try:
            poses = self.decode("path", msg, topic)
        except Exception as exc:  # noqa: BLE001
            self.bad.report(exc, topic)
            return
        self.inputs.arrive(topic)
        for o in poses:
            self.poses.add(o.stamp, o.T_frame_child)
        self.flush()

    def publish_diagnostics(self) -> None:
        publish_node_diagnostics(self, self.pub_diag, {**self.counts, "waiting": len(self.pending),
                                                       "pose_resets": self.poses.resets}, self.bad, self.inputs)

    def flush(self) -> None:
        """Publish the waiting scans the trajectory now covers (or that waited too long), oldest
        first, for at most :data:`FLUSH_BUDGET` s (at least one scan); the rest on the next call."""
        deadline = time.monotonic() + FLUSH_BUDGET
        while self.pending and time.monotonic() <= deadline:
            arrived, scan, (t0, t1) = self.pending[0]
            newest = max(self.poses.newest, self.pending[-1][1].stamp)
            waited = time.monotonic() - arrived  # no newer data at all (the end of a replay) is a timeout too
            if self.deskew and not self.poses.covers(t0, t1) and newest < t1 + COVER_TIMEOUT \
                    and waited < WALL_TIMEOUT:
                return
            self.pending.popleft()
            try:
                window = self.poses.window(t0, t1) if self.deskew else Window(None, "none")
                image, deskewed = self.bev(scan, window)
            except Exception as exc:  # noqa: BLE001 -- one scan that cannot be drawn costs itself, never the node
                self.bad.report(exc, f"{self.in_topic} deskew")
                continue
            self.counts["deskewed" if deskewed else "not_deskewed"] += 1
            if image is not None:
                self.publish_bev(scan, image)

    def publish_bev(self, scan, image) -> None:
        self.pub.publish(image_message(np.asarray(image, np.float32), scan.stamp, str(self.params[self.frame_param]),
                                       self.types))
        self.counts["published"] += 1

"""trajectory_node: ``sensor_msgs/Imu`` (``/imu/data``) + an odometry -> fused odometry at IMU rate
(T_odom_base) through the gtsam fusion of :class:`~..trajectory.TrajectoryEstimator`: every 50 ms
of IMU as one ``nav_msgs/Path`` on ``trajectory/batch``, which the BEV and calibration nodes read,
and, while someone subscribes, one ``nav_msgs/Odometry`` per pose on ``trajectory``.

The odometry is ``odometry.source``'s (:class:`~..lidar_odometry.EgoMotion`): ``/odom``
(``nav_msgs/Odometry``), or the LiDAR's own from ``/lidar/points`` (KISS-ICP), which ``topic``
turns to when no odometry has come within 1 s of the first cloud; the clouds are not subscribed
to once an odometry topic is seen. Without an IMU the odometry's poses go out as they are."""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node

from .common import (BadInput, declare_parameters, main_for, publish_node_diagnostics, sensor_qos, steady_timer,
                     trajectory_batch_topic)
from ..health import Inputs
from ..lidar_odometry import EgoMotion
from ..messages import message_types
from ..odometry import odometry_message, OdometrySample, path_message
from ..trajectory import TrajectoryEstimator, TrajectoryParams
from ..transforms import matrix_from_xyzrpy

#: s of IMU samples published together (one trajectory query each)
BATCH = 0.05
#: s without an IMU sample, in stamps and on the wall clock alike, after which the odometry's own
#: poses are published: a node that fell behind (starved of CPU, stopped for a moment) drains its
#: odometry before its 10 times as many IMU messages, whose stamps then lag the odometry's while
#: they still come in; judged by stamps alone, odometry poses would go out ahead and the IMU's
#: behind them, a trajectory going back and forth that its readers refuse (and where the node was
#: blocked for longer than this, the IMU's poses resume only after the last one published)
IMU_SILENT = 1.0


class TrajectoryNode(Node):
    def __init__(self, **kwargs):
        super().__init__("trajectory_node", **kwargs)
        p = declare_parameters(self)
        self.params = p
        self.types = message_types("rclpy")
        self.estimator = TrajectoryEstimator(matrix_from_xyzrpy(p["imu.mount"]), TrajectoryParams.from_params(p))
        self.bad = BadInput(self.get_logger())
        Odometry, Imu = self.types.msg("nav_msgs/msg/Odometry"), self.types.msg("sensor_msgs/msg/Imu")
        self.pub = self.create_publisher(Odometry, p["node.trajectory_topic"], 100)
        self.pub_batch = self.create_publisher(self.types.msg("nav_msgs/msg/Path"), trajectory_batch_topic(p), 50)
        self.create_subscription(Imu, "/imu/data", self.on_imu, sensor_qos(p, 200))
        self.create_subscription(Odometry, "/odom", self.on_odom, sensor_qos(p, 50))
        self.inputs = Inputs()  # what /diagnostics judges stale (a topic the rig does not have never is)
        self.inputs.take(self.resolve_topic_name("/imu/data"), 0.01)
        self.inputs.take(self.resolve_topic_name("/odom"), 0.1)
        self.started = time.monotonic()
        self.last = -np.inf  # stamp of the last pose published
        self.resets = 0  # the fusion's resets (a bag loop, a clock jump) seen so far
        self.published = 0  # poses
        self.batches = 0
        self.received = {"imu": 0, "odom": 0, "clouds": 0}
        self.frame, self.child = "odom", p["base_frame"]
        from ..datasets.sources import MessageDecoder

        self.decode = MessageDecoder(p)
        self.ego = EgoMotion(p, self.estimator, matrix_from_xyzrpy(p["lidar.mount"]), self.get_logger().info)
        self.last_imu = -np.inf  # stamp of the newest IMU sample
        self.imu_received = -np.inf  # time.monotonic() when it was taken in
        self.clouds = None
        if self.ego.waiting:
            self.clouds = self.create_subscription(self.types.msg("sensor_msgs/msg/PointCloud2"), "/lidar/points",
                                                   self.on_cloud, sensor_qos(p, 5))
            self.inputs.take(self.resolve_topic_name("/lidar/points"), float(p["lidar.scan_period"]))
        self.pub_diag = self.create_publisher(self.types.msg("diagnostic_msgs/msg/DiagnosticArray"), "/diagnostics", 10)
        steady_timer(self, float(p["node.diagnostics_period"]), self.publish_diagnostics)

    def on_odom(self, msg) -> None:
        self.received["odom"] += 1
        self._arrived("/odom")
        try:
            sample = self.decode("odom", msg, self.resolve_topic_name("/odom"))
            self.frame = sample.frame_id or self.frame
            self.publish_odometry(self.ego.odometry(sample))
        except Exception as exc:  # noqa: BLE001 -- a bad message costs itself, never the node
            self.bad.report(exc, self.resolve_topic_name("/odom"))
        if self.clouds is not None and not self.ego.waiting:  # an odometry topic: the clouds are not needed
            self.destroy_subscription(self.clouds)
            self.clouds = None
            self.inputs.drop(self.resolve_topic_name("/lidar/points"))

    def _arrived(self, topic: str) -> None:
        name = self.resolve_topic_name(topic)
        self.inputs.count(name)
        self.inputs.arrive(name)

    def on_cloud(self, msg) -> None:
        topic = self.resolve_topic_name("/lidar/points")
        self.received["clouds"] += 1
        self._arrived("/lidar/points")
        if not self.ego.waiting:
            return
        try:
            scan = self.decode("lidar", msg, topic)
            self.publish_odometry(self.ego.lidar(scan))
        except Exception as exc:  # noqa: BLE001
            self.bad.report(exc, topic)

    def publish_odometry(self, stamps: list[float]) -> None:
        """Without an IMU, the odometry's poses (at ``stamps``) are the trajectory."""
        if not stamps or stamps[-1] - self.last_imu < IMU_SILENT or time.monotonic() - self.imu_received < IMU_SILENT:
            return  # the IMU is not silent: by its stamps, or its messages still come in
        new = [o for o in self.estimator.odom if o.stamp in stamps and o.stamp > self.last]
        if new:
            self.publish_poses(np.array([o.stamp for o in new]), np.array([o.T_frame_child for o in new]))

    def on_imu(self, msg) -> None:
        self.received["imu"] += 1
        self._arrived("/imu/data")
        try:
            sample = self.decode("imu", msg, self.resolve_topic_name("/imu/data"))
            self.estimator.add_imu(sample)
            self.last_imu, self.imu_received = sample.stamp, time.monotonic()
        except Exception as exc:  # noqa: BLE001
            self.bad.report(exc, self.resolve_topic_name("/imu/data"))
            return
        try:
            self.publish_until(sample.stamp)
        except Exception as exc:  # the fusion's trouble costs poses, never the node
            self.bad.report(exc, "fusion")

    def publish_until(self, t: float) -> None:
        """Publish the fused poses at the IMU stamps after the last one published, up to ``t``."""
        if not self.estimator.keys:
            return
        if self.estimator.resets != self.resets or t - self.last > 1.0:  # a bag loop or a long gap: start again at t
            self.resets, self.last = self.estimator.resets, t - 1e-6
        elif t - self.last < BATCH:
            # one fusion query per BATCH s of IMU: the poses go out together; an IMU behind the poses
            # published (the odometry's, while it seemed silent) catches up before anything goes out
            return
        times = self.estimator.imu.times
        times = times[(times > self.last) & (times <= t)]
        if not len(times):
            return
        window = self.estimator.window(float(times[0]) - 0.01, t, margin=0.02)
        if not window.mode.startswith("imu+"):
            return  # not yet covered by odometry and IMU together
        self.publish_poses(times, window.spline.pose(times))

    def publish_poses(self, times: np.ndarray, T: np.ndarray) -> None:
        """Poses T_odom_base (N, 4, 4) at ``times`` (N,) s: one Path, and an Odometry each while subscribed."""
        self.pub_batch.publish(path_message(times, T, self.frame, self.types))
        self.batches += 1
        if self.pub.get_subscription_count():
            for ti, Ti in zip(times, T):
                self.pub.publish(odometry_message(OdometrySample(float(ti), Ti, frame_id=self.frame,
                                                                 child_frame_id=self.child), self.types))
        self.published += len(times)
        self.last = float(times[-1])

    def publish_diagnostics(self) -> None:
        e = self.estimator
        values = {"poses_published": self.published, "batches_published": self.batches, "keys": len(e.keys),
                  "resets": e.resets, "odometry_source": self.ego.source,
                  **{f"received_{k}": v for k, v in self.received.items()},
                  **{f"dropped_{k}": v for k, v in e.dropped.items()}}
        publish_node_diagnostics(self, self.pub_diag, values, self.bad, self.inputs, self.no_ego_motion())

    def no_ego_motion(self) -> str:
        """Why there is no ego-motion at all ('' while there is, or before 2 s have passed to tell):
        no IMU and no odometry source (odometry.source none, or KISS-ICP missing)."""
        if self.ego.source != "none" or self.received["imu"] or time.monotonic() - self.started < 2.0:
            return ""
        return "no ego-motion: no IMU message and no odometry source (odometry.source none): nothing is deskewed"


def main(argv=None) -> int:
    return main_for(TrajectoryNode, argv, "trajectory_node")

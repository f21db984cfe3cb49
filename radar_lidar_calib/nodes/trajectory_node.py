"""trajectory_node: ``sensor_msgs/Imu`` (``/imu/data``) + ``nav_msgs/Odometry`` (``/odom``) ->
fused odometry at IMU rate (``trajectory``, T_odom_base) through the gtsam fusion of
:class:`~..trajectory.TrajectoryEstimator`; the BEV nodes deskew with it."""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from ..messages import message_types
from ..odometry import OdometrySample, odometry_message
from ..transforms import matrix_from_xyzrpy
from ..trajectory import TrajectoryEstimator, TrajectoryParams
from .common import BadInput, declare_parameters, main_for, publish_node_diagnostics, sensor_qos, steady_timer


#: s of IMU samples published together (one trajectory query each)
BATCH = 0.05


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
        self.create_subscription(Imu, "/imu/data", self.on_imu, sensor_qos(p, 200))
        self.create_subscription(Odometry, "/odom", self.on_odom, sensor_qos(p, 50))
        self.last = -np.inf
        self.published = 0
        self.frame, self.child = "odom", p["base_frame"]
        from ..datasets.sources import MessageDecoder

        self.decode = MessageDecoder(p)
        self.pub_diag = self.create_publisher(self.types.msg("diagnostic_msgs/msg/DiagnosticArray"), "/diagnostics", 10)
        steady_timer(self, float(p["node.diagnostics_period"]), self.publish_diagnostics)

    def on_odom(self, msg) -> None:
        try:
            sample = self.decode("odom", msg, self.resolve_topic_name("/odom"))
            self.frame = sample.frame_id or self.frame
            self.estimator.add_odometry(sample)
        except Exception as exc:  # noqa: BLE001 -- a bad message costs itself, never the node
            self.bad.report(exc, self.resolve_topic_name("/odom"))

    def on_imu(self, msg) -> None:
        try:
            sample = self.decode("imu", msg, self.resolve_topic_name("/imu/data"))
            self.estimator.add_imu(sample)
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
        if t < self.last - 1.0 or t - self.last > 1.0:  # a bag loop or a long gap: start again at t
            self.last = t - 1e-6
        elif t - self.last < BATCH:
            return  # one fusion query per BATCH s of IMU: the poses go out together
        times = np.array([e[0] for e in self.estimator.imu], float)
        times = times[(times > self.last) & (times <= t)]
        if not len(times):
            return
        window = self.estimator.window(float(times[0]) - 0.01, t, margin=0.02)
        if window.mode != "imu+odometry":
            return  # not yet covered by odometry and IMU together
        for ti, T in zip(times, window.spline.pose(times)):
            self.pub.publish(odometry_message(OdometrySample(float(ti), T, frame_id=self.frame, child_frame_id=self.child),
                                              self.types))
        self.published += len(times)
        self.last = float(times[-1])


    def publish_diagnostics(self) -> None:
        e = self.estimator
        values = {"poses_published": self.published, "keys": len(e.keys), "resets": e.resets,
                  **{f"dropped_{k}": v for k, v in e.dropped.items()}}
        publish_node_diagnostics(self, self.pub_diag, values, self.bad)


def main(argv=None) -> int:
    return main_for(TrajectoryNode, argv, "trajectory_node")

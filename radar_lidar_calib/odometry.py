"""Odometry samples (``nav_msgs/Odometry``) as numpy: the pose of ``child_frame`` in ``frame``.

``T_frame_child`` (4 x 4, m); ``linear`` m/s and ``angular`` rad/s are the twist in the child
frame, as nav_msgs/Odometry defines it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .messages import MessageTypes, stamp_seconds
from .transforms import matrix_from_quaternion, quaternion


@dataclass
class OdometrySample:
    stamp: float
    T_frame_child: np.ndarray
    linear: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame_id: str = "odom"
    child_frame_id: str = "base_link"


def odometry_message(sample: OdometrySample, types: MessageTypes, pose_var: float = 0.0,
                     twist_var: float = 0.0):
    """A ``nav_msgs/Odometry`` of ``sample``; the variances fill the 6 x 6 covariance diagonals."""
    t = types.msg
    p, q = sample.T_frame_child[:3, 3], quaternion(sample.T_frame_child)
    v3 = lambda v: t("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    pose = t("geometry_msgs/msg/Pose")(
        position=t("geometry_msgs/msg/Point")(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=t("geometry_msgs/msg/Quaternion")(**dict(zip("xyzw", map(float, q)))))
    cov = lambda v: np.diag([v] * 6).ravel().astype(np.float64)  # noqa: E731
    return t("nav_msgs/msg/Odometry")(
        header=types.header(sample.stamp, sample.frame_id), child_frame_id=sample.child_frame_id,
        pose=t("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=cov(pose_var)),
        twist=t("geometry_msgs/msg/TwistWithCovariance")(
            twist=t("geometry_msgs/msg/Twist")(linear=v3(sample.linear), angular=v3(sample.angular)),
            covariance=cov(twist_var)))


def odometry_from_msg(msg) -> OdometrySample:
    """The :class:`OdometrySample` of a ``nav_msgs/Odometry`` (rclpy or rosbags)."""
    pose, tw = msg.pose.pose, msg.twist.twist
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], float)
    p = np.array([pose.position.x, pose.position.y, pose.position.z], float)
    v3 = lambda v: np.array([v.x, v.y, v.z], float)  # noqa: E731
    return OdometrySample(stamp_seconds(msg.header.stamp), matrix_from_quaternion(q, p), v3(tw.linear),
                          v3(tw.angular), msg.header.frame_id, msg.child_frame_id)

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


def path_message(stamps, T_frame_child: np.ndarray, frame_id: str, types: MessageTypes):
    """A ``nav_msgs/Path`` of poses ``T_frame_child`` (N, 4, 4) at ``stamps`` (N,) s: one message for
    a batch of poses (header.stamp = the newest)."""
    t = types.msg
    stamps, T = np.asarray(stamps, float), np.asarray(T_frame_child, float).reshape(-1, 4, 4)
    q, p = quaternion(T), T[:, :3, 3]
    Pose, Point, Quat, PoseStamped = (t("geometry_msgs/msg/Pose"), t("geometry_msgs/msg/Point"),
                                      t("geometry_msgs/msg/Quaternion"), t("geometry_msgs/msg/PoseStamped"))
    poses = [PoseStamped(header=types.header(float(s), frame_id),
                         pose=Pose(position=Point(x=float(pi[0]), y=float(pi[1]), z=float(pi[2])),
                                   orientation=Quat(x=float(qi[0]), y=float(qi[1]), z=float(qi[2]), w=float(qi[3]))))
             for s, pi, qi in zip(stamps, p, q)]
    return t("nav_msgs/msg/Path")(header=types.header(float(stamps[-1]) if len(stamps) else 0.0, frame_id),
                                  poses=poses)


def path_arrays(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (N,) s, positions (N, 3) m and quaternions (N, 4) ``[x, y, z, w]`` of a ``nav_msgs/Path``."""
    stamps = np.array([stamp_seconds(ps.header.stamp) for ps in msg.poses], float)
    p = np.array([(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) for ps in msg.poses], float)
    q = np.array([(o.x, o.y, o.z, o.w) for o in (ps.pose.orientation for ps in msg.poses)], float)
    return stamps, p.reshape(-1, 3), q.reshape(-1, 4)

"""IMU samples (``sensor_msgs/Imu``) as numpy: the IMU frame's angular rate and specific force.

``gyro`` rad/s and ``accel`` m/s^2 (specific force: reads +9.81 on z at rest, REP 145), both in
the IMU frame; ``orientation`` the quaternion ``[x, y, z, w]`` of the IMU in its world frame, or
None when the IMU reports none (``orientation_covariance[0] = -1``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .messages import MessageTypes, stamp_seconds

GRAVITY = 9.80665  # m/s^2


@dataclass
class ImuSample:
    stamp: float
    gyro: np.ndarray
    accel: np.ndarray
    orientation: np.ndarray | None = None
    frame_id: str = "imu"


def _vector3(types: MessageTypes, v):
    return types.msg("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def imu_message(sample: ImuSample, types: MessageTypes, gyro_var: float = 0.0, accel_var: float = 0.0,
                orientation_var: float = 0.0):
    """A ``sensor_msgs/Imu`` of ``sample``; the variances fill the covariance diagonals."""
    q = sample.orientation
    quat = types.msg("geometry_msgs/msg/Quaternion")(
        **dict(zip("xyzw", (0.0, 0.0, 0.0, 1.0) if q is None else map(float, q))))
    diag = lambda v: np.diag([v] * 3).ravel().astype(np.float64)  # noqa: E731
    orient_cov = diag(orientation_var)
    if q is None:
        orient_cov[0] = -1.0
    return types.msg("sensor_msgs/msg/Imu")(
        header=types.header(sample.stamp, sample.frame_id), orientation=quat,
        orientation_covariance=orient_cov, angular_velocity=_vector3(types, sample.gyro),
        angular_velocity_covariance=diag(gyro_var), linear_acceleration=_vector3(types, sample.accel),
        linear_acceleration_covariance=diag(accel_var))


def imu_from_msg(msg) -> ImuSample:
    """The :class:`ImuSample` of a ``sensor_msgs/Imu`` (rclpy or rosbags)."""
    v3 = lambda v: np.array([v.x, v.y, v.z], float)  # noqa: E731
    o = msg.orientation
    has_orientation = float(np.asarray(msg.orientation_covariance)[0]) != -1.0
    return ImuSample(stamp_seconds(msg.header.stamp), v3(msg.angular_velocity), v3(msg.linear_acceleration),
                     np.array([o.x, o.y, o.z, o.w], float) if has_orientation else None, msg.header.frame_id)

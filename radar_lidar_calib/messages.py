"""ROS message edges, duck-typed: rclpy messages and rosbags messages go through the same code.

Decoders only read attributes (``msg.header.stamp.sec``, ``msg.data``...), so they accept
either kind. Builders take a :class:`MessageTypes` that names the classes of one kind;
``message_types("rclpy")`` needs the ROS 2 Python packages, ``message_types("rosbags")`` only
the rosbags typestore (Jazzy definitions).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


def stamp_seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` (or ROS 1 ``time`` with secs/nsecs) as float seconds."""
    sec = getattr(stamp, "sec", None)
    if sec is None:
        sec, nsec = stamp.secs, stamp.nsecs
    else:
        nsec = stamp.nanosec
    return int(sec) + int(nsec) * 1e-9


def ns_seconds(ns: int) -> float:
    """Integer nanoseconds as float seconds, the way :func:`stamp_seconds` reads a message back."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return sec + nsec * 1e-9


def stamp_parts(t: float) -> tuple[int, int]:
    """Float seconds as (sec, nanosec) with 0 <= nanosec < 1e9, rounded to the nearest ns."""
    sec = int(np.floor(t))
    nanosec = int(round((t - sec) * 1e9))  # t - sec is exact: no 1e18-scale rounding
    return (sec + 1, 0) if nanosec >= 1_000_000_000 else (sec, nanosec)


@dataclass(frozen=True)
class MessageTypes:
    """Constructors of one message kind, plus how it wants ``uint8[]`` data."""

    kind: str
    Time: type
    Header: type
    PointField: type
    PointCloud2: type
    Image: type

    def byte_array(self, data: bytes | np.ndarray):
        """``uint8[]`` field value: bytes for rclpy (fast path), a uint8 array for rosbags."""
        if self.kind == "rclpy":
            return bytes(data) if not isinstance(data, bytes) else data
        return np.frombuffer(bytes(data), dtype=np.uint8) if isinstance(data, (bytes, bytearray)) \
            else np.ascontiguousarray(data, dtype=np.uint8).ravel()

    def header(self, stamp: float, frame_id: str):
        sec, nanosec = stamp_parts(stamp)
        return self.Header(stamp=self.Time(sec=sec, nanosec=nanosec), frame_id=frame_id)

    def time_ns(self, ns: int):
        """A ``builtin_interfaces/Time`` of integer nanoseconds, exactly."""
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        return self.Time(sec=sec, nanosec=nanosec)

    def msg(self, name: str) -> type:
        """Any message class by its ROS name, e.g. ``msg('sensor_msgs/msg/Imu')``."""
        return _message_class(self.kind, name)


@lru_cache(maxsize=None)
def _message_class(kind: str, name: str) -> type:
    package, _, cls = name.split("/")
    if kind == "rclpy":
        import importlib

        return getattr(importlib.import_module(f"{package}.msg"), cls)
    return rosbags_typestore().types[name]


@lru_cache(maxsize=None)
def message_types(kind: str = "rclpy") -> MessageTypes:
    """Message classes of ``kind``: ``rclpy`` (ROS 2 Python) or ``rosbags`` (Jazzy typestore)."""
    if kind == "rclpy":
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import Image, PointCloud2, PointField
        from std_msgs.msg import Header

        return MessageTypes("rclpy", Time, Header, PointField, PointCloud2, Image)
    if kind == "rosbags":
        ts = rosbags_typestore()
        t = ts.types
        return MessageTypes("rosbags", t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"],
                            t["sensor_msgs/msg/PointField"], t["sensor_msgs/msg/PointCloud2"],
                            t["sensor_msgs/msg/Image"])
    raise ValueError(f"message kind must be 'rclpy' or 'rosbags', got {kind!r}")


@lru_cache(maxsize=None)
def rosbags_typestore():
    """The rosbags typestore with the ROS 2 Jazzy message definitions."""
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


def image_message(array: np.ndarray, stamp: float, frame_id: str, types: MessageTypes):
    """A ``sensor_msgs/Image`` of a 2D uint8 (mono8), uint16 (mono16) or float32 (32FC1) array."""
    encodings = {np.dtype(np.uint8): "mono8", np.dtype(np.uint16): "mono16",
                 np.dtype(np.float32): "32FC1"}
    array = np.ascontiguousarray(array)
    if array.ndim != 2 or array.dtype.newbyteorder("=") not in encodings:
        raise ValueError(f"image_message needs a 2D uint8/uint16/float32 array, got {array.dtype} {array.shape}")
    big = array.dtype.byteorder == ">"
    return types.Image(header=types.header(stamp, frame_id), height=array.shape[0],
                       width=array.shape[1], encoding=encodings[array.dtype.newbyteorder("=")],
                       is_bigendian=int(big), step=array.shape[1] * array.itemsize,
                       data=types.byte_array(array.tobytes()))


def compressed_image_message(array: np.ndarray, stamp: float, frame_id: str, types: MessageTypes,
                             codec: str = "png"):
    """A ``sensor_msgs/CompressedImage`` of a 2D uint8 or uint16 array, as image_transport's
    ``compressed`` plugin writes it: ``codec`` png (lossless) or jpeg (uint8 only, lossy)."""
    import cv2

    array = np.ascontiguousarray(array)
    if array.ndim != 2 or array.dtype not in (np.uint8, np.uint16) or codec not in ("png", "jpeg") \
            or (codec == "jpeg" and array.dtype != np.uint8):
        raise ValueError(f"compressed_image_message needs a 2D uint8 (png, jpeg) or uint16 (png) array, "
                         f"got {array.dtype} {array.shape} as {codec}")
    ok, data = cv2.imencode(".png" if codec == "png" else ".jpg", array)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {array.shape} {array.dtype} array as {codec}")
    encoding = "mono8" if array.dtype == np.uint8 else "mono16"
    return types.msg("sensor_msgs/msg/CompressedImage")(header=types.header(stamp, frame_id),
                                                        format=f"{encoding}; {codec} compressed ",
                                                        data=types.byte_array(data.tobytes()))


def transform_message(T: np.ndarray, stamp: float, parent: str, child: str, types: MessageTypes):
    """A ``geometry_msgs/TransformStamped`` of T_parent_child (4 x 4)."""
    from .transforms import quaternion

    msg = types.msg("geometry_msgs/msg/TransformStamped")(header=types.header(stamp, parent), child_frame_id=child)
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (float(v) for v in T[:3, 3])
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in quaternion(T))
    return msg


def pose_message(T: np.ndarray, covariance6: np.ndarray, stamp: float, frame: str, types: MessageTypes):
    """A ``geometry_msgs/PoseWithCovarianceStamped`` of the pose T (4 x 4) in ``frame`` with its 6 x 6
    covariance (ROS order x, y, z, roll, pitch, yaw)."""
    from .transforms import quaternion

    msg = types.msg("geometry_msgs/msg/PoseWithCovarianceStamped")(header=types.header(stamp, frame))
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in T[:3, 3])
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion(T))
    msg.pose.covariance = [float(v) for v in np.asarray(covariance6, float).ravel()]
    return msg


def status_message(name: str, level: int, text: str, values: dict, types: MessageTypes, hardware_id: str = ""):
    """A ``diagnostic_msgs/DiagnosticStatus``: ``level`` 0 OK, 1 WARN, 2 ERROR; ``values`` as KeyValues."""
    msg = types.msg
    return msg("diagnostic_msgs/msg/DiagnosticStatus")(
        level=bytes([int(level)]), name=name, message=text, hardware_id=hardware_id,
        values=[msg("diagnostic_msgs/msg/KeyValue")(key=str(k), value=str(v)) for k, v in values.items()])

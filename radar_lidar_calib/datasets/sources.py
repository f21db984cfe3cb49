"""Recordings as one stream of decoded samples in arrival order: ROS 1/2 bags, MulRan folders, simulations.

Each source yields ``(sensor, sample)`` with sensor ``radar`` (RadarScan), ``lidar`` (LidarScan),
``imu`` (ImuSample) or ``odom`` (OdometrySample). The same decoders as the nodes read the
messages; the parameters (``radar.*``, ``lidar.*``) say how.
"""
from __future__ import annotations

import heapq
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import DecodeError
from ..imu import imu_from_msg
from ..lidar import SpinModel, scan_from_pointcloud2
from ..messages import ns_seconds, rosbags_typestore
from ..odometry import OdometrySample, odometry_from_msg
from ..radar import RadarLayout, scan_from_image_msg

#: the nodes' default topics (a contract)
DEFAULT_TOPICS = {"radar": "/radar/polar", "lidar": "/lidar/points", "imu": "/imu/data", "odom": "/odom"}
MSGTYPES = {"radar": "sensor_msgs/msg/Image", "lidar": "sensor_msgs/msg/PointCloud2", "imu": "sensor_msgs/msg/Imu",
            "odom": "nav_msgs/msg/Odometry"}


class MessageDecoder:
    """Decodes a sensor's message (rclpy or rosbags) into its sample, as the parameters say:
    ``radar`` Image -> RadarScan, ``lidar`` PointCloud2 -> LidarScan, ``imu`` -> ImuSample,
    ``odom`` Odometry -> OdometrySample. Raises :class:`~..errors.DecodeError` naming the topic."""

    def __init__(self, params: dict):
        self.layout, self.spin = RadarLayout.from_params(params), SpinModel.from_params(params)

    def __call__(self, sensor: str, msg, topic: str):
        if sensor == "radar":
            return scan_from_image_msg(msg, self.layout, topic)
        if sensor == "lidar":
            return scan_from_pointcloud2(msg, self.spin, topic)
        if sensor == "imu":
            return imu_from_msg(msg)
        return odometry_from_msg(msg)


def is_mulran(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "sensor_data").is_dir()


def recording_samples(path: str | Path, params: dict, topics: dict | None = None) -> Iterator[tuple[str, object]]:
    """The samples of a bag or a MulRan folder at ``path``."""
    path = Path(path)
    if is_mulran(path):
        return mulran_samples(path)
    return bag_samples(path, params, topics)


def bag_samples(path: str | Path, params: dict, topics: dict | None = None) -> Iterator[tuple[str, object]]:
    """Decoded messages of a ROS 1 or ROS 2 bag (rosbags AnyReader), in log-time order.

    ``topics`` maps sensor -> topic (defaults: :data:`DEFAULT_TOPICS`). A missing radar or LiDAR
    topic is an error that lists what the bag has; missing IMU or odometry topics are allowed.
    """
    from rosbags.highlevel import AnyReader

    topics = {**DEFAULT_TOPICS, **(topics or {})}
    decode = MessageDecoder(params)
    path = Path(path)
    try:
        reader = AnyReader([path], default_typestore=rosbags_typestore())
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for unreadable bags
        raise DecodeError(str(path), "bag", type(exc).__name__, f"a readable ROS 1 or ROS 2 bag ({exc})") from exc
    try:
        have = {c.topic: c.msgtype for c in reader.connections}
        for sensor in ("radar", "lidar"):
            if topics[sensor] not in have:
                listing = ", ".join(f"{t} ({m})" for t, m in sorted(have.items())) or "none"
                raise DecodeError(str(path), f"{sensor} topic", topics[sensor], f"one of the bag's topics: {listing}")
        by_topic = {topics[s]: s for s in topics}
        conns = [c for c in reader.connections if c.topic in by_topic]
        for conn, _, raw in reader.messages(connections=conns):
            sensor = by_topic[conn.topic]
            yield sensor, decode(sensor, reader.deserialize(raw, conn.msgtype), conn.topic)
    finally:
        reader.close()


def mulran_samples(folder: str | Path) -> Iterator[tuple[str, object]]:
    """A MulRan folder's radar, LiDAR and IMU, with ``global_pose.csv`` (relative to its first
    pose) as the odometry, merged in time order."""
    from ..transforms import inverse
    from .mulran import read_global_pose, read_mulran

    folder = Path(folder)
    records = ((r.stamp_ns, 0, r.sensor, r.data) for r in read_mulran(folder))
    streams = [records]
    if (folder / "global_pose.csv").is_file():
        stamps, T = read_global_pose(folder)
        rel = inverse(T[0]) @ T
        streams.append((int(s), 1, "odom", OdometrySample(ns_seconds(s), t)) for s, t in zip(stamps, rel))
    for _, _, sensor, data in heapq.merge(*streams, key=lambda e: (e[0], e[1])):
        yield sensor, data


def simulation_samples(sim, pairable_only: float | None = None) -> Iterator[tuple[str, object]]:
    """A :class:`~.simulator.Simulation`'s measurements in arrival order, without writing a file.

    ``pairable_only`` (s): skip (do not even simulate) LiDAR turns stamped farther than this
    from every radar stamp, which no pair can use (a dataset builder's shortcut).
    """
    radar_stamps = np.array([sim.radar_stamp(j) for j in range(sim.radar_count)])
    for _, sensor, k in sim.events():
        if sensor == "lidar" and pairable_only is not None and (
                not len(radar_stamps) or np.abs(radar_stamps - sim.lidar_start(k)).min() > pairable_only + 1e-6):
            continue
        if sensor == "radar":
            yield sensor, sim.radar_scan(k)
        elif sensor == "lidar":
            scan = sim.lidar_scan(k)
            ok = np.isfinite(scan.xyz[:, 0])
            scan.xyz, scan.intensity, scan.times = scan.xyz[ok], scan.intensity[ok], scan.times[ok]
            yield sensor, scan
        elif sensor == "imu":
            yield sensor, sim.imu_sample(k)
        else:
            yield sensor, sim.odometry_sample(k)


def feed(frontend, samples) -> Iterator:
    """Push ``samples`` into a :class:`~..frontend.MotionFrontEnd`; yields its BEV pairs."""
    add = {"radar": frontend.add_radar, "lidar": frontend.add_lidar, "imu": frontend.add_imu,
           "odom": frontend.add_odometry}
    for sensor, sample in samples:
        yield from add[sensor](sample)
    yield from frontend.flush()

"""Recordings as one stream of decoded samples in arrival order: ROS 1/2 bags, MulRan and RADIATE
folders, simulations.

Each source yields ``(sensor, sample)`` with sensor ``radar`` (RadarScan), ``lidar`` (LidarScan),
``imu`` (ImuSample) or ``odom`` (OdometrySample). The same decoders as the nodes read the
messages; the parameters (``radar.*``, ``lidar.*``) say how.
"""
from __future__ import annotations

import heapq
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import BadInput, DecodeError
from ..imu import imu_from_msg
from ..lidar import finite_points, MAX_POINT_TIME_OFFSET, scan_from_pointcloud2, SpinModel
from ..linalg import matmul
from ..messages import ns_seconds, rosbags_typestore
from ..odometry import odometry_from_msg, OdometrySample, path_arrays
from ..radar import RadarLayout, scan_from_image_msg
from ..transforms import matrix_from_quaternion

#: the nodes' default topics (a contract)
DEFAULT_TOPICS = {"radar": "/radar/polar", "lidar": "/lidar/points", "imu": "/imu/data", "odom": "/odom"}
MSGTYPES = {"radar": "sensor_msgs/msg/Image", "lidar": "sensor_msgs/msg/PointCloud2", "imu": "sensor_msgs/msg/Imu",
            "odom": "nav_msgs/msg/Odometry"}
#: the radar's scans through image_transport's ``compressed`` (PNG or JPEG), on ``TOPIC/compressed``
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"


def msgtype_of(sensor: str, topic: str) -> str:
    """The message type a node subscribes for ``sensor`` on ``topic`` (resolved): a radar topic
    ending in ``/compressed`` (image_transport's name) carries CompressedImage."""
    return COMPRESSED_IMAGE if sensor == "radar" and topic.endswith("/compressed") else MSGTYPES[sensor]


#: plausibility limits of the decoded samples (beyond any vehicle IMU's range: a value past
#: them is a unit or driver error, e.g. degrees where radians are meant)
MAX_GYRO = 35.0  # rad/s (2000 deg/s, the largest MEMS gyro range)
MAX_ACCEL = 160.0  # m/s^2 (16 g)
MAX_SPEED = 70.0  # m/s between two odometry poses (250 km/h)


def unit_quaternions(q: np.ndarray) -> np.ndarray:
    """Mask (N,) of the quaternions (N, 4) that are finite and near unit length (0.5 < |q| < 2: a
    driver's rounding passes, a zero or a scaled one does not)."""
    norm = np.linalg.norm(q, axis=1)
    return np.isfinite(norm) & (norm > 0.5) & (norm < 2.0)


class MessageDecoder:
    """Decodes and checks a sensor's message (rclpy or rosbags) into its sample, as the
    parameters say: ``radar`` Image -> RadarScan, ``lidar`` PointCloud2 -> LidarScan, ``imu`` ->
    ImuSample, ``odom`` Odometry -> OdometrySample, ``path`` Path (trajectory_node's batches) -> a
    list of them. Anything unusable raises one
    :class:`~..errors.DecodeError` naming the topic, field and value:

    - clouds without a finite point, or with point times past :data:`~..lidar.MAX_POINT_TIME_OFFSET`
      from the stamp; radar scans that are all zeros, or of another shape than the
      topic's first scan;
    - IMU samples that are not finite or past :data:`MAX_GYRO` / :data:`MAX_ACCEL`;
    - odometry that is not finite, or jumps faster than :data:`MAX_SPEED` from the last pose
      (a stamp going back, e.g. a bag loop, starts the comparison again).

    Clouds keep their finite points (non-dense clouds are normal); ``dropped_points`` counts the
    others by topic.
    """

    def __init__(self, params: dict):
        self.layout, self.spin = RadarLayout.from_params(params), SpinModel.from_params(params)
        self._shape: dict[str, tuple] = {}
        self._last_odom: dict[str, OdometrySample] = {}
        self._odom_back: dict[str, int] = {}
        self.dropped_points: dict[str, int] = {}

    def __call__(self, sensor: str, msg, topic: str):
        if sensor == "radar":
            return self._radar(scan_from_image_msg(msg, self.layout, topic), topic)
        if sensor == "lidar":
            return self._lidar(msg, topic)
        if sensor == "imu":
            return self._imu(imu_from_msg(msg), topic)
        if sensor == "path":
            return self._path(msg, topic)
        o = msg.pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w], float)
        if not unit_quaternions(q[None])[0]:
            raise DecodeError(topic, "pose.orientation", np.round(q, 4).tolist(), "a unit quaternion")
        return self._odometry(odometry_from_msg(msg), topic)

    def _path(self, msg, topic) -> list[OdometrySample]:
        """A ``nav_msgs/Path`` batch of poses, each checked as an odometry pose; one bad pose drops the
        message."""
        stamps, p, q = path_arrays(msg)
        if not len(stamps):
            raise DecodeError(topic, "poses", "0 poses", "at least one pose")
        unit = unit_quaternions(q)
        bad = np.nonzero(~unit | ~np.isfinite(p).all(axis=1))[0]
        if len(bad):
            i = int(bad[0])
            field = "orientation" if not unit[i] else "position"
            value = (q if field == "orientation" else p)[i]
            raise DecodeError(topic, f"poses[{i}].pose.{field}", np.round(value, 4).tolist(),
                              "a unit quaternion" if field == "orientation" else "finite numbers")
        frame, samples = str(msg.header.frame_id), []
        for i, (t, T) in enumerate(zip(stamps, matrix_from_quaternion(q, p))):
            try:
                samples.append(self._odometry(OdometrySample(float(t), T, frame_id=frame), topic))
            except DecodeError as exc:
                raise DecodeError(topic, f"poses[{i}].{exc.field}", exc.value, exc.expected) from None
        return samples

    def _radar(self, scan, topic):
        shape = scan.intensity.shape
        first = self._shape.setdefault(topic, shape)
        if shape != first:
            raise DecodeError(topic, "azimuths x bins", f"{shape[0]} x {shape[1]}",
                              f"{first[0]} x {first[1]} like the topic's first scan")
        if not np.any(scan.intensity):
            raise DecodeError(topic, "data", "all zeros", "a scan with returns")
        return scan

    def _lidar(self, msg, topic):
        scan = scan_from_pointcloud2(msg, self.spin, topic, keep_invalid=True)
        ok = finite_points(scan.xyz)
        if not ok.any():
            what = "0 points" if not len(ok) else f"{len(ok)} points, none finite"
            raise DecodeError(topic, "points", what, "a cloud with finite x, y, z")
        if not ok.all():
            self.dropped_points[topic] = self.dropped_points.get(topic, 0) + int((~ok).sum())
            scan = scan.select(ok)
        t = scan.times
        if not np.all(np.isfinite(t)):
            raise DecodeError(topic, "point times", "not finite", "finite per-point times")
        far = float(np.abs(t - scan.stamp).max())
        if far > MAX_POINT_TIME_OFFSET:
            raise DecodeError(topic, "point times", f"up to {far:.3g} s from header.stamp",
                              f"within {MAX_POINT_TIME_OFFSET:g} s of it (a time field on another clock?)")
        return scan

    def _imu(self, sample, topic):
        if sample.orientation is not None and not np.all(np.isfinite(sample.orientation)):
            raise DecodeError(topic, "orientation", np.round(sample.orientation, 4).tolist(),
                              "finite numbers (or orientation_covariance[0] = -1: none)")
        for field, v, limit, unit in (("angular_velocity", sample.gyro, MAX_GYRO, "rad/s"),
                                      ("linear_acceleration", sample.accel, MAX_ACCEL, "m/s^2")):
            v = np.asarray(v, float)
            if not np.all(np.isfinite(v)):
                raise DecodeError(topic, field, np.round(v, 4).tolist(), "finite numbers")
            if np.abs(v).max() > limit:
                hint = " (degrees where radians are meant?)" if field == "angular_velocity" else ""
                raise DecodeError(topic, field, f"{np.round(v, 3).tolist()} {unit}",
                                  f"|components| <= {limit:g} {unit}{hint}")
        return sample

    def _odometry(self, sample, topic):
        T = sample.T_frame_child
        if not np.all(np.isfinite(T)):
            raise DecodeError(topic, "pose", "not finite", "a finite pose")
        last = self._last_odom.get(topic)
        twist = np.concatenate([np.asarray(sample.linear, float), np.asarray(sample.angular, float)])
        if not np.all(np.isfinite(twist)):
            raise DecodeError(topic, "twist", np.round(twist, 4).tolist(), "finite numbers")
        if last is not None and sample.stamp < last.stamp - 1.0:
            # a loop or a restart only after three such stamps in a row: one wild message cannot lock out the rest
            self._odom_back[topic] = self._odom_back.get(topic, 0) + 1
            if self._odom_back[topic] < 3:
                raise DecodeError(topic, "header.stamp", f"{sample.stamp:.3f}",
                                  f"not far before the last pose's {last.stamp:.3f} (a straggler)")
            self._odom_back[topic] = 0
            self._last_odom[topic] = sample
            return sample
        self._odom_back[topic] = 0
        if last is not None and sample.stamp > last.stamp:
            jump = float(np.sqrt(np.sum((T[:3, 3] - last.T_frame_child[:3, 3]) ** 2)))
            dt = sample.stamp - last.stamp
            if jump > MAX_SPEED * dt + 0.5:
                raise DecodeError(topic, "pose.position", f"a jump of {jump:.2f} m in {dt:.3f} s",
                                  f"at most {MAX_SPEED:g} m/s from the last pose")
        if last is None or sample.stamp > last.stamp:
            self._last_odom[topic] = sample
        return sample


def is_mulran(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "sensor_data").is_dir()


def recording_samples(path: str | Path, params: dict, topics: dict | None = None) -> Iterator[tuple[str, object]]:
    """The samples of a bag, a MulRan folder or a RADIATE folder at ``path``."""
    from .radiate import is_radiate, radiate_samples

    path = Path(path)
    if is_mulran(path):
        return mulran_samples(path)
    if is_radiate(path):
        return radiate_samples(path)
    return bag_samples(path, params, topics)


def bag_samples(path: str | Path, params: dict, topics: dict | None = None,
                bad: BadInput | None = None) -> Iterator[tuple[str, object]]:
    """Decoded messages of a ROS 1 or ROS 2 bag (rosbags AnyReader), in log-time order.

    ``topics`` maps sensor -> topic (defaults: :data:`DEFAULT_TOPICS`). A missing radar or LiDAR
    topic is an error that lists what the bag has; missing IMU or odometry topics are allowed.
    A message that does not decode is skipped and reported to ``bad`` (default: a line on stderr
    per kind); a bag that breaks off (truncated, corrupt) ends with a DecodeError naming it.
    """
    from rosbags.highlevel import AnyReader

    bad = bad or BadInput()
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
        for sensor, topic in topics.items():
            accepted = (MSGTYPES[sensor], COMPRESSED_IMAGE) if sensor == "radar" else (MSGTYPES[sensor],)
            if topic in have and have[topic] not in accepted:
                listing = ", ".join(f"{t} ({m})" for t, m in sorted(have.items()))
                raise DecodeError(str(path), f"{sensor} topic {topic} type", have[topic],
                                  f"{' or '.join(accepted)} (the bag has: {listing})")
        by_topic = {topics[s]: s for s in topics}
        conns = [c for c in reader.connections if c.topic in by_topic]
        messages = reader.messages(connections=conns)
        while True:
            try:
                conn, _, raw = next(messages)
            except StopIteration:
                break
            except Exception as exc:  # rosbags' own errors for a truncated or corrupt bag
                raise DecodeError(str(path), "bag", type(exc).__name__,
                                  f"a complete bag ({exc}); the messages before it were read") from exc
            sensor = by_topic[conn.topic]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # garbled bytes: rosbags raises struct / index errors
                bad.report(DecodeError(conn.topic, "serialized message", f"{len(raw)} bytes ({type(exc).__name__})",
                                       f"a valid {conn.msgtype}"), conn.topic)
                continue
            try:
                sample = decode(sensor, msg, conn.topic)
            except Exception as exc:  # noqa: BLE001 -- one bad message must not end the reading
                bad.report(exc, conn.topic)
                continue
            yield sensor, sample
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
        rel = matmul(inverse(T[0]), T)
        streams.append((int(s), 1, "odom", OdometrySample(ns_seconds(s), t)) for s, t in zip(stamps, rel))
    for _, _, sensor, data in heapq.merge(*streams, key=lambda e: (e[0], e[1])):
        yield sensor, data


def simulation_samples(sim, pairable_only: float | None = None) -> Iterator[tuple[str, object]]:
    """A :class:`~.simulator.Simulation`'s measurements in arrival order, without writing a file.

    ``pairable_only`` (s): skip (do not even simulate) LiDAR turns stamped farther than this
    from every radar stamp, which no pair can use (a dataset builder's shortcut).
    """
    radar_stamps = np.array([sim.radar_stamp_ns(j) for j in range(sim.radar_count)], np.int64)
    for _, sensor, k in sim.events():
        if sensor == "lidar" and pairable_only is not None and (
                not len(radar_stamps) or 1e-9 * np.abs(radar_stamps - sim.lidar_stamp_ns(k)).min() > pairable_only + 1e-6):
            continue
        if sensor == "radar":
            yield sensor, sim.radar_scan(k)
        elif sensor == "lidar":
            scan = sim.lidar_scan(k)
            ok = np.isfinite(scan.xyz[:, 0])
            scan = scan.select(ok)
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

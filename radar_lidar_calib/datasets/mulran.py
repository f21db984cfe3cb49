"""MulRan sequence folders: the file formats, a reader that walks a sequence in time order, and a
converter to a ROS 2 bag.

A sequence folder holds (all stamps ns)::

    sensor_data/radar/polar/<ns>.png   8-bit, 3360 range rows x 400 azimuths, stamp = last azimuth
    sensor_data/Ouster/<ns>.bin        float32 x, y, z, intensity; 64 x 1024 points stored column by
                                       column (``ouster/`` is read too), no return = all zeros
    sensor_data/xsens_imu.csv          stamp, qx, qy, qz, qw, euler x y z (rad), gyro x y z (rad/s),
                                       acc x y z (m/s^2), mag x y z; no header
    sensor_data/data_stamp.csv         <ns>,<imu|gps|ouster|radar> in time order
    global_pose.csv                    stamp, then the 3 x 4 row-major pose of the base (UTM)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..errors import DecodeError
from ..imu import ImuSample
from ..lidar import LidarScan, SpinModel
from ..linalg import matmul
from ..messages import ns_seconds
from ..radar import polar_image, PRESETS, RadarScan, read_radar_png
from ..transforms import inverse, matrix

OUSTER_BEAMS, OUSTER_COLUMNS, OUSTER_PERIOD = 64, 1024, 0.1
IMU_COLUMNS = 17
#: MulRan's base-to-Ouster mounting [x, y, z, roll, pitch, yaw] (m, rad): the LiDAR faces backwards.
MULRAN_LIDAR_MOUNT = [1.7042, -0.021, 1.8047, 0.0, 0.0, float(np.radians(179.6654))]


@dataclass
class MulranRecord:
    """One measurement of a sequence: ``sensor`` is radar | lidar | imu, ``data`` its scan or sample."""

    stamp_ns: int
    sensor: str
    data: object
    path: Path | None = None


# --------------------------------------------------------------------------- writing


def ouster_array(scan: LidarScan, beams: int = OUSTER_BEAMS, columns: int = OUSTER_COLUMNS) -> np.ndarray:
    """(columns * beams, 4) float32 x, y, z, intensity of an organised beams x columns (row-major)
    scan, stored column by column as MulRan does, no return as zeros."""
    xyz = scan.xyz.reshape(beams, columns, 3)
    pts = np.concatenate([xyz, scan.intensity.reshape(beams, columns, 1)], axis=2).astype("<f4")
    pts[~np.isfinite(xyz).all(axis=2)] = 0
    return np.ascontiguousarray(pts.transpose(1, 0, 2)).reshape(-1, 4)


def write_radar_png(path: Path, scan: RadarScan) -> None:
    if not cv2.imwrite(str(path), polar_image(scan, PRESETS["mulran"])):
        raise OSError(f"cannot write {path}")


def imu_row(stamp_ns: int, sample: ImuSample, mag: np.ndarray) -> str:
    """One ``xsens_imu.csv`` line."""
    from scipy.spatial.transform import Rotation

    q = sample.orientation if sample.orientation is not None else np.array([0, 0, 0, 1.0])
    euler = Rotation.from_quat(q).as_euler("xyz")
    vals = [*q, *euler, *sample.gyro, *sample.accel, *mag]
    return f"{stamp_ns}," + ",".join(f"{v:.9g}" for v in vals)


def pose_row(stamp_ns: int, T: np.ndarray) -> str:
    """One ``global_pose.csv`` line: the stamp and the 3 x 4 row-major pose."""
    return f"{stamp_ns}," + ",".join(f"{v:.6f}" if i % 4 == 3 else f"{v:.9f}" for i, v in enumerate(T[:3, :4].ravel()))


# --------------------------------------------------------------------------- reading


def _sensor_dir(folder: Path, *names: str) -> Path | None:
    for name in names:
        p = folder / "sensor_data" / name
        if p.is_dir():
            return p
    return None


def read_ouster_bin(path: Path, stamp: float | None = None) -> LidarScan:
    """A MulRan Ouster ``.bin``: point times from the column (index // 64) of a full 64 x 1024 scan,
    from azimuth (an Ouster's: clockwise from the back) for scans with another count; zeros dropped."""
    from ..radar import stamp_from_filename

    stamp = stamp_from_filename(path) if stamp is None else stamp
    if stamp is None:
        raise DecodeError(str(path), "file name", Path(path).name, "<ns>.bin")
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise DecodeError(str(path), "size", f"{raw.size * 4} bytes", "a multiple of 16 (float32 x, y, z, i)")
    pts = raw.reshape(-1, 4)
    xyz = pts[:, :3].astype(np.float64)
    if len(pts) == OUSTER_BEAMS * OUSTER_COLUMNS:
        times = stamp + OUSTER_PERIOD * (np.arange(len(pts)) // OUSTER_BEAMS) / OUSTER_COLUMNS
    else:
        times = SpinModel(OUSTER_PERIOD).times(xyz, stamp)
    ok = np.isfinite(xyz).all(axis=1) & (np.abs(xyz).sum(axis=1) > 0)
    return LidarScan(xyz[ok], pts[ok, 3].astype(np.float32), times[ok], stamp, "ouster")


def read_imu_csv(path: Path) -> list[tuple[int, ImuSample]]:
    """``xsens_imu.csv`` as (stamp ns, sample) (17 columns; 8-column files carry no rates and are refused)."""
    rows = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
    stamps = np.loadtxt(path, delimiter=",", usecols=0, dtype=np.int64, ndmin=1)
    if rows.shape[1] != IMU_COLUMNS:
        raise DecodeError(str(path), "columns", rows.shape[1],
                          f"{IMU_COLUMNS} (stamp, quaternion, euler, gyro, acc, mag); the 8-column "
                          "release has no angular rates or accelerations")
    return [(int(s), ImuSample(ns_seconds(s), r[8:11].copy(), r[11:14].copy(), r[1:5].copy(), "imu"))
            for s, r in zip(stamps, rows)]


def read_global_pose(folder: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``global_pose.csv``: stamps (N,) int ns and T_utm_base (N, 4, 4)."""
    path = Path(folder) / "global_pose.csv"
    rows = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
    if rows.shape[1] != 13:
        raise DecodeError(str(path), "columns", rows.shape[1], "13 (stamp, then a 3 x 4 row-major pose)")
    stamps = np.loadtxt(path, delimiter=",", usecols=0, dtype=np.int64, ndmin=1)
    m = rows[:, 1:].reshape(-1, 3, 4)
    return stamps, matrix(m[:, :, :3], m[:, :, 3])


def _stamp_list(folder: Path) -> list[tuple[int, str]]:
    """(ns, sensor) of the sequence in time order: data_stamp.csv, else the file names."""
    path = folder / "sensor_data" / "data_stamp.csv"
    if path.is_file():
        out = []
        for line in path.read_text().splitlines():
            if line.strip():
                stamp, sensor = line.split(",")[:2]
                out.append((int(stamp), sensor.strip()))
        return sorted(out, key=lambda e: e[0])
    out = []
    for sensor, sub, suffix in (("radar", "radar/polar", ".png"), ("ouster", None, ".bin")):
        d = _sensor_dir(folder, sub) if sub else _sensor_dir(folder, "Ouster", "ouster")
        if d is not None:
            out += [(int(p.stem), sensor) for p in d.glob(f"*{suffix}") if p.stem.isdigit()]
    imu = folder / "sensor_data" / "xsens_imu.csv"
    if imu.is_file():
        out += [(int(s), "imu") for s in np.loadtxt(imu, delimiter=",", usecols=0, dtype=np.int64, ndmin=1)]
    return sorted(out, key=lambda e: e[0])


def read_mulran(folder: str | Path, sensors=("radar", "lidar", "imu")) -> Iterator[MulranRecord]:
    """Every radar scan, LiDAR scan and IMU sample of a MulRan sequence folder, in time order."""
    folder = Path(folder)
    if not (folder / "sensor_data").is_dir():
        raise DecodeError(str(folder), "sensor_data", "missing", "a MulRan sequence folder (sensor_data/ inside)")
    radar_dir = _sensor_dir(folder, "radar/polar")
    ouster_dir = _sensor_dir(folder, "Ouster", "ouster")
    imu_path = folder / "sensor_data" / "xsens_imu.csv"
    imu = {}
    if "imu" in sensors and imu_path.is_file():
        imu = dict(read_imu_csv(imu_path))
    for stamp_ns, sensor in _stamp_list(folder):
        if sensor == "radar" and "radar" in sensors and radar_dir is not None:
            path = radar_dir / f"{stamp_ns}.png"
            if path.is_file():
                yield MulranRecord(stamp_ns, "radar", read_radar_png(path, "mulran"), path)
        elif sensor == "ouster" and "lidar" in sensors and ouster_dir is not None:
            path = ouster_dir / f"{stamp_ns}.bin"
            if path.is_file():
                yield MulranRecord(stamp_ns, "lidar", read_ouster_bin(path, ns_seconds(stamp_ns)), path)
        elif sensor == "imu" and stamp_ns in imu:
            yield MulranRecord(stamp_ns, "imu", imu[stamp_ns])


def mulran_to_bag(folder: str | Path, out: str | Path, storage: str = "mcap", progress: bool = True) -> Path:
    """Convert a MulRan sequence folder into a ROS 2 bag at ``out/bag`` with ``out/params.yaml``.

    Topics (the nodes' defaults): ``/radar/polar`` (sensor_msgs/Image, mono8, the PNG as it is),
    ``/lidar/points`` (PointCloud2, organised 64 x 1024 with the Ouster ``t`` field when the scan
    is whole), ``/imu/data`` (Imu) and ``/odom`` (nav_msgs/Odometry: global_pose.csv relative to
    its first pose, frame ``odom``, child ``base_link``, twist by central differences). Header
    stamps are the files' nanoseconds exactly. A failed conversion leaves no bag behind.
    """
    from ..config import write_param_file
    from ..messages import message_types

    folder, out = Path(folder), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    types = message_types("rosbags")
    records = list(_stamp_list(folder))
    poses = read_global_pose(folder) if (folder / "global_pose.csv").is_file() else None
    bag_path = out / "bag"
    try:
        _convert(folder, bag_path, storage, records, poses, types, progress)
    except BaseException:
        import shutil

        shutil.rmtree(bag_path, ignore_errors=True)  # no half-written bag to trip the next run
        raise
    params = dict(PRESETS["mulran"].to_params())
    params.update({"lidar.scan_period": OUSTER_PERIOD, "lidar.stamp": "start", "lidar.rotation": "cw",
                   "lidar.start_azimuth": float(np.pi), "lidar.mount": MULRAN_LIDAR_MOUNT,
                   "lidar_frame": "ouster", "radar_frame": "radar"})
    write_param_file(out / "params.yaml", params,
                     f"parameters for the bag converted from {folder} (MulRan layout and LiDAR mounting; "
                     "imu.mount is not known from the folder: set it)")
    return bag_path


def _convert(folder: Path, bag_path: Path, storage: str, records, poses, types, progress: bool) -> None:
    from tqdm import tqdm

    from ..imu import imu_message
    from ..lidar import pointcloud2_message
    from ..messages import image_message
    from ..odometry import odometry_message, OdometrySample
    from .bag import BagWriter

    with BagWriter(bag_path, storage) as bag, tqdm(total=len(records) + (len(poses[0]) if poses else 0),
                                                   desc="mulran -> bag", disable=not progress, unit="msg") as bar:
        for rec in read_mulran(folder):
            if rec.sensor == "radar":
                img = cv2.imread(str(rec.path), cv2.IMREAD_GRAYSCALE)
                topic, msgtype = "/radar/polar", "sensor_msgs/msg/Image"
                msg = image_message(img, ns_seconds(rec.stamp_ns), "radar", types)
            elif rec.sensor == "lidar":
                topic, msgtype = "/lidar/points", "sensor_msgs/msg/PointCloud2"
                msg = pointcloud2_message(_organised(rec.path, rec.stamp_ns), types, "t",
                                          organised=(OUSTER_BEAMS, OUSTER_COLUMNS) if _full(rec.path) else None)
            else:
                topic, msgtype = "/imu/data", "sensor_msgs/msg/Imu"
                msg = imu_message(rec.data, types)
            msg.header.stamp = types.time_ns(rec.stamp_ns)
            bag.write(topic, msgtype, rec.stamp_ns, msg)
            bar.update()
        if poses is not None:
            stamps, T = poses
            rel = matmul(inverse(T[0]), T)
            linear, angular = _body_twist(stamps * 1e-9, rel)
            for s, t, v, w in zip(stamps, rel, linear, angular):
                msg = odometry_message(OdometrySample(ns_seconds(s), t, v, w), types, 1e-4, 1e-2)
                msg.header.stamp = types.time_ns(int(s))
                bag.write("/odom", "nav_msgs/msg/Odometry", int(s), msg)
                bar.update()


def _body_twist(times: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame linear (m/s) and angular (rad/s) velocity by central differences of poses."""
    from ..transforms import se3_log

    if len(times) < 2:
        return np.zeros((len(times), 3)), np.zeros((len(times), 3))
    lo = np.r_[0, np.arange(len(times) - 2), len(times) - 2]
    hi = np.r_[1, np.arange(2, len(times)), len(times) - 1]
    xi = se3_log(matmul(inverse(T[lo]), T[hi])) / np.maximum(times[hi] - times[lo], 1e-9)[:, None]
    return xi[:, :3], xi[:, 3:]


def _full(path: Path) -> bool:
    return path.stat().st_size == OUSTER_BEAMS * OUSTER_COLUMNS * 16


def _organised(path: Path, stamp_ns: int) -> LidarScan:
    """The .bin as a LidarScan for a message: whole scans organised beams x columns with NaN for
    no return, others as they are."""
    raw = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    if not _full(path):
        return read_ouster_bin(path, ns_seconds(stamp_ns))
    stamp = ns_seconds(stamp_ns)
    grid = raw.reshape(OUSTER_COLUMNS, OUSTER_BEAMS, 4).transpose(1, 0, 2).reshape(-1, 4)
    xyz = grid[:, :3].astype(np.float64)
    xyz[np.abs(xyz).sum(axis=1) == 0] = np.nan
    times = stamp + OUSTER_PERIOD * np.tile(np.arange(OUSTER_COLUMNS), OUSTER_BEAMS) / OUSTER_COLUMNS
    return LidarScan(xyz, grid[:, 3].astype(np.float32), times, stamp, "ouster")

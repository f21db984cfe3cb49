"""RADIATE sequence folders (Sheeny et al., ICRA 2021): Navtech CTS350-X radar and Velodyne HDL-32E.

A sequence folder holds ``Navtech_Polar/NNNNNN.png`` (8-bit, 576 range-bin rows of 0.173611 m x
400 azimuth columns, no metadata), ``velo_lidar/NNNNNN.csv`` (one point a line: x, y, z,
intensity, ring, in firing order, no time), and ``Navtech_Polar.txt`` / ``velo_lidar.txt``
(``Frame: N Time: T``, UNIX s). The dataset stamps each sensor's data at its arrival, so:

- a radar stamp marks the sweep's end plus a latency that jitters (+-12 ms on the shared sample):
  the Navtech turns at a constant rate, so the reader stamps sweep ``k`` on the least-squares
  line through the arrival times (:func:`regular_stamps`), and the calibration's time offset
  takes the mean latency;
- a LiDAR stamp marks the end of its turn; each point's time comes from how far the head had
  turned when it fired (the file is in firing order, clockwise: :func:`read_velodyne_csv`).

No IMU or odometry is in the folders: the ego-motion comes from the LiDAR (``odometry.source``
``lidar``, or ``topic``'s fallback). The LiDAR frame has x to the right and y forward, so
T_lidar_radar's yaw is about +90 deg for a forward-facing radar.
"""
from __future__ import annotations

from pathlib import Path
import re
from typing import Iterator

import cv2
import numpy as np

from ..errors import DecodeError
from ..lidar import LidarScan
from ..radar import PRESETS, RadarScan, scan_from_array

RADAR_DIR, LIDAR_DIR = "Navtech_Polar", "velo_lidar"
LIDAR_PERIOD = 0.1  # s, HDL-32E at 10 Hz
#: the parameters that read a RADIATE folder (radiate-to-bag writes them as params.yaml)
PARAMETERS = {**PRESETS["radiate"].to_params(), "odometry.source": "lidar", "lidar.scan_period": LIDAR_PERIOD,
              "lidar.stamp": "end", "lidar.rotation": "cw", "lidar.min_range": 2.5, "lidar.z_min": -1.5,
              "lidar.z_max": 3.0, "bev.size": 300, "bev.resolution": 0.5,
              # arrival stamps: the two sensors' latencies differ by an unknown amount, which can be
              # far more than a synchronised recording's
              "calibration.time_offset_window": 0.3}
_LINE = re.compile(r"Frame:\s*(\d+)\s+Time:\s*([0-9.eE+-]+)")


def is_radiate(path: str | Path) -> bool:
    path = Path(path)
    return path.is_dir() and (path / RADAR_DIR).is_dir() and (path / f"{RADAR_DIR}.txt").is_file()


def read_frame_times(path: str | Path) -> dict[int, float]:
    """{frame number: time (s)} of a ``Frame: N Time: T`` file."""
    out = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        m = _LINE.search(line)
        if m is None:
            raise DecodeError(f"{path}:{n}", "line", line.strip()[:60], "'Frame: N Time: T'")
        out[int(m.group(1))] = float(m.group(2))
    return out


def regular_stamps(frames: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The least-squares line through ``times`` (s) against ``frames`` (a sensor spinning at a
    constant rate, stamped at arrival with jitter); ``times`` as they are for fewer than 3."""
    frames, times = np.asarray(frames, float), np.asarray(times, float)
    if len(times) < 3:
        return times.copy()
    slope, intercept = np.polyfit(frames - frames[0], times - times[0], 1)
    return times[0] + intercept + slope * (frames - frames[0])


def read_velodyne_csv(path: str | Path, stamp: float, scan_period: float = LIDAR_PERIOD) -> LidarScan:
    """A RADIATE LiDAR file (x, y, z, intensity, ring per line, in firing order) stamped at the
    end of its turn; each point's time from the head's turn up to it (unwrapped azimuth, clockwise)."""
    path = Path(path)
    try:
        pts = np.loadtxt(path, delimiter=",", ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise DecodeError(str(path), "rows", str(exc)[:80], "x, y, z, intensity, ring per line") from exc
    if pts.shape[1] < 4 or not len(pts):
        raise DecodeError(str(path), "columns", pts.shape[1] if pts.size else 0, "x, y, z, intensity[, ring]")
    xyz = pts[:, :3]
    ok = np.isfinite(xyz).all(axis=1)
    xyz, intensity = xyz[ok], pts[ok, 3].astype(np.float32)
    turned = -np.unwrap(np.arctan2(xyz[:, 1], xyz[:, 0]))  # clockwise: the azimuth falls
    frac = np.clip((turned - turned[0]) / (2 * np.pi), 0.0, 1.0) if len(turned) else turned
    return LidarScan(xyz, intensity, stamp - scan_period + frac * scan_period, stamp, "lidar")


def read_radiate_radar(path: str | Path, stamp: float) -> RadarScan:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DecodeError(str(path), "file", "unreadable", "a PNG image")
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return scan_from_array(image, PRESETS["radiate"], stamp, str(path))


def _stream(folder: Path, sensor: str, regular: bool):
    sub, ext = (RADAR_DIR, ".png") if sensor == "radar" else (LIDAR_DIR, ".csv")
    listing = folder / f"{sub}.txt"
    if not listing.is_file():
        return []
    times = read_frame_times(listing)
    frames = np.array(sorted(f for f in times if (folder / sub / f"{f:06d}{ext}").is_file()), int)
    arrival = np.array([times[f] for f in frames], float)
    stamps = regular_stamps(frames, arrival) if regular else arrival
    return [(float(s), float(a), sensor, folder / sub / f"{f:06d}{ext}") for f, s, a in zip(frames, stamps, arrival)]


def radiate_records(folder: str | Path, regular_radar_stamps: bool = True):
    """(stamp s, arrival s, sensor, file) of every radar and LiDAR scan, in arrival order."""
    folder = Path(folder)
    if not is_radiate(folder):
        raise DecodeError(str(folder), "folder", "no Navtech_Polar/ and Navtech_Polar.txt", "a RADIATE sequence")
    records = _stream(folder, "radar", regular_radar_stamps) + _stream(folder, "lidar", False)
    return sorted(records, key=lambda r: (r[1], r[2]))


def radiate_samples(folder: str | Path, regular_radar_stamps: bool = True,
                    sensors=("radar", "lidar")) -> Iterator[tuple[str, object]]:
    """The folder's scans of ``sensors`` as (sensor, RadarScan | LidarScan), in arrival order."""
    for stamp, _, sensor, path in radiate_records(folder, regular_radar_stamps):
        if sensor in sensors:
            yield sensor, read_radiate_radar(path, stamp) if sensor == "radar" else read_velodyne_csv(path, stamp)


def with_own_parameters(params: dict, path) -> dict:
    """``params`` with a RADIATE folder's own :data:`PARAMETERS` on top (as they are for anything else)."""
    return {**params, **PARAMETERS} if is_radiate(path) else params


def radiate_to_bag(folder: str | Path, out: str | Path, storage: str = "mcap", progress: bool = True) -> Path:
    """``out/bag`` with ``/radar/polar`` (mono8, the polar PNG as it is) and ``/lidar/points``
    (x, y, z, intensity float32 and ``time`` float32 s after the stamp, negative: the stamp is the
    turn's end), each message logged at its arrival, and ``out/params.yaml`` that reads it."""
    from tqdm import tqdm

    from ..config import write_param_file
    from ..lidar import pointcloud2_message
    from ..messages import image_message, message_types
    from .bag import BagWriter

    folder, out = Path(folder), Path(out)
    records = radiate_records(folder)
    types = message_types("rosbags")
    with BagWriter(out / "bag", storage) as bag:
        for stamp, arrival, sensor, path in tqdm(records, desc=f"radiate-to-bag {folder.name}", unit="msg",
                                                 disable=not progress):
            if sensor == "radar":
                image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
                msg, topic, msgtype = image_message(image, stamp, "radar", types), "/radar/polar", "sensor_msgs/msg/Image"
            else:
                msg = pointcloud2_message(read_velodyne_csv(path, stamp), types, "time")
                topic, msgtype = "/lidar/points", "sensor_msgs/msg/PointCloud2"
            bag.write(topic, msgtype, int(round(arrival * 1e9)), msg)
    write_param_file(out / "params.yaml", PARAMETERS, f"parameters for the RADIATE sequence {folder.name} as a bag")
    return out / "bag"

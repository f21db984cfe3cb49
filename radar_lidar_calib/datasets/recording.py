"""Writing a :class:`~.simulator.Simulation` as users' recordings: a ROS 2 bag or a MulRan folder,
each with the parameter file that reads it and the ground truth beside it.

``out/`` gets ``bag/`` (rosbag2, mcap or sqlite3) or ``sensor_data/`` + ``global_pose.csv``
(MulRan), plus ``params.yaml`` (the ``radar.*``, ``lidar.*``, mounts and frames to read it with)
and ``ground_truth.yaml`` (T_lidar_radar, every mounting, the base trajectory at 100 Hz).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .simulator import FRAMES, Simulation, TOPICS
from ..config import write_param_file, write_text_atomic
from ..transforms import matrix

FORMATS = ("mcap", "sqlite3", "mulran")
#: where the MulRan folder's world frame sits in UTM (KAIST campus, zone 52N), m
UTM_ORIGIN = (353_000.0, 4_026_000.0, 0.0)
#: the earth's magnetic field in the world frame (ENU, gauss) for the MulRan magnetometer columns
MAGNETIC_FIELD = np.array([0.0, 0.3, -0.4])


def write_recording(sim: Simulation, out: str | Path, fmt: str = "mcap", progress: bool = True) -> Path:
    """Write ``sim`` into the folder ``out`` as ``fmt`` (mcap | sqlite3 | mulran); returns the recording path."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not one of {FORMATS}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "mulran":
        if sim.layout.layout != "range_rows" or sim.config.radar_preset != "mulran":
            raise ValueError("a MulRan folder needs the mulran radar preset")
        target = _write_mulran(sim, out, progress)
    else:
        target = _write_bag(sim, out / "bag", fmt, progress)
    write_param_file(out / "params.yaml", sim.parameters(),
                     f"parameters for the simulated {sim.config.scene} recording (seed {sim.config.seed}, "
                     f"rig {sim.config.rig}) in this folder")
    write_ground_truth(out / "ground_truth.yaml", sim.ground_truth(),
                       {"T_utm_world": matrix(np.eye(3), UTM_ORIGIN).tolist()} if fmt == "mulran" else {})
    return target


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="msg", disable=not enabled, smoothing=0.05)


def _write_bag(sim: Simulation, path: Path, storage: str, progress: bool) -> Path:
    from ..imu import imu_message
    from ..lidar import pointcloud2_message
    from ..messages import image_message, message_types
    from ..odometry import odometry_message
    from ..radar import polar_image
    from .bag import BagWriter

    types = message_types("rosbags")
    cfg = sim.config
    organised = (cfg.lidar.beams, cfg.lidar.columns)
    imu_var = (cfg.imu.gyro_noise ** 2, cfg.imu.accel_noise ** 2, cfg.imu.orientation_noise ** 2)
    events = sim.events()
    time_unit = 1e-9 if cfg.radar_preset == "mulran_oxford_form" else 1e-6  # MulRan's metadata is in ns
    with BagWriter(path, storage) as bag, _progress(len(events), f"simulate {cfg.scene} -> {storage}", progress) as bar:
        for log_ns, sensor, k in events:
            if sensor == "lidar":
                msg = pointcloud2_message(sim.lidar_scan(k), types, "t", point_step=24, organised=organised)
                topic, msgtype, stamp_ns = TOPICS["lidar"], "sensor_msgs/msg/PointCloud2", sim.lidar_stamp_ns(k)
            elif sensor == "radar":
                scan = sim.radar_scan(k)
                msg = image_message(polar_image(scan, sim.layout, time_unit=time_unit), scan.stamp, FRAMES["radar"], types)
                topic, msgtype, stamp_ns = TOPICS["radar"], "sensor_msgs/msg/Image", sim.radar_stamp_ns(k)
            elif sensor == "imu":
                msg = imu_message(sim.imu_sample(k), types, *imu_var)
                topic, msgtype, stamp_ns = TOPICS["imu"], "sensor_msgs/msg/Imu", sim.stamp_ns(sim.imu().times[k])
            else:
                msg = odometry_message(sim.odometry_sample(k), types, 1e-4, 1e-3)
                topic, msgtype, stamp_ns = TOPICS["odom"], "nav_msgs/msg/Odometry", sim.stamp_ns(sim.odometry().times[k])
            msg.header.stamp = types.time_ns(stamp_ns)  # exact: float seconds would be off by ~0.1 us
            bag.write(topic, msgtype, log_ns, msg)
            bar.update()
    return path


def _write_mulran(sim: Simulation, out: Path, progress: bool) -> Path:
    from .mulran import imu_row, ouster_array, pose_row, write_radar_png

    radar_dir = out / "sensor_data" / "radar" / "polar"
    ouster_dir = out / "sensor_data" / "ouster"
    radar_dir.mkdir(parents=True, exist_ok=True)
    ouster_dir.mkdir(parents=True, exist_ok=True)
    stamps, imu_lines = [], []
    rng = np.random.default_rng([sim.config.seed, 9])
    events = sim.events()
    imu = sim.imu()
    with _progress(len(events), f"simulate {sim.config.scene} -> mulran", progress) as bar:
        for _, sensor, k in events:
            if sensor == "lidar":
                scan = sim.lidar_scan(k)
                ns = sim.lidar_stamp_ns(k)
                ouster_array(scan, sim.config.lidar.beams, sim.config.lidar.columns).tofile(ouster_dir / f"{ns}.bin")
                stamps.append((ns, "ouster"))
            elif sensor == "radar":
                scan = sim.radar_scan(k)
                ns = sim.radar_stamp_ns(k)
                write_radar_png(radar_dir / f"{ns}.png", scan)
                stamps.append((ns, "radar"))
            elif sensor == "imu":
                sample = sim.imu_sample(k)
                ns = sim.stamp_ns(imu.times[k])
                R = _rotation(sample.orientation)
                mag = np.einsum("ji,j->i", R, MAGNETIC_FIELD) + rng.normal(0, 0.002, 3)
                imu_lines.append(imu_row(ns, sample, mag))
                stamps.append((ns, "imu"))
            bar.update()
    stamps.sort()
    write_text_atomic(out / "sensor_data" / "xsens_imu.csv", "\n".join(imu_lines) + "\n")
    write_text_atomic(out / "sensor_data" / "data_stamp.csv", "".join(f"{ns},{s}\n" for ns, s in stamps))
    times = np.arange(0, int(np.floor(sim.config.duration * 100)) + 1) / 100.0
    T = sim.drive.pose(times)
    T[:, :3, 3] += UTM_ORIGIN
    write_text_atomic(out / "global_pose.csv", "".join(pose_row(sim.stamp_ns(t), p) + "\n" for t, p in zip(times, T)))
    return out


def _rotation(q):
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


# --------------------------------------------------------------------------- ground truth


def write_ground_truth(path: str | Path, truth: dict, extra: dict | None = None) -> Path:
    """The ground-truth dict as YAML (rows of the trajectory in flow style), written atomically."""
    truth = {**truth, **(extra or {})}
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    write_text_atomic(path, yaml.dump(truth, Dumper=dumper, sort_keys=False, default_flow_style=None, width=200))
    return Path(path)


@dataclass
class GroundTruth:
    """A ground-truth file read back: T_lidar_radar (4 x 4), mounts, and the base trajectory."""

    T_lidar_radar: np.ndarray
    mounts: dict
    times: np.ndarray
    T_world_base: np.ndarray
    doc: dict

    @property
    def planar(self) -> tuple[float, float, float]:
        """(x, y, yaw) of T_lidar_radar, as the calibration result reports it."""
        d = self.doc["T_lidar_radar"]
        return d["x"], d["y"], d["yaw"]

    def planar_at(self, stamp: float | None) -> tuple[float, float, float]:
        """(x, y, yaw) of T_lidar_radar at ``stamp`` (absolute s), after the mounting changes the
        simulator listed (``changes``) up to then; None: at the start."""
        out = self.planar
        for change in self.doc.get("changes") or []:
            if stamp is not None and change["stamp"] <= stamp:
                d = change["T_lidar_radar"]
                out = (d["x"], d["y"], d["yaw"])
        return out

    def pose(self, t) -> np.ndarray:
        """T_world_base (N, 4, 4) at absolute times ``t`` (s): linear in position, slerp in rotation."""
        from scipy.spatial.transform import Rotation, Slerp

        t = np.atleast_1d(np.asarray(t, float))
        rot = Slerp(self.times, Rotation.from_matrix(self.T_world_base[:, :3, :3]))(t).as_matrix()
        pos = np.column_stack([np.interp(t, self.times, self.T_world_base[:, i, 3]) for i in range(3)])
        return matrix(rot, pos)


def read_ground_truth(path: str | Path) -> GroundTruth:
    from ..transforms import matrix_from_quaternion

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    doc = yaml.load(Path(path).read_text(), Loader=loader)
    traj = np.asarray(doc["trajectory"], float)
    return GroundTruth(np.asarray(doc["T_lidar_radar"]["matrix"], float), doc["mounts"], traj[:, 0],
                       matrix_from_quaternion(traj[:, 4:8], traj[:, 1:4]), doc)

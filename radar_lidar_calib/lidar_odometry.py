"""Ego-motion from the LiDAR alone: KISS-ICP (PRBonn, ``pip install kiss-icp``) odometry as body poses,
and :class:`EgoMotion`, which chooses the odometry that feeds the trajectory fusion.

For recordings without an odometry topic (``odometry.source: lidar``, or ``topic`` that stayed
silent for a second of LiDAR scans): each :class:`~.lidar.LidarScan` goes to KISS-ICP with its
per-point times (KISS-ICP deskews it with its own constant-velocity model and registers it to its
local map), and the pose it returns -- the LiDAR at the scan's last point, in the frame of its
first scan -- becomes an :class:`~.odometry.OdometrySample` of the body:
``T_odom_body = T_body_lidar T_lidar0_lidar T_lidar_body``, so the odometry frame is the body at
the first scan (level when the vehicle started level, as the IMU fusion's gravity assumes). The
trajectory fusion takes these samples as it takes an odometry topic's.
"""
from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .lidar import LidarScan
from .linalg import matmul
from .odometry import OdometrySample
from .transforms import inverse, se3_log

SOURCES = ("topic", "lidar", "none")


def kiss_icp_available() -> bool:
    try:
        import kiss_icp.kiss_icp  # noqa: F401
    except ImportError:
        return False
    return True


class LidarOdometry:
    """KISS-ICP over a stream of scans (feed them in time order with :meth:`add`).

    KISS-ICP predicts each scan from the last motion, which at the start is none: a vehicle
    already moving at 10 m/s costs its first scans decimetres. So the first ``warmup`` scans are
    registered twice, the second time from the motion the first pass ended with, and only the
    second pass is handed out. Clouds of more than ``max_points`` points are thinned evenly (a
    64 x 1024 cloud to every third or fourth point) before KISS-ICP's own voxel filter.
    """

    def __init__(self, T_body_lidar: np.ndarray = np.eye(4), max_range: float = 100.0, min_range: float = 2.0,
                 voxel_size: float = 0.0, threads: int = 1, warmup: int = 5, max_points: int = 20_000):
        try:
            from kiss_icp.config import KISSConfig
        except ImportError as exc:
            raise ConfigError("odometry.source lidar: KISS-ICP is not installed (pip install kiss-icp)") from exc
        config = KISSConfig()
        config.data.max_range, config.data.min_range, config.data.deskew = float(max_range), float(min_range), True
        # KISS-ICP's defaults but a coarser map (1.25 m voxels of 8 points, not 1 m of 20) and a
        # looser convergence: 3 x faster on 2 cores, as accurate (bench/bench_odometry.py)
        config.mapping.voxel_size = float(voxel_size) if voxel_size > 0 else float(max_range) / 80.0
        config.mapping.max_points_per_voxel = 8
        config.registration.convergence_criterion = 1e-3
        config.registration.max_num_threads = int(threads)
        self.config = config
        self._icp = self._new()
        self.T_body_lidar = np.asarray(T_body_lidar, float)
        self._T_lidar_body = inverse(self.T_body_lidar)
        self._last: OdometrySample | None = None
        self.warmup, self.max_points = int(warmup), int(max_points)
        self._first: list = []  # the warm-up's scans (points, normalised times, end time)
        self.scans = 0

    def _new(self):
        from kiss_icp.kiss_icp import KissICP

        return KissICP(self.config)

    def add(self, scan: LidarScan) -> list[OdometrySample]:
        """The body's poses that became known with ``scan``: none during the warm-up (and for a scan
        without enough finite points), then all of the warm-up's at once, then one per scan, each
        at its scan's last point time."""
        ok = np.isfinite(scan.xyz).all(axis=1) & np.isfinite(scan.times)
        if ok.sum() < 100:
            return []
        step = int(np.ceil(ok.sum() / self.max_points))
        xyz = np.ascontiguousarray(scan.xyz[ok][::step], np.float64)
        times = scan.times[ok][::step]
        t0, t1 = float(times.min()), float(times.max())
        normalised = (times - t0) / (t1 - t0) if t1 > t0 else np.ones(len(times))
        self._icp.register_frame(xyz, normalised)
        self.scans += 1
        if self.scans < self.warmup:
            self._first.append((xyz, normalised, t1))
            return []
        if self.scans == self.warmup and self.warmup > 1:  # again, from the motion the first pass found
            delta, self._icp = self._icp.last_delta, self._new()
            self._icp.last_delta = delta
            out = []
            for points, norm, end in self._first + [(xyz, normalised, t1)]:
                self._icp.register_frame(points, norm)
                out.append(self._sample(end))
            self._first = []
            return out
        return [self._sample(t1)]

    def _sample(self, t1: float) -> OdometrySample:
        T = matmul(matmul(self.T_body_lidar, self._icp.last_pose), self._T_lidar_body)
        linear = angular = np.zeros(3)
        if self._last is not None and t1 > self._last.stamp:
            xi = se3_log(matmul(inverse(self._last.T_frame_child), T)) / (t1 - self._last.stamp)  # body twist (v, w)
            linear, angular = xi[:3], xi[3:]
        self._last = OdometrySample(t1, T, linear, angular, "odom", "base_link")
        return self._last


#: s of LiDAR scans without an odometry message after which ``odometry.source: topic`` turns to ``lidar``
ODOMETRY_WAIT = 1.0


class EgoMotion:
    """The odometry that feeds a :class:`~.trajectory.TrajectoryEstimator` (``odometry.source``):
    ``topic`` (odometry messages; if none has come within :data:`ODOMETRY_WAIT` s of the first
    LiDAR scan, the LiDAR's own, from the scans of that first second on), ``lidar`` (KISS-ICP on
    every scan) or ``none``. One odometry only: once the LiDAR's is chosen, odometry messages
    are ignored. KISS-ICP missing is said once (``say``) and means ``none``. :meth:`odometry` and
    :meth:`lidar` return the stamps of the poses they gave the trajectory."""

    def __init__(self, params: dict, trajectory, T_body_lidar: np.ndarray, say=print):
        self.params, self.trajectory, self.T_body_lidar, self.say = params, trajectory, T_body_lidar, say
        self.source = str(params.get("odometry.source", "topic"))
        self.odometry_seen = False
        self._first_lidar = None
        self._recent: list = []  # scans of the first ODOMETRY_WAIT s, for a late turn to the LiDAR's odometry
        self.lidar_odometry: LidarOdometry | None = None
        if self.source not in SOURCES:
            raise ConfigError(f"odometry.source: {self.source!r} is not one of {SOURCES}")
        if self.source == "lidar":
            self._start("odometry.source lidar")

    @property
    def waiting(self) -> bool:
        """Whether LiDAR scans are of use here and a trajectory may still come from them (the LiDAR's
        odometry runs, or the topic is awaited); a node can stop decoding scans when not."""
        return self.source == "lidar" or (self.source == "topic" and not self.odometry_seen)

    def _start(self, why: str) -> bool:
        try:
            self.lidar_odometry = LidarOdometry(self.T_body_lidar,
                                                max_range=float(self.params.get("odometry.lidar_max_range", 100.0)),
                                                voxel_size=float(self.params.get("odometry.lidar_voxel_size", 0.0)))
        except ConfigError as exc:
            self.say(f"{exc}; no odometry: the scans are deskewed by the IMU alone, if there is one")
            self.source = "none"
            return False
        self.source = "lidar"
        self.trajectory.odometry_name = "lidar-odometry"
        self.say(f"{why}: ego-motion from the LiDAR scans (KISS-ICP)")
        return True

    def odometry(self, sample: OdometrySample) -> list[float]:
        if self.source != "topic":
            return []
        self.odometry_seen = True
        self._recent = []
        self.trajectory.add_odometry(sample)
        return [sample.stamp]

    def lidar(self, scan: LidarScan) -> list[float]:
        if self.source == "topic" and not self.odometry_seen:
            self._first_lidar = scan.stamp if self._first_lidar is None else self._first_lidar
            self._recent.append(scan)
            if scan.stamp - self._first_lidar <= ODOMETRY_WAIT:
                return []
            recent, self._recent = self._recent, []
            if not self._start(f"no odometry within {ODOMETRY_WAIT:g} s of the first LiDAR scan"):
                return []
            return [t for old in recent for t in self.lidar(old)]
        if self.source != "lidar":
            return []
        stamps = []
        for sample in self.lidar_odometry.add(scan):
            self.trajectory.add_odometry(sample)
            stamps.append(sample.stamp)
        return stamps

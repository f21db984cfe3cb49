"""The motion front end: decoded scans, IMU and odometry in; deskewed, time-matched BEV pairs out.

It composes the trajectory (gtsam fusion), the pairing under ``t_max`` and the deskewing of both
scans of a pair to one common time, the radar data's true time ``stamp - time_offset`` (the
radar's stamps are ``time_offset`` s late: once it is estimated, the pair is compensated for it),
then draws both BEVs: the radar's in the radar frame (forward propagation of the deskewed
samples), the LiDAR's in the LiDAR frame. Each pair carries the LiDAR's planar twist there,
which the statistics need to tell the time offset from the translation. The calibration
pipeline, the GAN's dataset builder and the nodes all use it. A pair is drawn once the trajectory
covers it (IMU or odometry newer than its scans), or at once when the recording has neither (then
nothing is deskewed, and the pair says ``none``).

The odometry (``odometry.source``): ``topic`` (the recording's, falling back to ``lidar`` when
none has come within 1 s of the first LiDAR scan), ``lidar`` (KISS-ICP on the LiDAR scans,
:mod:`.lidar_odometry`) or ``none``; the IMU is fused with it wherever there is one.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import sys

import numpy as np

from .bev import BevGrid
from .deskew import deskew_radar_bev, deskewed_lidar_bev, radar_mount
from .imu import ImuSample
from .lidar import LidarBevStyle, LidarScan, scan_bev
from .lidar_odometry import EgoMotion
from .odometry import OdometrySample
from .pairing import ApproximateTimePairer, Pair
from .radar import polar_to_bev, RadarScan
from .trajectory import TrajectoryEstimator, TrajectoryParams, Window
from .transforms import matrix_from_xyzrpy

#: s: how long a pair waits for the trajectory to cover it before it is drawn with what there is
COVER_TIMEOUT = 1.0


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


@dataclass
class BevPair:
    """One time-matched pair: BEVs (H, W) float32 in [0, 1], both at the common time ``stamp`` (s)."""

    stamp: float
    radar_bev: np.ndarray
    lidar_bev: np.ndarray
    radar_stamp: float
    lidar_stamp: float
    mode: str
    radar_scan: RadarScan | None = None
    lidar_scan: LidarScan | None = None
    radar_deskewed: bool = False  # False with a trajectory means: drawn before the radar's mounting was known
    lidar_twist: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # vx, vy m/s, wz rad/s (LiDAR frame)
    time_offset: float = 0.0  # s: the radar's lateness this pair was compensated for
    source: Pair | None = None  # the scans it was drawn from (kept while they may be drawn again)
    radar_lag: float = 0.0  # s: a radar BEV drawn as it is shows the radar this long before the pair's time


class MotionFrontEnd:
    """Feed it with :meth:`add_imu`, :meth:`add_odometry`, :meth:`add_radar`, :meth:`add_lidar`
    (each returns the pairs that became ready) and :meth:`flush` at the end."""

    def __init__(self, params: dict, estimate: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
                 keep_scans: bool = False, say=_stderr):
        self.params = params
        self.grid = BevGrid.from_params(params)
        self.style = LidarBevStyle.from_params(params)
        self.T_body_lidar = matrix_from_xyzrpy(params.get("lidar.mount", [0.0] * 6))
        self.trajectory = TrajectoryEstimator(matrix_from_xyzrpy(params.get("imu.mount", [0.0] * 6)),
                                              TrajectoryParams.from_params(params))
        self.ego = EgoMotion(params, self.trajectory, self.T_body_lidar, say)  # which odometry
        self.time_offset = float(params.get("calibration.time_offset", 0.0))  # s, compensated in each pair
        self.keep_sources = False  # keep each pair's scans on it (to draw it again)
        self.pairer = ApproximateTimePairer.from_params(params)
        self.deskew = bool(params.get("deskew.enabled", True))
        self.resolution = float(params.get("deskew.time_resolution", 1e-4))
        # T_lidar_radar for the radar's mounting; None: unknown, so the radar is not deskewed (a
        # wrong yaw would turn the correction the wrong way: worse than none)
        self.estimate = None if estimate is None else tuple(float(v) for v in estimate)
        self.keep_scans = keep_scans
        self.select = None  # pair -> whether it is drawn (the nodes' pair rate, :mod:`.pair_rate`); None: every one
        self._waiting: list[Pair] = []
        self._newest_motion = -np.inf
        self._newest_scan = -np.inf
        self.has_motion = False

    # ------------------------------------------------------------------ input

    def add_imu(self, sample: ImuSample) -> list[BevPair]:
        self.trajectory.add_imu(sample)
        return self._motion(sample.stamp)

    def add_odometry(self, sample: OdometrySample) -> list[BevPair]:
        return [p for t in self.ego.odometry(sample) for p in self._motion(t)]

    def _motion(self, stamp: float) -> list[BevPair]:
        self.has_motion = True
        if stamp < self._newest_motion - 1.0:  # a bag loop: the estimator has reset itself
            self._waiting.clear()
        self._newest_motion = stamp
        return self._ready()

    def add_radar(self, scan: RadarScan) -> list[BevPair]:
        return self._scan("radar", scan, scan.stamp, float(scan.times.max()))

    def add_lidar(self, scan: LidarScan) -> list[BevPair]:
        times = scan.times[np.isfinite(scan.times)]
        motion = [p for t in self.ego.lidar(scan) for p in self._motion(t)]
        return motion + self._scan("lidar", scan, scan.stamp, float(times.max()) if len(times) else scan.stamp)

    def _scan(self, sensor: str, scan, stamp: float, end: float) -> list[BevPair]:
        self._newest_scan = max(self._newest_scan, end) if end >= self._newest_scan - 1.0 else end
        self._waiting += self.pairer.add(sensor, stamp, scan)
        return self._ready()

    def flush(self) -> list[BevPair]:
        self._waiting += self.pairer.flush()
        return self._ready(final=True)

    # ------------------------------------------------------------------ pairs

    @property
    def _motion_expected(self) -> bool:
        """Whether a trajectory may still come to cover waiting pairs (IMU or odometry seen, the LiDAR
        odometry running, or the odometry topic still awaited)."""
        return self.has_motion or self.ego.waiting

    def _end(self, pair: Pair) -> float:
        r, lid = pair.radar, pair.lidar
        lt = lid.times[np.isfinite(lid.times)]
        return max(float(r.times.max()), float(lt.max()) if len(lt) else lid.stamp)

    def _ready(self, final: bool = False) -> list[BevPair]:
        out, keep = [], []
        for pair in self._waiting:
            end = self._end(pair)
            covered = self._newest_motion >= end + 0.02
            if final or not self._motion_expected or covered or self._newest_scan > end + COVER_TIMEOUT:
                if self.select is None or self.select(pair):
                    out.append(self.draw(pair))
            else:
                keep.append(pair)
        self._waiting = keep
        return out

    def draw(self, pair: Pair) -> BevPair:
        """Deskew both scans of ``pair`` to the radar data's true time (its stamp minus
        :attr:`time_offset`: the radar's azimuth times are moved onto the trajectory's clock by it),
        and draw their BEVs."""
        lidar = pair.lidar
        t_c = pair.radar_stamp
        t_true = t_c - self.time_offset
        radar = dataclasses.replace(pair.radar, times=pair.radar.times - self.time_offset) if self.time_offset \
            else pair.radar
        lt = lidar.times[np.isfinite(lidar.times)]
        t0 = min(float(radar.times.min()), float(lt.min()) if len(lt) else lidar.stamp, t_true)
        t1 = max(self._end(pair), t_c)
        window = self.trajectory.window(t0, t1) if self.deskew else Window(None, "none")
        radar_deskewed = window.spline is not None and self.estimate is not None
        lag = 0.0
        if not radar_deskewed:
            radar_bev = polar_to_bev(radar, self.grid, "forward")
            lag = t_true - float(radar.times.mean())  # a raw sweep sits about where the radar was at its mean time
        else:
            T_body_radar = radar_mount(self.T_body_lidar, *self.estimate)
            radar_bev = deskew_radar_bev(radar, window, T_body_radar, self.grid, t_ref=t_true)
        if window.spline is None:
            lidar_bev = scan_bev(lidar, self.grid, self.style)
        else:
            lidar_bev = deskewed_lidar_bev(lidar, window, self.T_body_lidar, self.grid, self.style, t_true,
                                           self.resolution)
        return BevPair(t_c, radar_bev, lidar_bev, pair.radar_stamp, pair.lidar_stamp, window.mode,
                       pair.radar if self.keep_scans else None, lidar if self.keep_scans else None, radar_deskewed,
                       window.twist(self.T_body_lidar, t_true), self.time_offset,
                       pair if self.keep_sources else None, lag)


class BevFrontEnd:
    """The front end for BEVs drawn elsewhere (radar_bev_node and lidar_bev_node, each deskewed
    to its own stamp along trajectory_node's poses): pairs them under ``t_max`` and moves the
    LiDAR BEV to the radar's stamp by the LiDAR's rigid motion between the two stamps (a planar
    warp of the image, from the same poses). Feed :meth:`add_pose`, :meth:`add_radar_bev`
    (``deskewed``: drawn with the radar's mounting) and :meth:`add_lidar_bev`; each returns the
    pairs that became ready (the poses cover both stamps, or they waited ``COVER_TIMEOUT`` s of
    data: then mode ``none``)."""

    def __init__(self, params: dict):
        from .trajectory import PoseBuffer

        self.grid = BevGrid.from_params(params)
        self.T_body_lidar = matrix_from_xyzrpy(params.get("lidar.mount", [0.0] * 6))
        self.pairer = ApproximateTimePairer.from_params(params)
        self.poses = PoseBuffer()
        self.estimate = None  # unused here: the radar's mounting lives in radar_bev_node
        self.time_offset = float(params.get("calibration.time_offset", 0.0))  # s, compensated in each pair
        self.keep_sources = False  # keep each pair's BEVs on it (to draw it again)
        period = float(params.get("radar.scan_period", 0.25))
        # a raw sweep's mean time before its stamp (radar_bev_node's raw BEVs are not deskewed)
        self.raw_lag = {"start": -0.5, "middle": 0.0, "end": 0.5}[str(params.get("radar.stamp", "end"))] * period
        self.select = None  # pair -> whether it is drawn (the nodes' pair rate, :mod:`.pair_rate`); None: every one
        self._waiting: list[Pair] = []
        self._newest = -np.inf

    def add_pose(self, stamp: float, T_odom_body: np.ndarray) -> list[BevPair]:
        return self.add_poses([(stamp, T_odom_body)])

    def add_poses(self, poses) -> list[BevPair]:
        """A batch of ``(stamp, T_odom_body)``, then the pairs it made ready."""
        for stamp, T_odom_body in poses:
            self.poses.add(stamp, T_odom_body)
            self._newest = max(self._newest, stamp) if stamp > self._newest - 1.0 else stamp
        return self._ready()

    def add_radar_bev(self, stamp: float, image: np.ndarray, deskewed: bool) -> list[BevPair]:
        return self._scan("radar", stamp, (np.asarray(image, np.float32), bool(deskewed)))

    def add_lidar_bev(self, stamp: float, image: np.ndarray) -> list[BevPair]:
        return self._scan("lidar", stamp, np.asarray(image, np.float32))

    def _scan(self, sensor, stamp, item) -> list[BevPair]:
        self._newest = max(self._newest, stamp) if stamp > self._newest - 1.0 else stamp
        self._waiting += self.pairer.add(sensor, stamp, item)
        return self._ready()

    def flush(self) -> list[BevPair]:
        self._waiting += self.pairer.flush()
        return self._ready(final=True)

    def _ready(self, final: bool = False) -> list[BevPair]:
        out, keep = [], []
        for pair in self._waiting:
            stamps = (pair.radar_stamp, pair.radar_stamp - self.time_offset, pair.lidar_stamp)
            lo, hi = min(stamps), max(stamps)
            covered = self.poses.covers(lo - 0.01, hi + 0.01)
            if final or covered or self._newest > hi + COVER_TIMEOUT:
                if self.select is None or self.select(pair):
                    out.append(self.draw(pair, covered))
            else:
                keep.append(pair)
        self._waiting = keep
        return out

    def draw(self, pair: Pair, covered: bool) -> BevPair:
        from .register import warp
        from .transforms import planar

        (radar_bev, deskewed), lidar_bev = pair.radar, pair.lidar
        t_r, t_l = pair.radar_stamp, pair.lidar_stamp
        t_true = t_r - self.time_offset  # the radar data's true time
        mode, twist = "none", np.full(3, np.nan)
        if covered:
            window = self.poses.window(min(t_true, t_l) - 0.01, max(t_true, t_l) + 0.01)
            if window.spline is not None:
                # T_lidar(t_true)_lidar(t_l): the LiDAR image redrawn where the LiDAR was at the radar data's time
                x, y, yaw = planar(window.motion(self.T_body_lidar, t_true, np.array([t_l]))[0])
                lidar_bev = warp(lidar_bev, self.grid, x, y, yaw)
                mode, twist = window.mode, window.twist(self.T_body_lidar, t_true)
        return BevPair(t_r, radar_bev, lidar_bev, t_r, t_l, mode, None, None, deskewed, twist, self.time_offset,
                       pair if self.keep_sources else None, 0.0 if deskewed else self.raw_lag)

    def redraw(self, source: Pair, radar_bev: np.ndarray) -> BevPair:
        """A pair drawn before the radar's mounting was known (``source``, kept on it), again with
        its radar BEV as radar_bev_node deskewed it since."""
        return self.draw(Pair((np.asarray(radar_bev, np.float32), True), source.lidar, source.radar_stamp,
                              source.lidar_stamp), True)


class BevInput:
    """``node.input: bev`` as the calibration node takes it (:class:`BevFrontEnd` in :attr:`front`):
    before the radar's mounting is known the raw radar BEVs pair, after it the deskewed ones. The
    pairs drawn before it wait (:meth:`hold`) for radar_bev_node's deskewed BEVs of their scans, which
    it publishes once it gets the mounting, and are drawn again with them; a deskewed BEV of a scan
    whose pair was formed raw is not paired again (its old stamp would reset the pairing). Safe for
    one thread adding and others holding."""

    def __init__(self, params: dict, keep: int):
        import threading

        self.front = BevFrontEnd(params)
        self.keep = int(keep)
        self.held: dict = {}  # radar stamp -> a pair's source, until its deskewed radar BEV comes
        self.early: dict = {}  # radar stamp -> a deskewed BEV that came before its pair asked for it
        self.raw_newest = -np.inf  # s: the newest raw radar BEV taken
        self._lock = threading.Lock()

    def add(self, sensor: str, sample, mount_known: bool) -> tuple[list[BevPair], list[BevPair]]:
        """(new pairs, pairs drawn again) after one sample: ``pose`` (a batch of (stamp, T_odom_body)),
        or (stamp, image) of ``lidar_bev``, ``radar_bev_raw`` or ``radar_bev``."""
        if sensor == "pose":
            return self.front.add_poses(sample), []
        stamp, image = sample
        if sensor == "lidar_bev":
            return self.front.add_lidar_bev(stamp, image), []
        with self._lock:
            held = self.held.pop(stamp, None) if sensor == "radar_bev" else None
        if held is not None:  # a bootstrap pair's radar, now deskewed
            return [], [self.front.redraw(held, image)]
        if (sensor == "radar_bev") != mount_known:
            return [], []  # before the mounting is known the raw BEVs count, after it the deskewed ones
        if sensor == "radar_bev_raw":
            self.raw_newest = max(self.raw_newest, stamp)
        elif stamp <= self.raw_newest:  # its pair was formed raw, and will be drawn again with this BEV
            with self._lock:
                self.early[stamp] = image
                while len(self.early) > self.keep:
                    self.early.pop(min(self.early))
            return [], []
        return self.front.add_radar_bev(stamp, image, sensor == "radar_bev"), []

    def hold(self, sources, keep_sources: bool) -> list[BevPair]:
        """The pairs the calibration wants drawn again (``sources``): those whose deskewed BEV came
        already, drawn; the others held until it comes (at most :attr:`keep`)."""
        self.front.keep_sources = keep_sources
        ready = []
        with self._lock:
            for src in sources:
                image = self.early.pop(src.radar_stamp, None)
                if image is not None:
                    ready.append(self.front.redraw(src, image))
                else:
                    self.held[src.radar_stamp] = src
            while len(self.held) > self.keep:
                self.held.pop(min(self.held))
        return ready

"""The ground-truth drive simulator: a world, a drive, a sensor rig, and every measurement in time order.

``Simulation(SimConfig(scene=..., duration=..., seed=...))`` makes recordings like those of the
paper's platform (MulRan: Navtech CIR204-H radar, Ouster OS1-64 LiDAR, Xsens IMU) with known
ground truth. Times inside are seconds from the drive's start; every stamp handed out is absolute
(``start_ns`` + t, integer ns). A LiDAR cloud is stamped at the start of its turn (the Ouster
``t`` field counts from there); a radar image where ``radar.stamp`` of its layout says. A sensor
whose clock or driver is late (``radar_time_offset``, ``lidar_time_offset``: its stamps minus the
true times, s) stamps every measurement, per-azimuth times included, that much later, and its
messages arrive that much later; the IMU and the odometry keep the true clock.

A drive can also be written as a spec, ``sim:SCENE:SEED:DURATION[:RIG][:KEY=VALUE...]``
(:meth:`SimConfig.from_spec`), e.g. ``sim:street_canyon:7:30:mulran:radar_latency=0.04:speed=8``.

The radar's mounting and latency can change during a drive, as after a knock, a re-mount or a
driver restart: ``mount_change=T,DX,DY,DYAW`` moves the radar's mount on the base by DX, DY (m) and
DYAW (deg) from drive time T (s) on, ``latency_change=T,STEP`` makes its stamps STEP s later from
T on; ``mount_drift=T0,T1,DX,DY,DYAW`` moves it by DX, DY, DYAW linearly from T0 to T1 (a bracket
creeping or warming), then holds. A sweep takes the mounting and the lateness of its start.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .drive import Drive, DriveProfile, make_drive
from .sensor_models import (imu_track, ImuModel, lidar_sweep, LidarModel, LidarSweep, odometry_track, OdometryModel,
                            radar_sweep, RadarModel)
from .world import make_world, SCENES, World
from ..imu import ImuSample
from ..lidar import LidarScan
from ..linalg import matmul
from ..messages import ns_seconds
from ..odometry import OdometrySample
from ..radar import PRESETS, RadarLayout, RadarScan
from ..transforms import inverse, matrix_from_xyzrpy, planar, quaternion

DEG = np.pi / 180


@dataclass(frozen=True)
class Rig:
    """Sensor mountings on the base: ``[x, y, z, roll, pitch, yaw]`` (m, rad) of each sensor (T_base_sensor)."""

    lidar: tuple
    radar: tuple
    imu: tuple

    def T_base(self, sensor: str) -> np.ndarray:
        return matrix_from_xyzrpy(getattr(self, sensor))

    @property
    def T_lidar_radar(self) -> np.ndarray:
        return matmul(inverse(self.T_base("lidar")), self.T_base("radar"))


#: Rigs: MulRan's (the LiDAR faces backwards), and others with larger offsets and other yaws.
RIGS = {
    "mulran": Rig((1.7042, -0.021, 1.8047, 0.0, 0.0, 179.6654 * DEG), (1.50, -0.04, 1.97, 0.0, 0.0, 0.9 * DEG),
                  (0.0, 0.0, 0.8, 0.0, 0.0, 0.0)),
    "forward": Rig((1.2, 0.0, 1.9, 0.0, 0.0, 0.0), (2.1, 0.25, 1.55, 0.0, 0.0, -3.0 * DEG),
                   (0.3, 0.0, 0.9, 0.0, 0.0, 0.0)),
    "large_offset": Rig((0.4, 0.45, 2.0, 0.0, 0.0, 90.0 * DEG), (3.3, -0.7, 0.95, 0.0, 0.0, -12.0 * DEG),
                        (-0.5, 0.2, 1.0, 0.0, 0.0, 180.0 * DEG)),
    "sideways": Rig((1.0, 0.0, 1.95, 0.0, 0.0, -90.0 * DEG), (1.9, 0.85, 1.5, 0.0, 0.0, 45.0 * DEG),
                    (0.1, -0.2, 1.1, 0.0, 0.0, 90.0 * DEG)),
}

FRAMES = {"world": "world", "odom": "odom", "base": "base_link", "lidar": "lidar", "radar": "radar", "imu": "imu"}
TOPICS = {"radar": "/radar/polar", "lidar": "/lidar/points", "imu": "/imu/data", "odom": "/odom"}
#: log (arrival) delay after a measurement is complete, ns
LATENCY_NS = {"radar": 8_000_000, "lidar": 6_000_000, "imu": 1_000_000, "odom": 25_000_000}


@dataclass(frozen=True)
class SimConfig:
    """What to simulate. ``start_ns``: the absolute time (ns since the epoch) of the drive's start."""

    scene: str = "street_canyon"
    duration: float = 10.0
    seed: int = 0
    rig: str = "mulran"
    radar_preset: str = "mulran"
    start_ns: int = 1_567_000_000_000_000_000
    lidar: LidarModel = field(default_factory=LidarModel)
    radar: RadarModel = field(default_factory=RadarModel)
    imu: ImuModel = field(default_factory=ImuModel)
    odometry: OdometryModel = field(default_factory=OdometryModel)
    drive: DriveProfile = field(default_factory=DriveProfile)
    radar_time_offset: float = 0.0  # s, the radar's stamps minus the true times of its data
    lidar_time_offset: float = 0.0  # s, the LiDAR's
    mount_change: tuple = ()  # (t s, dx m, dy m, dyaw deg): the radar's mount on the base moves at t
    latency_change: tuple = ()  # (t s, step s): the radar's stamps step later at t
    mount_drift: tuple = ()  # (t0 s, t1 s, dx m, dy m, dyaw deg): the mount moves linearly from t0 to t1

    #: the KEY=VALUE options of a spec: the SimConfig or DriveProfile field each sets
    SPEC_KEYS = {"radar_latency": "radar_time_offset", "lidar_latency": "lidar_time_offset",
                 "speed": "drive.cruise_speed", "start_speed": "drive.start_speed", "max_speed": "drive.max_speed",
                 "stops": "drive.stops_per_minute", "accel": "drive.max_accel", "start": "drive.start_s",
                 "radar_floor": "radar.noise_floor", "radar_interference": "radar.interference",
                 "mount_change": "mount_change", "latency_change": "latency_change", "mount_drift": "mount_drift"}
    #: the options whose VALUE is a comma-separated list, and its length
    SPEC_LISTS = {"mount_change": 4, "latency_change": 2, "mount_drift": 5}

    @classmethod
    def from_spec(cls, spec: str) -> "SimConfig":
        """``sim:SCENE:SEED:DURATION[:RIG][:KEY=VALUE...]``; KEYs are :data:`SPEC_KEYS` (s, m/s, stops
        per minute, m/s^2, m along the route; the radar's noise floor in dB at 10 m, the share of its
        azimuths with an interference streak; ``mount_change=T,DX,DY,DYAW``, ``latency_change=T,STEP``
        and ``mount_drift=T0,T1,DX,DY,DYAW`` as the module says). ``speed`` alone drives at that
        constant speed (start and top speed the same)."""
        parts = spec.split(":")
        if parts[0] != "sim" or len(parts) < 4:
            raise ValueError(f"{spec!r} is not sim:SCENE:SEED:DURATION[:RIG][:KEY=VALUE...]")
        rig = parts[4] if len(parts) > 4 and "=" not in parts[4] else "mulran"
        options = [p for p in parts[4:] if "=" in p]
        if any("=" not in p for p in parts[5:]):
            raise ValueError(f"{spec!r}: options after the rig are KEY=VALUE")
        top, drive, radar = {}, {}, {}
        for item in options:
            key, _, value = item.partition("=")
            if key not in cls.SPEC_KEYS:
                raise ValueError(f"{spec!r}: option {key!r} is not one of {sorted(cls.SPEC_KEYS)}")
            group, _, name = cls.SPEC_KEYS[key].rpartition(".")
            if key in cls.SPEC_LISTS:
                try:
                    values = tuple(float(v) for v in value.split(","))
                except ValueError:
                    values = ()
                if len(values) != cls.SPEC_LISTS[key]:
                    raise ValueError(f"{spec!r}: {key} takes {cls.SPEC_LISTS[key]} numbers separated by commas, "
                                     f"got {value!r}")
                top[name] = values
                continue
            {"drive": drive, "radar": radar, "": top}[group][name] = float(value)
        if "interference" in radar and not 0.0 <= radar["interference"] <= 1.0:
            raise ValueError(f"{spec!r}: radar_interference {radar['interference']:g} is not a share in [0, 1]")
        if "cruise_speed" in drive:
            drive.setdefault("start_speed", drive["cruise_speed"])
            drive.setdefault("max_speed", max(drive["cruise_speed"], 0.1))
        try:
            scene, seed, duration = parts[1], int(parts[2]), float(parts[3])
        except ValueError as exc:
            raise ValueError(f"{spec!r}: SEED is an integer and DURATION seconds ({exc})") from exc
        return cls(scene=scene, seed=seed, duration=duration, rig=rig, drive=DriveProfile(**drive),
                   radar=RadarModel(**radar), **top)

    def __post_init__(self):
        if self.scene not in SCENES:
            raise ValueError(f"scene {self.scene!r} is not one of {SCENES}")
        if self.rig not in RIGS:
            raise ValueError(f"rig {self.rig!r} is not one of {tuple(RIGS)}")
        if self.radar_preset not in PRESETS:
            raise ValueError(f"radar preset {self.radar_preset!r} is not one of {tuple(PRESETS)}")
        if not self.duration > 0:
            raise ValueError(f"duration {self.duration!r} is not > 0 s")
        for name, n in self.SPEC_LISTS.items():
            value = tuple(getattr(self, name))
            if value and (len(value) != n or not all(np.isfinite(value)) or not value[0] >= 0):
                raise ValueError(f"{name} {value!r} is not {n} finite numbers from a time >= 0 s")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if self.mount_drift and not self.mount_drift[1] > self.mount_drift[0]:
            raise ValueError(f"mount_drift {self.mount_drift!r}: its end T1 is not after its start T0")


class Simulation:
    """One simulated recording. Sweeps are computed on demand, each from its own seeded generator."""

    def __init__(self, config: SimConfig = SimConfig(), world: World | None = None, drive: Drive | None = None):
        self.config = config
        self.world = world if world is not None else make_world(config.scene, config.seed)
        self.drive = drive if drive is not None else make_drive(self.world.route, config.duration + 1.0,
                                                                config.drive, config.seed)
        self.rig = RIGS[config.rig]
        self.layout: RadarLayout = config.radar.layout(PRESETS[config.radar_preset])
        self._imu = self._odom = None

    # ------------------------------------------------------------------ clocks

    @property
    def start(self) -> float:
        """Absolute time (s) of the drive's start."""
        return self.config.start_ns * 1e-9

    def stamp_ns(self, t: float) -> int:
        """Absolute stamp (ns) of drive time ``t`` s."""
        return self.config.start_ns + int(round(t * 1e9))

    def _rng(self, stream: int, index: int = 0) -> np.random.Generator:
        return np.random.default_rng([self.config.seed, stream, index])

    @property
    def lidar_count(self) -> int:
        """LiDAR turns wholly inside the drive."""
        return int(np.floor(self.config.duration / self.config.lidar.scan_period + 1e-9))

    @property
    def radar_count(self) -> int:
        return int(np.floor(self.config.duration / self.config.radar.scan_period + 1e-9))

    def lidar_start(self, k: int) -> float:
        return k * self.config.lidar.scan_period

    def radar_stamp(self, k: int) -> float:
        """Drive time (s) of radar sweep ``k``'s stamp (sweep k spans [k T, (k + 1) T]), on the true clock."""
        T = self.config.radar.scan_period
        return (k + {"start": 0.0, "middle": 0.5, "end": 1.0}[self.layout.stamp]) * T

    def radar_time_offset(self, t: float) -> float:
        """s: the radar's lateness for a sweep that starts at drive time ``t`` (``latency_change``)."""
        c = self.config
        return c.radar_time_offset + (c.latency_change[1] if c.latency_change and t >= c.latency_change[0] else 0.0)

    def T_base_radar(self, t: float) -> np.ndarray:
        """The radar's mount on the base for a sweep that starts at drive time ``t`` (``mount_change``,
        ``mount_drift``)."""
        c = self.config
        move = np.zeros(3)  # dx m, dy m, dyaw deg
        if c.mount_change and t >= c.mount_change[0]:
            move += c.mount_change[1:]
        if c.mount_drift:
            t0, t1 = c.mount_drift[:2]
            move += np.asarray(c.mount_drift[2:]) * float(np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0))
        if not move.any():
            return self.rig.T_base("radar")
        x, y, z, roll, pitch, yaw = self.rig.radar
        return matrix_from_xyzrpy([x + move[0], y + move[1], z, roll, pitch, yaw + move[2] * DEG])

    def T_lidar_radar(self, t: float) -> np.ndarray:
        """The true T_lidar_radar of a radar sweep that starts at drive time ``t``."""
        return matmul(inverse(self.rig.T_base("lidar")), self.T_base_radar(t))

    def radar_stamp_ns(self, k: int) -> int:
        """The header stamp (ns) of radar sweep ``k``: on the radar's clock (:meth:`radar_time_offset`)."""
        T = self.config.radar.scan_period
        return self.stamp_ns(self.radar_stamp(k) + self.radar_time_offset(k * T))

    def lidar_stamp_ns(self, k: int) -> int:
        """The header stamp (ns) of LiDAR turn ``k`` (its start): on the LiDAR's clock."""
        return self.stamp_ns(self.lidar_start(k) + self.config.lidar_time_offset)

    # ------------------------------------------------------------------ measurements

    def lidar_sweep(self, k: int) -> LidarSweep:
        """Turn ``k`` (drive-time columns, organised, with the hit primitive of every beam)."""
        return lidar_sweep(self.world, self.drive, self.rig.T_base("lidar"), self.config.lidar,
                           self.lidar_start(k), self._rng(1, k))

    def lidar_scan(self, k: int, sweep: LidarSweep | None = None) -> LidarScan:
        """Turn ``k`` as a :class:`LidarScan` on the absolute clock, organised beams x columns
        (row-major; no return = NaN), stamped at the turn's start."""
        sweep = sweep or self.lidar_sweep(k)
        B, C = sweep.intensity.shape
        stamp = ns_seconds(self.lidar_stamp_ns(k))
        times = np.broadcast_to(stamp + (sweep.times - sweep.start)[None, :], (B, C)).ravel()
        return LidarScan(sweep.xyz.reshape(-1, 3), sweep.intensity.ravel(), times, stamp, FRAMES["lidar"])

    def radar_scan(self, k: int, absolute: bool = True) -> RadarScan:
        """Sweep ``k``; ``absolute`` puts stamp and azimuth times on the absolute clock."""
        T = self.config.radar.scan_period
        scan = radar_sweep(self.world, self.drive, self.T_base_radar(k * T), self.config.radar, self.layout,
                           self.radar_stamp(k), self._rng(2, k))
        if absolute:
            stamp = ns_seconds(self.radar_stamp_ns(k))
            scan.times = stamp + (scan.times - scan.stamp)
            scan.stamp = stamp
        scan.frame_id = FRAMES["radar"]
        return scan

    def imu(self):
        """The whole IMU track (drive times)."""
        if self._imu is None:
            self._imu = imu_track(self.drive, self.rig.T_base("imu"), self.config.imu, 0.0,
                                  self.config.duration, self._rng(3))
        return self._imu

    def odometry(self):
        """The whole odometry track (drive times)."""
        if self._odom is None:
            self._odom = odometry_track(self.drive, self.config.odometry, 0.0, self.config.duration, self._rng(4))
        return self._odom

    def imu_sample(self, i: int) -> ImuSample:
        tr = self.imu()
        return ImuSample(ns_seconds(self.stamp_ns(tr.times[i])), tr.gyro[i], tr.accel[i], tr.orientation[i],
                         FRAMES["imu"])

    def odometry_sample(self, i: int) -> OdometrySample:
        tr = self.odometry()
        return OdometrySample(ns_seconds(self.stamp_ns(tr.times[i])), tr.T_odom_base[i], tr.linear[i], tr.angular[i],
                              FRAMES["odom"], FRAMES["base"])

    def events(self) -> list[tuple[int, str, int]]:
        """Every measurement as (arrival ns, sensor, index), in arrival order: a scan arrives when
        its sweep is complete, plus a small latency (and a late sensor's lateness)."""
        c = self.config
        lidar_late = max(int(round(c.lidar_time_offset * 1e9)), 0)
        ev = [(self.stamp_ns(self.lidar_start(k) + c.lidar.scan_period) + LATENCY_NS["lidar"] + lidar_late, "lidar", k)
              for k in range(self.lidar_count)]
        T = c.radar.scan_period
        ev += [(self.stamp_ns((k + 1) * T) + LATENCY_NS["radar"]
                + max(int(round(self.radar_time_offset(k * T) * 1e9)), 0), "radar", k)
               for k in range(self.radar_count)]
        ev += [(self.stamp_ns(t) + LATENCY_NS["imu"], "imu", i) for i, t in enumerate(self.imu().times)]
        ev += [(self.stamp_ns(t) + LATENCY_NS["odom"], "odom", i) for i, t in enumerate(self.odometry().times)]
        order = {"imu": 0, "odom": 1, "lidar": 2, "radar": 3}
        return sorted(ev, key=lambda e: (e[0], order[e[1]], e[2]))

    # ------------------------------------------------------------------ ground truth

    def ground_truth(self, rate: float = 100.0) -> dict:
        """Plain data of the truth: T_lidar_radar, every mounting, and the base trajectory."""
        T = self.rig.T_lidar_radar
        x, y, yaw = planar(T)
        times = np.arange(0, int(np.floor(self.config.duration * rate)) + 1) / rate
        poses = self.drive.pose(times)
        traj = np.column_stack([self.start + times, poses[:, :3, 3], quaternion(poses)])
        cfg = dataclasses.asdict(self.config)
        return {
            "description": "radar_lidar_calib simulator ground truth. T_a_b maps frame b into a (REP 103); "
                           "mounts are [x, y, z, roll, pitch, yaw] (m, rad) of each sensor in base_link; "
                           "trajectory rows are [t, x, y, z, qx, qy, qz, qw] of base_link in world.",
            "scene": self.config.scene, "seed": self.config.seed, "rig": self.config.rig,
            "duration": self.config.duration, "start_time": self.start, "start_ns": self.config.start_ns,
            "frames": dict(FRAMES), "topics": dict(TOPICS),
            "T_lidar_radar": {"x": float(x), "y": float(y), "yaw": float(yaw), "yaw_deg": float(np.degrees(yaw)),
                              "matrix": np.round(T, 12).tolist()},
            # the radar's stamp minus the true time of its data, on the LiDAR's clock (ARCHITECTURE.md)
            "time_offset": float(self.config.radar_time_offset - self.config.lidar_time_offset),
            "mounts": {s: [float(v) for v in getattr(self.rig, s)] for s in ("lidar", "radar", "imu")},
            "changes": self.changes(),
            "T_world_odom": np.round(self.odometry().T_world_odom, 12).tolist(),
            "radar_layout": self.layout.to_params(),
            "config": {k: v for k, v in cfg.items() if not isinstance(v, dict)},
            "models": {k: v for k, v in cfg.items() if isinstance(v, dict)},
            "trajectory": np.round(traj, 9).tolist(),
        }

    def changes(self) -> list[dict]:
        """The changes of the radar's mounting and lateness, in time order: ``stamp`` (absolute s: the first
        radar sweep that has it starts then or later), ``kind`` (``mount``, ``latency`` or ``drift``, whose
        ``end`` is the absolute s it stops at), and the truth from then on (a drift's from its end):
        ``T_lidar_radar`` (x, y m; yaw rad, yaw_deg) and ``time_offset`` (s, ARCHITECTURE.md)."""
        c, out = self.config, []
        for kind, change in (("mount", c.mount_change), ("latency", c.latency_change), ("drift", c.mount_drift)):
            if change:
                t = float(change[1] if kind == "drift" else change[0])
                x, y, yaw = planar(self.T_lidar_radar(t))
                out.append({"stamp": self.start + float(change[0]), "kind": kind,
                            **({"end": self.start + t} if kind == "drift" else {}),
                            "T_lidar_radar": {"x": float(x), "y": float(y), "yaw": float(yaw),
                                              "yaw_deg": float(np.degrees(yaw))},
                            "time_offset": float(self.radar_time_offset(t) - c.lidar_time_offset)})
        return sorted(out, key=lambda d: d["stamp"])

    def parameters(self) -> dict:
        """The package parameters (flat names) that read this recording correctly."""
        c = self.config
        params = dict(self.layout.to_params())
        params.update({
            "lidar.scan_period": c.lidar.scan_period, "lidar.stamp": "start", "lidar.rotation": "cw",
            "lidar.start_azimuth": float(c.lidar.start_azimuth),
            "lidar.mount": [float(v) for v in self.rig.lidar], "imu.mount": [float(v) for v in self.rig.imu],
            "base_frame": FRAMES["base"], "lidar_frame": FRAMES["lidar"], "radar_frame": FRAMES["radar"],
        })
        return params

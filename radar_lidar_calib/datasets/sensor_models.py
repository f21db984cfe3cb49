"""Simulated sensors on a moving vehicle: a spinning imaging radar, a spinning LiDAR, an IMU and an odometry.

Each sensor samples the world at its own instants along the ground-truth drive: a LiDAR column
and a radar azimuth are taken at their own time, with the sensor where the vehicle was then (the
rolling shutter the package must remove). Times are seconds from the drive's start; mountings
``T_base_sensor`` (4 x 4). Every sweep draws its noise from its own seeded generator, so a sweep
is the same whatever else is simulated.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .drive import Drive
from .raycast import all_hits_2d, first_hits, GROUND
from .world import LIDAR_REFLECTIVITY, RADAR_RCS, RADAR_TRANSMISSION, World
from ..imu import GRAVITY
from ..linalg import matmul
from ..radar import normalised_intensity, RadarLayout, sweep_times
from ..transforms import inverse, rotation_log

# --------------------------------------------------------------------------- LiDAR


@dataclass(frozen=True)
class LidarModel:
    """An Ouster OS1-64-like LiDAR: 64 beams over +-16.6 deg, 1024 columns, 10 Hz.

    Columns turn clockwise seen from above (as an Ouster's do), starting at ``start_azimuth``
    (rad, REP 103 in the LiDAR frame: pi = straight back); all beams of a column fire at the
    column's time.
    """

    beams: int = 64
    columns: int = 1024
    fov_up: float = 16.6          # deg
    fov_down: float = -16.6       # deg
    scan_period: float = 0.1      # s
    start_azimuth: float = np.pi  # rad
    max_range: float = 120.0      # m
    min_range: float = 0.8        # m
    range_noise: float = 0.015    # m, 1 sigma
    dropout: float = 0.01         # fraction of returns lost at random

    def elevations(self) -> np.ndarray:
        """Beam elevations (rad), beam 0 the highest (Ouster ring order)."""
        return np.radians(np.linspace(self.fov_up, self.fov_down, self.beams))

    def azimuths(self) -> np.ndarray:
        """Column azimuths (rad) in the LiDAR frame."""
        return self.start_azimuth - 2 * np.pi * np.arange(self.columns) / self.columns


@dataclass
class LidarSweep:
    """One turn, organised (beams x columns): xyz (B, C, 3) m in the LiDAR frame at each column's
    time, NaN where there is no return; intensity (B, C); times (C,) s; hit (B, C) primitive id
    (:data:`~.raycast.GROUND`, or -2 for none)."""

    xyz: np.ndarray
    intensity: np.ndarray
    times: np.ndarray
    hit: np.ndarray
    start: float


def lidar_sweep(world: World, drive: Drive, T_base_lidar: np.ndarray, model: LidarModel, start: float,
                rng: np.random.Generator) -> LidarSweep:
    """The LiDAR turn that starts at ``start`` s."""
    B, C = model.beams, model.columns
    times = start + model.scan_period * np.arange(C) / C
    T_world_lidar = matmul(drive.pose(times), T_base_lidar)
    el, az = model.elevations()[:, None], model.azimuths()[None, :]
    d_lidar = np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), -1)
    d_world = np.einsum("cij,bcj->bci", T_world_lidar[:, :3, :3], d_lidar)
    origin = np.broadcast_to(T_world_lidar[None, :, :3, 3], (B, C, 3))
    t_rays = np.broadcast_to(times[None], (B, C))
    rng_true, hit = first_hits(world, origin.reshape(-1, 3), d_world.reshape(-1, 3), t_rays.ravel(),
                               model.max_range)
    rng_true, hit = rng_true.reshape(B, C), hit.reshape(B, C)
    refl = np.where(hit == GROUND, LIDAR_REFLECTIVITY[0], LIDAR_REFLECTIVITY[np.maximum(world.kinds[np.maximum(hit, 0)], 0)]
                    if world.n_primitives else LIDAR_REFLECTIVITY[0])
    measured = rng_true + rng.normal(0, model.range_noise, (B, C))
    # weak, far returns drop out more often than the random fraction
    p_drop = model.dropout + (1 - refl) * np.clip(rng_true / model.max_range, 0, 1) ** 4
    ok = np.isfinite(rng_true) & (rng.uniform(size=(B, C)) >= p_drop) & (measured >= model.min_range)
    xyz = np.where(ok[..., None], np.where(ok, measured, 0.0)[..., None] * d_lidar, np.nan)
    intensity = np.where(ok, 255 * refl * np.exp(-np.nan_to_num(rng_true, posinf=0) / 150)
                         * rng.lognormal(0, 0.15, (B, C)), 0).astype(np.float32)
    return LidarSweep(xyz, intensity, times, np.where(ok, hit, -2), start)


# --------------------------------------------------------------------------- radar


@dataclass(frozen=True)
class RadarModel:
    """A Navtech CIR204-H-like radar: 400 azimuths, 3360 bins of 0.0595238 m, 4 Hz, 8-bit dB-like output.

    Artefacts: a horizontal beam (``beamwidth`` deg FWHM, ``sub_rays`` rays across it) with
    side-lobes (``sidelobes``: (offset deg, gain dB)); a fan beam ``elevation_up`` /
    ``elevation_down`` deg; penetration (returns from behind objects, each weakened by what it
    passed through); range blur and range side-lobes; multipath ghosts; a range-dependent
    noise floor with multiplicative speckle; ring noise near the sensor; radial saturation
    streaks behind strong near targets and from interference. ``artefacts`` False keeps only
    the beam, the range blur and the 8-bit scale (for geometry tests).
    """

    azimuths: int = 400
    bins: int = 3360
    range_resolution: float = 0.0595238
    scan_period: float = 0.25
    beamwidth: float = 1.8
    sub_rays: int = 5
    sidelobes: tuple = ((3.2, -18.0), (-3.2, -18.0), (5.5, -24.0), (-5.5, -24.0))
    elevation_up: float = 3.0
    elevation_down: float = 6.0
    range_blur: float = 2.5           # bins, 1 sigma
    range_sidelobe: float = -16.0     # dB, a skirt of 10 bins (1 sigma) around every return
    noise_floor: float = -50.0        # dB at 10 m
    noise_slope: float = -3.0         # dB per decade of range
    speckle_looks: float = 1.2
    ring_gain: float = -44.0          # dB at the sensor, decaying over ~1 m
    ghost_gain: float = -16.0         # dB, multipath copy of the strongest return of an azimuth
    streak_threshold: float = -6.0   # dB: a return this strong within 25 m saturates the azimuth
    streak_gain: float = 8.0          # dB above the noise floor, along a saturated azimuth
    interference: float = 0.006       # fraction of azimuths with an interference streak
    ground_clutter: float = -36.0     # dB: ground returns at 10 m for clutter 1 (in the fan beam)
    gain: float = 13.0                 # dB on every return (sets target brightness)
    db_min: float = -56.0             # dB at output count 0
    counts_per_db: float = 3.2        # output counts per dB
    artefacts: bool = True

    def layout(self, preset: RadarLayout) -> RadarLayout:
        """``preset`` with this radar's range resolution and sweep period."""
        import dataclasses

        return dataclasses.replace(preset, range_resolution=self.range_resolution, scan_period=self.scan_period)


def _blur_range(P: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur (``sigma`` bins) along the range axis of an (azimuth, bin) image, zero outside."""
    k = 2 * int(np.ceil(4 * sigma)) + 1
    return cv2.GaussianBlur(P, (k, 1), sigmaX=sigma, sigmaY=0.1, borderType=cv2.BORDER_CONSTANT)


def _db(x):
    return 10.0 ** (np.asarray(x, float) / 10.0)


def _heights(world: World) -> tuple[np.ndarray, np.ndarray]:
    z = np.vstack([world.box_z, world.cyl_z,
                   np.column_stack([world.sph_centre[:, 2] - world.sph_radius, world.sph_centre[:, 2] + world.sph_radius])])
    return z[:, 0], z[:, 1]


def radar_sweep(world: World, drive: Drive, T_base_radar: np.ndarray, model: RadarModel, layout: RadarLayout,
                stamp: float, rng: np.random.Generator):
    """The radar sweep stamped ``stamp`` s (where ``layout.stamp`` says), as a :class:`~..radar.RadarScan`.

    Azimuth angles and times follow ``layout`` exactly as the decoder reads them back. The
    scan's times are seconds from the drive's start; the caller moves them onto its clock.
    """
    from ..radar import RadarScan

    A, J = model.azimuths, model.sub_rays
    k = np.arange(A)
    az = layout.azimuth_offset + layout.direction_sign * 2 * np.pi * k / A
    times = sweep_times(A, model.scan_period, stamp, layout.stamp)
    sigma = np.radians(model.beamwidth) / 2.3548
    offsets = np.linspace(-1.2, 1.2, J) * np.radians(model.beamwidth) / 2 if J > 1 else np.zeros(1)
    gains = np.exp(-0.5 * (offsets / sigma) ** 2)
    gains = gains / gains.sum()
    if model.artefacts:
        offsets = np.concatenate([offsets, np.radians([o for o, _ in model.sidelobes])])
        gains = np.concatenate([gains, _db([g for _, g in model.sidelobes])])
    n_sub = len(offsets)
    T_world_radar = matmul(drive.pose(times), T_base_radar)
    ang = (az[:, None] + offsets[None]).ravel()
    d_radar = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1)
    R = np.repeat(T_world_radar[:, :3, :3], n_sub, axis=0)
    d_world = np.einsum("nij,nj->ni", R, d_radar)
    d_world[:, 2] = 0
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    origin = np.repeat(T_world_radar[:, :3, 3], n_sub, axis=0)
    t_rays = np.repeat(times, n_sub)
    max_range = model.bins * model.range_resolution + layout.range_offset
    rays, dist, prim = all_hits_2d(world, origin, d_world, t_rays, max_range)
    z_lo, z_hi = _heights(world)
    h = origin[rays, 2]
    visible = (z_lo[prim] <= h + dist * np.tan(np.radians(model.elevation_up))) & \
              (z_hi[prim] >= h - dist * np.tan(np.radians(model.elevation_down)))
    rays, dist, prim = rays[visible], dist[visible], prim[visible]
    kinds = world.kinds[prim] if len(prim) else np.zeros(0, int)
    log_t = np.log(np.maximum(RADAR_TRANSMISSION[kinds], 1e-6))
    starts = np.flatnonzero(np.r_[True, rays[1:] != rays[:-1]]) if len(rays) else np.zeros(0, int)
    sizes = np.diff(np.r_[starts, len(rays)])
    cum = np.cumsum(log_t)
    group_base = np.repeat(np.r_[0.0, cum[starts[1:] - 1]], sizes) if len(rays) else cum
    passed = np.exp(cum - log_t - group_base)  # power left after what the ray passed through
    if not model.artefacts:
        passed = (np.arange(len(rays)) == np.repeat(starts, sizes)).astype(float)  # first return only
    power = _db(model.gain) * RADAR_RCS[kinds] * gains[rays % n_sub] * passed / np.maximum(dist, 2.0) ** 2
    az_idx = rays // n_sub
    bins = np.floor((dist - layout.range_offset) / model.range_resolution).astype(int)
    keep = (bins >= 0) & (bins < model.bins) & (power > 0)
    P = np.bincount(az_idx[keep] * model.bins + bins[keep], power[keep], A * model.bins).reshape(
        A, model.bins).astype(np.float32)
    ranges = layout.range_offset + (np.arange(model.bins) + 0.5) * model.range_resolution
    if model.artefacts:
        peak_bin = P.argmax(axis=1)
        peak = P[k, peak_bin]
        hit_rows = np.nonzero(peak > 0)[0]
        ghost_bin = 2 * peak_bin[hit_rows] + 1 + rng.integers(0, 3, len(hit_rows))
        inside = ghost_bin < model.bins
        np.add.at(P, (hit_rows[inside], ghost_bin[inside]), peak[hit_rows[inside]] * _db(model.ghost_gain))
        P = P + _db(model.range_sidelobe) * _blur_range(P, 10.0) * 10.0
    if model.artefacts:
        # the ground in the lower fan beam: world-fixed clutter along each azimuth's centre ray
        centre_rays = np.arange(A) * n_sub + J // 2
        ground_xy = origin[centre_rays, None, :2] + ranges[None, :, None] * d_world[centre_rays, None, :2]
        h = origin[centre_rays, 2:3]
        grazing = np.clip(ranges[None] * np.tan(np.radians(model.elevation_down)) / h, 0, 1)
        P += (_db(model.ground_clutter) * grazing * (10.0 / np.maximum(ranges, 2.0)) ** 2.5).astype(np.float32) \
            * world.ground_clutter(ground_xy)
    P = _blur_range(P, model.range_blur)
    floor = _db(model.noise_floor + model.noise_slope * np.log10(np.maximum(ranges, 0.5) / 10.0))
    floor = floor.astype(np.float32)
    noise = np.broadcast_to(floor, P.shape).copy()
    if model.artefacts:
        noise += _db(model.ring_gain) * np.exp(-ranges / 0.8)
        near = ranges < 25.0
        strong = P[:, near].max(axis=1) > _db(model.streak_threshold) if near.any() else np.zeros(A, bool)
        noisy = strong | (rng.uniform(size=A) < model.interference)
        noise[noisy] += _db(model.streak_gain) * floor * rng.uniform(0.5, 2.0, (int(noisy.sum()), 1))
        obs = (P + noise) * (rng.standard_gamma(model.speckle_looks, P.shape, dtype=np.float32)
                             / np.float32(model.speckle_looks))
    else:
        obs = P + noise
    counts = np.clip(np.round((np.float32(10) * np.log10(obs) - np.float32(model.db_min))
                              * np.float32(model.counts_per_db)), 0, 255)
    intensity = normalised_intensity(counts.astype(np.uint8))  # exactly what the decoder reads back
    return RadarScan(intensity, az, times, model.range_resolution, layout.range_offset, stamp)


# --------------------------------------------------------------------------- IMU and odometry


@dataclass(frozen=True)
class ImuModel:
    """An Xsens-like IMU at ``rate`` Hz: white noise (per sample, 1 sigma), bias random walks
    (per sqrt(s)), initial biases (1 sigma), gravity along -z of the world."""

    rate: float = 100.0
    gyro_noise: float = 0.0017        # rad/s
    accel_noise: float = 0.01         # m/s^2
    gyro_bias_walk: float = 2e-5      # rad/s / sqrt(s)
    accel_bias_walk: float = 2e-4     # m/s^2 / sqrt(s)
    gyro_bias: float = 0.002          # rad/s
    accel_bias: float = 0.03          # m/s^2
    orientation_noise: float = 0.005  # rad


@dataclass
class ImuTrack:
    """IMU samples: times (N,) s, gyro (N, 3) rad/s, accel (N, 3) m/s^2 in the IMU frame,
    orientation (N, 4) [x, y, z, w] of the IMU in the world, and the true biases (N, 3) each."""

    times: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    orientation: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray


def ideal_imu(drive: Drive, T_base_imu: np.ndarray, times: np.ndarray, h: float = 1e-3):
    """Noise-free angular rate (N, 3) rad/s and specific force (N, 3) m/s^2 of the IMU frame,
    by central differences of its pose (errors O(h^2) on the C2 drive)."""
    T = {dt: matmul(drive.pose(times + dt), T_base_imu) for dt in (-h, 0.0, h)}
    R = T[0.0][:, :3, :3]
    omega = rotation_log(matmul(np.swapaxes(T[-h][:, :3, :3], 1, 2), T[h][:, :3, :3])) / (2 * h)
    acc_world = (T[h][:, :3, 3] - 2 * T[0.0][:, :3, 3] + T[-h][:, :3, 3]) / h ** 2
    force = np.einsum("nji,nj->ni", R, acc_world + np.array([0.0, 0.0, GRAVITY]))
    return omega, force, T[0.0]


def imu_track(drive: Drive, T_base_imu: np.ndarray, model: ImuModel, t0: float, t1: float,
              rng: np.random.Generator) -> ImuTrack:
    """IMU samples at ``model.rate`` from ``t0`` to ``t1`` s."""
    from scipy.spatial.transform import Rotation

    from ..transforms import quaternion

    times = np.arange(int(np.ceil(t0 * model.rate)), int(np.floor(t1 * model.rate)) + 1) / model.rate
    n = len(times)
    omega, force, T = ideal_imu(drive, T_base_imu, times)
    dt = 1.0 / model.rate
    gb = rng.normal(0, model.gyro_bias, 3) + np.cumsum(rng.normal(0, model.gyro_bias_walk * np.sqrt(dt), (n, 3)), 0)
    ab = rng.normal(0, model.accel_bias, 3) + np.cumsum(rng.normal(0, model.accel_bias_walk * np.sqrt(dt), (n, 3)), 0)
    gyro = omega + gb + rng.normal(0, model.gyro_noise, (n, 3))
    accel = force + ab + rng.normal(0, model.accel_noise, (n, 3))
    wobble = Rotation.from_rotvec(rng.normal(0, model.orientation_noise, (n, 3))).as_matrix()
    T_noisy = T.copy()
    T_noisy[:, :3, :3] = matmul(T[:, :3, :3], wobble)
    return ImuTrack(times, gyro, accel, quaternion(T_noisy), gb, ab)


@dataclass(frozen=True)
class OdometryModel:
    """A LiDAR/radar-odometry-like pose stream at ``rate`` Hz that drifts: each step's motion is
    scaled by (1 + N(0, scale_noise)), and gets N(0, lateral_noise * step) sideways and
    N(0, yaw_noise * step) rad of yaw (step in m); plus small roll/pitch noise."""

    rate: float = 10.0
    scale_noise: float = 0.01
    lateral_noise: float = 0.005
    yaw_noise: float = 0.0005
    tilt_noise: float = 0.0005


@dataclass
class OdometryTrack:
    """times (N,) s, T_odom_base (N, 4, 4), body-frame twist: linear (N, 3) m/s, angular (N, 3) rad/s.
    The odom frame is the base's pose at the first sample (T_world_odom)."""

    times: np.ndarray
    T_odom_base: np.ndarray
    linear: np.ndarray
    angular: np.ndarray
    T_world_odom: np.ndarray


def odometry_track(drive: Drive, model: OdometryModel, t0: float, t1: float,
                   rng: np.random.Generator) -> OdometryTrack:
    """Drifting odometry of the base from ``t0`` to ``t1`` s."""
    from ..transforms import matrix_from_xyzrpy

    times = np.arange(int(np.ceil(t0 * model.rate)), int(np.floor(t1 * model.rate)) + 1) / model.rate
    T_true = drive.pose(times)
    step = matmul(inverse(T_true[:-1]), T_true[1:])
    length = np.linalg.norm(step[:, :3, 3], axis=1)
    m = len(step)
    noise = np.column_stack([length * rng.normal(0, model.scale_noise, m),
                             length * rng.normal(0, model.lateral_noise, m), np.zeros(m),
                             rng.normal(0, model.tilt_noise, (m, 2)) * (length[:, None] > 0),
                             length * rng.normal(0, model.yaw_noise, m)])
    noisy = matmul(step, matrix_from_xyzrpy(noise))
    T = np.empty_like(T_true)
    T[0] = np.eye(4)
    for i in range(m):  # compose the drifting increments (one 4 x 4 product per 0.1 s)
        T[i + 1] = matmul(T[i], noisy[i])
    R = drive.rotation(times)
    linear = np.einsum("nji,nj->ni", R, drive.velocity(times))
    omega, _, _ = ideal_imu(drive, np.eye(4), times)
    return OdometryTrack(times, T, linear, omega, T_true[0])

"""How well deskewing works on a simulated drive, against the ground truth.

For each trajectory mode (IMU + odometry, IMU only, odometry only, none) the trajectory is
estimated from the recording's own IMU and odometry streams (never from the truth) and each scan
is deskewed to the start of its sweep. Every measurement has a true place: the sample put into
the world with the true pose of its own time. The error of a deskewed point is its distance from
that place once the scan is put into the world with the true pose of the reference time; raw
(not deskewed) scans get the same treatment. This is the deskew error alone, free of the
sensors' range noise and beam width. ``seam``: over the last 3 % of a sweep (the columns or
azimuths that meet the first ones at the start/end seam).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .simulator import Simulation
from ..deskew import deskew_lidar, deskewed_radar_points
from ..radar import radar_points
from ..trajectory import TrajectoryEstimator, Window
from ..transforms import apply

#: which streams feed the estimator in each row; "imu (odometry lost)": the odometry stops
#: ``LOST_BEFORE`` s before each scan (a fresh estimator per scan)
MODE_INPUTS = {"imu+odometry": (True, True), "imu (odometry lost)": (True, "lost"), "imu (no odometry)": (True, False),
               "odometry": (False, True), "none": (False, False)}
LOST_BEFORE = 1.5


@dataclass
class DeskewErrors:
    """Median errors (m): LiDAR points (all, seam), radar bright cells (all, seam); the modes seen."""

    lidar: float
    lidar_seam: float
    radar: float
    radar_seam: float
    modes: set


def estimator_for(sim: Simulation, imu: bool, odom, odom_until: float = float("inf")) -> TrajectoryEstimator:
    """An estimator fed the drive's IMU and/or odometry (odometry only before ``odom_until`` s)."""
    est = TrajectoryEstimator(sim.rig.T_base("imu"))
    for log_ns, sensor, k in sim.events():
        if sensor == "imu" and imu:
            est.add_imu(sim.imu_sample(k))
        elif sensor == "odom" and odom and sim.odometry().times[k] < odom_until:
            est.add_odometry(sim.odometry_sample(k))
    return est


def lidar_errors(sim: Simulation, k: int, window: Window):
    """(all, seam) median errors (m) of LiDAR turn ``k`` deskewed with ``window`` (mode none: raw)."""
    scan = sim.lidar_scan(k)
    T_body_lidar = sim.rig.T_base("lidar")
    ok = np.isfinite(scan.xyz[:, 0])
    columns, inverse_idx = np.unique(scan.times[ok], return_inverse=True)
    T_col = sim.drive.pose(columns - sim.start) @ T_body_lidar  # one true pose per column
    truth = np.einsum("nij,nj->ni", T_col[inverse_idx, :3, :3], scan.xyz[ok]) + T_col[inverse_idx, :3, 3]
    d = deskew_lidar(scan, window, T_body_lidar)
    err = np.linalg.norm(apply(sim.drive.pose(d.stamp - sim.start) @ T_body_lidar, d.xyz) - truth, axis=1)
    seam = d.times - d.stamp > 0.97 * sim.config.lidar.scan_period
    return float(np.median(err)), float(np.median(err[seam]))


def radar_errors(sim: Simulation, k: int, window: Window, threshold: float = 0.0):
    """(all, seam) median errors (m) of the samples (brighter than ``threshold``) of radar sweep ``k``."""
    scan = sim.radar_scan(k)
    T_body_radar = sim.rig.T_base("radar")
    t_ref = float(scan.times.min())
    raw = radar_points(scan, threshold)
    flat = lambda xy: np.column_stack([xy, np.zeros(len(xy))])  # noqa: E731
    T_az = sim.drive.pose(scan.times - sim.start) @ T_body_radar  # one true pose per azimuth
    az = np.searchsorted(scan.times, raw.times)
    truth = np.einsum("nij,nj->ni", T_az[az, :2, :2], raw.xy) + T_az[az, :2, 3]
    pts = deskewed_radar_points(scan, window, T_body_radar, t_ref)
    keep = pts.intensity > threshold
    placed = apply(sim.drive.pose(t_ref - sim.start) @ T_body_radar, flat(pts.xy[keep]))[:, :2]
    err = np.linalg.norm(placed - truth, axis=1)  # both list the samples azimuth by azimuth, bin by bin
    seam = raw.times - t_ref > 0.97 * sim.config.radar.scan_period
    return float(np.median(err)), float(np.median(err[seam]))


def deskew_errors(sim: Simulation, mode: str, lidar_scans, radar_scans) -> tuple[DeskewErrors, DeskewErrors]:
    """(before, after) errors of deskewing with the trajectory of ``mode`` (see :data:`MODE_INPUTS`)."""
    imu, odom = MODE_INPUTS[mode]
    shared = None if odom == "lost" else estimator_for(sim, imu, odom)
    raw = Window(None, "none")
    out = {"before": [], "after": []}
    modes = set()
    scans = [("lidar", k) for k in lidar_scans] + [("radar", k) for k in radar_scans]
    for sensor, k in scans:
        if sensor == "lidar":
            t0 = sim.start + sim.lidar_start(k)
            t1 = t0 + sim.config.lidar.scan_period
        else:
            t1 = sim.start + (k + 1) * sim.config.radar.scan_period
            t0 = t1 - sim.config.radar.scan_period
        est = shared or estimator_for(sim, imu, True, odom_until=t0 - sim.start - LOST_BEFORE)
        w = est.window(t0, t1)
        modes.add(w.mode)
        errors = lidar_errors if sensor == "lidar" else radar_errors
        out["before"].append((sensor, errors(sim, k, raw)))
        out["after"].append((sensor, errors(sim, k, w)))
    result = []
    for key in ("before", "after"):
        lid = np.array([e for s, e in out[key] if s == "lidar"])
        rad = np.array([e for s, e in out[key] if s == "radar"])
        result.append(DeskewErrors(*np.median(lid, 0), *np.median(rad, 0), modes))
    return result[0], result[1]

"""Deskewing, eq. (1) of the paper: every point moved into its sensor's frame at one reference time.

A spinning sensor takes each point (LiDAR) or azimuth (radar) at its own time ``t_j`` from where
the vehicle was then. With the body trajectory ``T_odom_body(t)`` (a :class:`~.trajectory.Window`)
and the sensor's mounting ``T_body_sensor``, the sensor's pose is ``T_j = T_odom_body(t_j)
T_body_sensor``, and a point ``p_j`` seen at ``t_j`` lies at

    p_D = T_i^-1 T_j p_j                                                   (1)

in the sensor frame at the reference time ``t_i`` (the paper: the sweep's start; for a pair, one
common time for both sensors, so that ``t_max`` stops limiting accuracy). The radar's mounting is
the LiDAR's composed with the current T_lidar_radar estimate (:func:`radar_mount`): the lever arm
only matters through the rotation during a sweep (an error e m in the estimate moves a point by
about e * yaw rate * sweep time), so deskewing with the running estimate converges with it.
"""
from __future__ import annotations

import numpy as np

from .bev import BevGrid
from .lidar import finite_points, LidarBevStyle, LidarScan, scan_bev
from .linalg import matmul
from .radar import bins_in_grid, RadarPoints, RadarScan
from .trajectory import Window
from .transforms import matrix_from_planar

#: s: point times are grouped into bins this wide and each bin moved by the motion at its centre
TIME_RESOLUTION = 1e-4


def radar_mount(T_body_lidar: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """T_body_radar from the LiDAR's mounting and T_lidar_radar = (x, y, yaw) (radar at the LiDAR's height)."""
    return matmul(np.asarray(T_body_lidar, float), matrix_from_planar(x, y, yaw))


def deskew_points(xyz: np.ndarray, times: np.ndarray, window: Window, T_body_sensor: np.ndarray, t_ref: float,
                  resolution: float = TIME_RESOLUTION) -> np.ndarray:
    """Eq. (1) for points ``xyz`` (N, 3) of the sensor frame taken at ``times`` (N,) s.

    Times are grouped into ``resolution``-s bins (at 15 m/s, 0.1 ms is 1.5 mm), the trajectory is
    evaluated once per bin, and each point is moved by its bin's transform: no loop per point.
    """
    xyz = np.asarray(xyz, float)
    if window.spline is None or len(xyz) == 0:
        return xyz.copy()
    times = np.asarray(times, float)
    t0 = float(times.min())
    bins = np.floor((times - t0) / resolution).astype(np.int64)
    used, inverse_idx = np.unique(bins, return_inverse=True) if bins.max() > 65536 else (None, None)
    if used is None:
        centres = t0 + (np.arange(int(bins.max()) + 1) + 0.5) * resolution
        M = window.motion(T_body_sensor, t_ref, centres)
        idx = bins
    else:  # a long span: evaluate only the bins that hold points
        M = window.motion(T_body_sensor, t_ref, t0 + (used + 0.5) * resolution)
        idx = inverse_idx
    out = M[idx, :3, 3]  # per point, component by component: no (N, 3, 3) gather
    for i in range(3):
        for j in range(3):
            out[:, i] += M[idx, i, j] * xyz[:, j]
    return out


def deskew_lidar(scan: LidarScan, window: Window, T_body_lidar: np.ndarray, t_ref: float | None = None,
                 resolution: float = TIME_RESOLUTION) -> LidarScan:
    """The scan with every point in the LiDAR frame at ``t_ref`` (default: the first point's time);
    non-finite points are dropped. The returned scan's stamp is ``t_ref``."""
    ok = finite_points(scan.xyz, scan.times)
    if not ok.all():
        scan = scan.select(ok)
    times = scan.times
    t_ref = float(times.min()) if t_ref is None and len(times) else (scan.stamp if t_ref is None else t_ref)
    return LidarScan(deskew_points(scan.xyz, times, window, T_body_lidar, t_ref, resolution), scan.intensity,
                     times, t_ref, scan.frame_id)


#: m: before deskewing, a LiDAR point further than this (plus BEV_TILT of its horizontal range)
#: outside the BEV's height band, or this much beyond the grid's reach (BEV_REACH), cannot land in
#: the BEV after it (a sweep moves a point by v T, 1 m at 10 m/s, and tilts it by the pitch or
#: roll turned meanwhile): :func:`deskewed_lidar_bev` does not move it. The ground near the
#: sensor is most of a cloud: 41 % of a simulated OS1-64 turn is left out.
BEV_MARGIN, BEV_TILT, BEV_REACH = 0.3, 0.02, 5.0


def deskewed_lidar_bev(scan: LidarScan, window: Window, T_body_lidar: np.ndarray, grid: BevGrid,
                       style: LidarBevStyle, t_ref: float, resolution: float = TIME_RESOLUTION) -> np.ndarray:
    """The LiDAR BEV (:func:`.lidar.lidar_bev`) of the scan deskewed to ``t_ref`` (:func:`deskew_lidar`),
    deskewing only the points that can land in it (see BEV_MARGIN)."""
    xyz = scan.xyz
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    margin = BEV_MARGIN + BEV_TILT * r
    reach = grid.max_radius + BEV_REACH if style.max_range <= 0 else min(style.max_range, grid.max_radius) + BEV_REACH
    near = (xyz[:, 2] > style.z_min - margin) & (xyz[:, 2] <= style.z_max + margin) & (r <= reach) \
        & (r >= style.min_range - BEV_REACH)
    deskewed = deskew_lidar(scan.select(near), window, T_body_lidar, t_ref=t_ref, resolution=resolution)
    return scan_bev(deskewed, grid, style)


def _radar_samples(scan: RadarScan, window: Window, T_body_radar: np.ndarray, t_ref: float, n_bins: int):
    """Deskewed x, y (float32, m, radar frame at ``t_ref``), values and azimuth index of the
    non-zero samples among the first ``n_bins`` bins: one rigid 2D motion per azimuth."""
    M = window.motion(T_body_radar, t_ref, scan.times)  # (A, 4, 4), one per azimuth
    c, s = np.cos(scan.azimuths), np.sin(scan.azimuths)
    ax = (M[:, 0, 0] * c + M[:, 0, 1] * s).astype(np.float32)[:, None]  # x' = ax r + tx
    ay = (M[:, 1, 0] * c + M[:, 1, 1] * s).astype(np.float32)[:, None]
    tx, ty = M[:, 0, 3].astype(np.float32)[:, None], M[:, 1, 3].astype(np.float32)[:, None]
    polar = scan.intensity[:, :n_bins]
    keep = polar > 0
    ranges = (scan.range_offset + (np.arange(n_bins) + 0.5) * scan.range_resolution).astype(np.float32)
    x = (ax * ranges + tx)[keep]
    y = (ay * ranges + ty)[keep]
    return x, y, polar[keep], keep


def deskewed_radar_points(scan: RadarScan, window: Window, T_body_radar: np.ndarray, t_ref: float | None = None,
                          grid: BevGrid | None = None) -> RadarPoints:
    """Radar samples as 2D points in the radar frame at ``t_ref`` (default: the first azimuth's time).

    Polar -> points with per-azimuth times -> eq. (1) (paper §3.2.3); each azimuth moves by the
    one rigid motion of its time. With a ``grid`` only the bins that can land in it are used.
    Zero samples are dropped.
    """
    t_ref = float(scan.times.min()) if t_ref is None else float(t_ref)
    n_bins = scan.intensity.shape[1] if grid is None else bins_in_grid(scan, grid)
    x, y, values, keep = _radar_samples(scan, window, T_body_radar, t_ref, n_bins)
    az_idx = np.nonzero(keep)[0]
    return RadarPoints(np.column_stack([x, y]).astype(np.float64), scan.times[az_idx], values, t_ref, scan.frame_id)


def deskew_radar_bev(scan: RadarScan, window: Window, T_body_radar: np.ndarray, grid: BevGrid,
                     t_ref: float | None = None) -> np.ndarray:
    """The deskewed radar BEV (forward propagation, max per cell) in the radar frame at ``t_ref``:
    every sample goes, deskewed, to the cell holding it; a cell keeps its brightest.

    Each azimuth's rigid motion is folded into its pixel coordinates (row, column = a + b * range,
    float32), and samples off the grid land on a one-pixel border that is cut off, so no sample
    is gathered: zeros cost nothing in a maximum.
    """
    t_ref = float(scan.times.min()) if t_ref is None else float(t_ref)
    n_bins = bins_in_grid(scan, grid)
    M = window.motion(T_body_radar, t_ref, scan.times)  # (A, 4, 4), one per azimuth
    c, s = np.cos(scan.azimuths), np.sin(scan.azimuths)
    inv = 1.0 / grid.resolution
    ranges = (scan.range_offset + (np.arange(n_bins) + 0.5) * scan.range_resolution).astype(np.float32)
    rows, cols = grid.rows + 2, grid.cols + 2  # the grid with a border; pixel (r, c) is (r + 1, c + 1)

    def pixel(k: int, top: float, size: int) -> np.ndarray:
        """Row (k = 0, from x) or column (k = 1, from y) of every sample in the bordered grid."""
        a = ((top - M[:, k, 3]) * inv + 1.0).astype(np.float32)[:, None]  # (top - x) / res + 1
        b = (-(M[:, k, 0] * c + M[:, k, 1] * s) * inv).astype(np.float32)[:, None]
        f = b * ranges
        f += a
        np.clip(f, 0, size - 1, out=f)  # off the grid: onto the border
        return f.astype(np.int32)

    index = pixel(0, grid.x_top, rows)
    index *= cols
    index += pixel(1, grid.y_left, cols)
    out = np.zeros(rows * cols, np.float32)
    np.maximum.at(out, index.ravel(), scan.intensity[:, :n_bins].ravel())
    return out.reshape(rows, cols)[1:-1, 1:-1].copy()

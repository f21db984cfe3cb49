"""A small static 2.5D scene (walls and poles) and ray-cast radar and LiDAR scans of it.

The embedded default that ``make demo`` runs on and the analytic fixture of the tests: the
geometry is known exactly, so a scan's BEV can be checked against the world. Sensors sit at
the origin of the scene frame (REP 103), the vehicle standing still.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..lidar import LidarScan
from ..radar import RadarLayout, RadarScan, sweep_times


@dataclass
class Scene:
    """walls: (S, 2, 2) segment end points (m) with heights (S,) m; poles: (P, 2) centres, radii (P,)."""

    walls: np.ndarray
    wall_heights: np.ndarray
    poles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pole_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))


def demo_scene() -> Scene:
    """A street corner: building fronts on both sides, a crossing street, poles and a parked car."""
    walls = np.array([
        [[-60, 12], [8, 12]], [[8, 12], [8, 40]], [[22, 12], [22, 45]], [[22, 12], [70, 12]],
        [[-60, -10], [30, -10]], [[30, -10], [30, -35]], [[45, -10], [45, -50]], [[45, -10], [70, -10]],
        [[-25, -4], [-21, -4]], [[-21, -4], [-21, -6]], [[-25, -6], [-21, -6]],  # a parked car
        [[50, 30], [60, 40]],
    ], dtype=float)
    heights = np.array([15, 15, 20, 20, 10, 10, 12, 12, 1.5, 1.5, 1.5, 6.0])
    poles = np.array([[10, 8], [25, 8], [40, 8], [-15, 8], [-35, -7], [15, -7], [55, 5]], dtype=float)
    return Scene(walls, heights, poles, np.full(len(poles), 0.25))


def ray_hits(scene: Scene, directions: np.ndarray):
    """Horizontal distance (m) to the first wall and the first pole along unit ``directions`` (N, 2).

    Returns (wall_t, wall_index, pole_t), inf where nothing is hit.
    """
    d = directions[:, None, :]
    p, e = scene.walls[None, :, 0, :], (scene.walls[:, 1, :] - scene.walls[:, 0, :])[None]
    cross = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
    denom = cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(p, e) / denom
        s = cross(p, d) / denom
    t = np.where((np.abs(denom) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1), t, np.inf)
    wall_idx = np.argmin(t, axis=1) if t.shape[1] else np.zeros(len(directions), int)
    wall_t = t[np.arange(len(directions)), wall_idx] if t.shape[1] else np.full(len(directions), np.inf)
    if len(scene.poles):
        proj = np.einsum("nk,pk->np", directions, scene.poles)
        disc = proj ** 2 - (scene.poles ** 2).sum(1)[None] + scene.pole_radii[None] ** 2
        with np.errstate(invalid="ignore"):
            tp = np.where((disc >= 0) & (proj > 0), proj - np.sqrt(np.maximum(disc, 0)), np.inf)
        pole_t = tp.min(axis=1)
    else:
        pole_t = np.full(len(directions), np.inf)
    return wall_t, wall_idx, pole_t


def radar_scan(scene: Scene, layout: RadarLayout = RadarLayout(), n_azimuths: int = 400,
               n_bins: int = 3360, stamp: float = 0.0, seed: int = 0) -> RadarScan:
    """A radar sweep of ``scene``: a return per wall and pole hit, range blur, speckle floor."""
    rng = np.random.default_rng(seed)
    k = np.arange(n_azimuths)
    az = layout.azimuth_offset + layout.direction_sign * 2 * np.pi * k / n_azimuths
    wall_t, _, pole_t = ray_hits(scene, np.stack([np.cos(az), np.sin(az)], 1))
    ranges = layout.range_offset + (np.arange(n_bins) + 0.5) * layout.range_resolution
    sigma = 2.0 * layout.range_resolution
    power = np.zeros((n_azimuths, n_bins))
    for t, gain in ((wall_t, 0.9), (pole_t, 0.7), (wall_t + 1.5, 0.3)):  # 0.3: behind-the-wall echo
        finite = np.isfinite(t)[:, None]
        power += np.where(finite, gain * np.exp(-0.5 * ((ranges[None] - np.where(finite, t[:, None], 0)) / sigma) ** 2), 0)
    floor = 0.08 * rng.exponential(1.0, power.shape) * np.exp(-ranges / 80.0)[None]
    intensity = np.clip(power + floor, 0, 1).astype(np.float32)
    intensity = np.round(intensity * 255) / 255  # an 8-bit sensor
    times = sweep_times(n_azimuths, layout.scan_period, stamp, layout.stamp)
    return RadarScan(intensity.astype(np.float32), az, times, layout.range_resolution,
                     layout.range_offset, stamp)


def lidar_scan(scene: Scene, height: float = 1.8, beams: int = 64, columns: int = 1024,
               fov_deg: float = 33.2, max_range: float = 120.0, stamp: float = 0.0,
               scan_period: float = 0.1) -> LidarScan:
    """An OS1-64-like scan of ``scene`` from ``height`` m above the ground, points in the LiDAR frame."""
    elev = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, beams))
    col = np.arange(columns)
    azim = np.pi - 2 * np.pi * col / columns  # from the back, clockwise (an Ouster): lidar.SpinModel()
    wall_t, wall_idx, pole_t = ray_hits(scene, np.stack([np.cos(azim), np.sin(azim)], 1))
    tan = np.tan(elev)[:, None]
    z_wall = height + wall_t[None] * tan
    hit_wall = np.isfinite(wall_t)[None] & (z_wall >= 0) & (z_wall <= scene.wall_heights[wall_idx][None])
    z_pole = height + pole_t[None] * tan
    hit_pole = np.isfinite(pole_t)[None] & (z_pole >= 0) & (z_pole <= 8.0)
    with np.errstate(divide="ignore"):
        ground_t = np.where(tan < 0, -height / tan, np.inf) * np.ones((1, columns))
    t = np.full((beams, columns), np.inf)
    t = np.where(hit_wall, np.minimum(t, wall_t[None]), t)
    t = np.where(hit_pole, np.minimum(t, pole_t[None]), t)
    t = np.minimum(t, ground_t)
    valid = t <= max_range
    b_idx, c_idx = np.nonzero(valid)
    r = t[b_idx, c_idx]
    xyz = np.stack([r * np.cos(azim[c_idx]), r * np.sin(azim[c_idx]), r * tan[b_idx, 0]], 1)
    times = stamp + scan_period * c_idx / columns
    return LidarScan(xyz, np.full(len(r), 0.5, np.float32), times, stamp, "lidar")

"""The registration's response to a bias of the radar's ranges: analytic cases, and MI itself."""
import cv2
import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.range_bias import range_bias_sensitivity
from radar_lidar_calib.register import mi_register

GRID = BevGrid(300, 300, 0.5)


def _image(points: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(GRID.image_from_points(points, reduce="max"), (0, 0), 0.7)


def _wall(y: float, half_length: float = 70.0) -> np.ndarray:
    x = np.linspace(-half_length, half_length, int(40 * half_length))
    return np.c_[x, np.full_like(x, y)]


def test_a_wall_on_one_side_takes_the_radial_shift_across_the_track():
    """A straight wall d = 7.2 m to the left, 70 m each way: a radial shift of 1 m moves its cell at x
    by d / r across it, so the least-squares translation is the mean of d / r over the wall,
    (d / L) asinh(L / d); nothing along it, no yaw. Walls on both sides, and a ring around the
    sensor (a change of scale), cancel; an empty image has no structure to move."""
    left = range_bias_sensitivity(_image(_wall(7.2)), GRID)
    assert left[1] == pytest.approx(7.2 / 70 * np.arcsinh(70 / 7.2), rel=0.03)
    assert abs(left[0]) < 0.01 and abs(left[2]) < 1e-3
    right = range_bias_sensitivity(_image(_wall(-7.2)), GRID)
    assert right[1] == pytest.approx(-left[1], rel=0.02)
    assert np.all(np.abs(range_bias_sensitivity(_image(np.vstack([_wall(7.2), _wall(-7.2)])), GRID)) < 1e-3)
    a = np.linspace(0, 2 * np.pi, 4000)
    assert np.all(np.abs(range_bias_sensitivity(_image(np.c_[20 * np.cos(a), 20 * np.sin(a)]), GRID)) < 1e-3)
    assert np.array_equal(range_bias_sensitivity(np.zeros((300, 300), np.float32), GRID), np.zeros(3))


def test_mi_moves_as_the_sensitivity_says_when_the_radar_reads_long():
    """The radar image is the LiDAR one with every point drawn 0.3 m farther out. Structure on one
    side (a wall and poles beyond it): MI's translation moves against the sensitivity, by 0.3 to 2
    times 0.3 m x its across-track value (measured: 0.66-0.72). Walls on both sides: under half of what
    the one-sided sensitivity gives (measured: 0.05 m either way against 0.15; the walls' points rounded
    to 0.5 m cells leave MI a plateau that wide)."""
    rng = np.random.default_rng(3)
    poles = np.c_[rng.uniform(-60, 60, 30), np.full(30, 12.0)]
    one_sided = np.vstack([_wall(7.2, 15.0), np.repeat(poles, 30, 0) + rng.normal(0, 0.3, (900, 2))])
    two_sided = np.vstack([_wall(7.2), _wall(-7.2)])
    rho = 0.3
    moved = {}
    for name, points in (("one", one_sided), ("two", two_sided)):
        lidar = _image(points)
        radar = _image(points * (1 + rho / np.hypot(*points.T))[:, None])
        reg = mi_register(radar, lidar, GRID, start=(0.0, 0.0, 0.0), window=(1.5, 1.5, np.radians(2)))
        moved[name] = (reg.y, range_bias_sensitivity(lidar, GRID)[1])
    y, s = moved["one"]
    assert s > 0.4 and 0.3 < -y / (rho * s) < 2.0, moved
    assert abs(moved["two"][1]) < 1e-3 and abs(moved["two"][0]) < 0.5 * rho * s, moved  # the rounding to cells

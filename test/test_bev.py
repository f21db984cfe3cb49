import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid, to_uint8


def test_default_grid_is_150m_with_sensor_at_centre():
    g = BevGrid()
    assert g.shape == (300, 300) and g.x_top == 75.0 and g.y_left == 75.0
    # just ahead-left of the sensor: the pixel above-left of the centre corner
    assert g.flat_index(np.array([[0.1, 0.1]]))[0] == 149 * 300 + 149
    # just behind-right: below-right of the centre
    assert g.flat_index(np.array([[-0.1, -0.1]]))[0] == 150 * 300 + 150


def test_axes_follow_the_contract():
    g = BevGrid(100, 80, 1.0)
    idx = g.flat_index(np.array([[49.5, 0.5], [-49.5, 0.5], [0.5, 39.5], [0.5, -39.5], [60.0, 0.0]]))
    rows, cols = idx[:4] // 80, idx[:4] % 80
    assert rows[0] == 0 and rows[1] == 99  # +x is up the image
    assert cols[2] == 0 and cols[3] == 79  # +y is to the left
    assert idx[4] == -1  # outside


def test_cell_centres_map_back_to_their_pixel():
    g = BevGrid(40, 30, 0.7)
    centres = g.cell_centres().reshape(-1, 2)
    assert np.array_equal(g.flat_index(centres), np.arange(40 * 30))


def test_opencv_affine_matches_pixel_coords():
    g = BevGrid(64, 48, 0.3)
    xy = np.random.default_rng(0).uniform(-5, 5, (20, 2))
    uv = (g.pixel_from_metric() @ np.c_[xy, np.ones(20)].T).T
    row, col = g.pixel_coords(xy)
    np.testing.assert_allclose(uv[:, 0], col - 0.5)
    np.testing.assert_allclose(uv[:, 1], row - 0.5)


@pytest.mark.parametrize("reduce,expected", [("max", 5.0), ("sum", 8.0), ("count", 3.0), ("mean", 8 / 3)])
def test_reductions_in_one_cell(reduce, expected):
    g = BevGrid(10, 10, 1.0)
    xy = np.array([[0.2, 0.2], [0.3, 0.4], [0.9, 0.1], [3.5, 3.5]])
    img = g.image_from_points(xy, np.array([1.0, 5.0, 2.0, 7.0]), reduce=reduce)
    assert img[4, 4] == pytest.approx(expected)
    assert img[1, 1] == pytest.approx({"count": 1.0, "mean": 7.0}.get(reduce, 7.0))
    assert np.count_nonzero(img) == 2


def test_to_uint8_scales_full_scale_to_255():
    assert to_uint8(np.array([0.0, 0.5, 1.0, 2.0]), 1.0).tolist() == [0, 128, 255, 255]

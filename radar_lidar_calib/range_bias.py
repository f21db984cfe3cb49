"""How a pair's registration moves when the radar's ranges are biased (long or short).

A spinning radar draws a structure where its echo comes from, and that is not always where the
LiDAR sees it. Forward propagation draws slant range as ground range: an object lower than the
radar (a guard rail, a kerb, a car's body) at ground distance ``d`` and ``dz`` below it is drawn
about ``dz^2 / (2 d)`` farther out (15 cm for a rail 1.4 m below a radar 7 m away). A beam wide in
azimuth returns first from the nearest part of a surface seen obliquely, which draws that surface
nearer (a rail 7.2 m to the side, 14 m away along the beam, by about 0.4 m at a 2 deg beam). Where
structure surrounds the vehicle these radial shifts cancel in the translation; where it lies on
one side only (a rail along a country road, a row of parked cars) the translation across it takes
them, and averaging more pairs of the same road does not remove them.

:func:`range_bias_sensitivity` is that shift for one pair: the least-squares response of
T_lidar_radar = (x, y, yaw) to every structure of the LiDAR BEV moved 1 m radially outward from the
sensor (m, m, rad per m): the registration moves by it per metre the radar reads short, by minus
it per metre long. About
0 in a street with buildings on both sides, 0.3 beside one long straight wall, 0.4-0.75 on the
simulator's one-sided drives. The statistics turn its mean into a standard error that no number of
pairs narrows (:func:`~.statistics.covariance`).
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from .bev import BevGrid
from .linalg import frobenius, gram, inverse, matmul

#: m: structure nearer than this to the sensor is left out (its direction is ill defined)
MIN_RADIUS = 3.0
#: px: the LiDAR BEV is smoothed by this Gaussian before its gradient is taken
SMOOTHING = 1.0


@lru_cache(maxsize=8)
def _directions(grid: BevGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flattened: each cell centre's x, y (m, the sensor's frame), its unit radial direction, and
    whether it lies beyond MIN_RADIUS."""
    x, y = grid.cell_centres().reshape(-1, 2).T
    r = np.hypot(x, y)
    far = r > MIN_RADIUS
    inv = np.where(far, 1.0 / np.maximum(r, 1e-9), 0.0)
    return x, y, x * inv, y * inv, far


def range_bias_sensitivity(lidar_bev: np.ndarray, grid: BevGrid) -> np.ndarray:
    """(3,) how far the registration moves (m, m, rad) per metre the radar reads short, from the LiDAR
    BEV's structure (its gradients, smoothed by SMOOTHING px) beyond MIN_RADIUS; zeros for an image
    without structure. Gauss-Newton on the image: each cell's gradient ``g`` gives the pose
    Jacobian ``J = (g_x, g_y, g x p)`` and the radial shift's image change ``g . u``; the answer is
    ``(sum J J^T)^-1 sum J (g . u)``."""
    img = cv2.GaussianBlur(np.asarray(lidar_bev, np.float32), (0, 0), SMOOTHING)
    scale = 1.0 / (8.0 * grid.resolution)  # Sobel's 3 x 3 weights sum to 8 (per px), then per m
    gx = (-scale * cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)).ravel()  # rows grow against x
    gy = (-scale * cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)).ravel()  # columns grow against y
    x, y, ux, uy, far = _directions(grid)
    k = np.flatnonzero(far & ((gx != 0) | (gy != 0)))  # the cells with structure: a few % of the image
    gx, gy, x, y = gx[k].astype(np.float64), gy[k].astype(np.float64), x[k], y[k]
    J = np.stack([gx, gy, gy * x - gx * y], axis=1)
    H = gram(J, J)
    if not len(k) or not np.isfinite(H).all():
        return np.zeros(3)
    H_inv = inverse(H)
    if not np.isfinite(H_inv).all() or frobenius(H) * frobenius(H_inv) > 1e12:  # no structure to tell it
        return np.zeros(3)
    return matmul(H_inv, gram(J, (gx * ux[k] + gy * uy[k])[:, None]))[:, 0]

"""Bird's-eye-view (BEV) grid: metric sensor-frame points to image pixels and back.

Convention (ARCHITECTURE.md, contract): row 0 is the far forward edge (+x up the image),
column 0 the far left edge (+y to the left), the sensor at the centre of the image. A pixel
``(r, c)`` covers ``x in (x_top - (r + 1) * res, x_top - r * res]`` and
``y in (y_left - (c + 1) * res, y_left - c * res]`` with ``x_top = rows * res / 2`` and
``y_left = cols * res / 2``: for the default 300 x 300 px at 0.5 m/px the sensor sits on the
corner shared by pixels (149, 149) and (150, 150), and the image spans +-75 m.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: How several points that land on one cell are combined; see :meth:`BevGrid.image_from_points`.
REDUCTIONS = ("max", "sum", "count", "mean")


@dataclass(frozen=True)
class BevGrid:
    """A square or rectangular BEV raster in a sensor frame (metres, REP 103)."""

    rows: int = 300
    cols: int = 300
    resolution: float = 0.5  # metres per pixel

    def __post_init__(self):
        if self.rows <= 0 or self.cols <= 0:
            raise ValueError(f"bev size must be positive, got {self.rows} x {self.cols}")
        if not self.resolution > 0:
            raise ValueError(f"bev.resolution must be > 0 m/px, got {self.resolution}")

    @classmethod
    def from_params(cls, params: dict) -> "BevGrid":
        """Grid from the flat parameters ``bev.size`` (px, int or [rows, cols]) and ``bev.resolution``."""
        size = params.get("bev.size", 300)
        rows, cols = (size, size) if np.isscalar(size) else (size[0], size[1])
        return cls(int(rows), int(cols), float(params.get("bev.resolution", 0.5)))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def x_top(self) -> float:
        """x (m) of the top image edge."""
        return self.rows * self.resolution / 2.0

    @property
    def y_left(self) -> float:
        """y (m) of the left image edge."""
        return self.cols * self.resolution / 2.0

    @property
    def max_radius(self) -> float:
        """Distance (m) from the sensor to the farthest image corner."""
        return float(np.hypot(self.x_top, self.y_left))

    def pixel_coords(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (row, col) of metric points ``xy`` (N x 2, m); pixel centres at ``i + 0.5``."""
        xy = np.asarray(xy)
        row = (self.x_top - xy[..., 0]) / self.resolution
        col = (self.y_left - xy[..., 1]) / self.resolution
        return row, col

    def flat_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index ``r * cols + c`` of each point (int64), -1 for points outside the grid."""
        xy = np.asarray(xy)
        return self.flat_index_xy(xy[..., 0], xy[..., 1])

    def flat_index_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`flat_index` of separate x and y arrays (m), any shape; in place, no stacking."""
        row = np.subtract(self.x_top, x, dtype=np.float64)
        row /= self.resolution
        np.floor(row, out=row)
        col = np.subtract(self.y_left, y, dtype=np.float64)
        col /= self.resolution
        np.floor(col, out=col)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        row *= self.cols
        row += col
        return np.where(inside, row, -1).astype(np.int64)

    def cell_centres(self) -> np.ndarray:
        """Metric (x, y) of every pixel centre, shape (rows, cols, 2), m."""
        x = self.x_top - (np.arange(self.rows) + 0.5) * self.resolution
        y = self.y_left - (np.arange(self.cols) + 0.5) * self.resolution
        return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)

    def pixel_from_metric(self) -> np.ndarray:
        """2 x 3 affine A with ``[u, v] = A @ [x, y, 1]`` in OpenCV pixel coordinates.

        OpenCV puts pixel centres on integers: ``u`` (column) = ``(y_left - y) / res - 0.5``,
        ``v`` (row) = ``(x_top - x) / res - 0.5``. Use it to build warps with cv2.warpAffine.
        """
        s = 1.0 / self.resolution
        return np.array([[0.0, -s, self.y_left * s - 0.5], [-s, 0.0, self.x_top * s - 0.5]])

    def image_from_points(
        self,
        xy: np.ndarray,
        values: np.ndarray | None = None,
        reduce: str = "max",
        dtype=np.float32,
    ) -> np.ndarray:
        """Rasterise points ``xy`` (N x 2, m, this grid's frame) into a (rows, cols) image.

        ``values`` (N,) are the per-point values (1 when omitted). ``reduce`` combines the
        values of points that share a cell: ``max`` (radar forward propagation: keeps the
        strongest return, so a bright target is not diluted by the noise floor of the
        samples around it), ``sum``, ``count`` (number of points) or ``mean``. Empty cells
        are 0. Points outside the grid are dropped.
        """
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
        idx = self.flat_index(xy)
        keep = idx >= 0
        idx = idx[keep]
        n = self.rows * self.cols
        if reduce == "count" or (values is None and reduce == "sum"):
            return np.bincount(idx, minlength=n).reshape(self.shape).astype(dtype)
        vals = np.ones(idx.shape, dtype=np.float64) if values is None else np.asarray(values)[keep]
        if reduce == "max":
            return max_per_cell(idx, vals, n).reshape(self.shape).astype(dtype, copy=False)
        total = np.bincount(idx, weights=vals, minlength=n)
        if reduce == "mean":
            count = np.bincount(idx, minlength=n)
            total = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
        return total.reshape(self.shape).astype(dtype)


def max_per_cell(idx: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Largest value per cell for flat cell indices ``idx`` in [0, n); empty cells get 0.

    Values are assumed >= 0 (intensities, counts), so 0 is the neutral element.
    """
    out = np.zeros(n, dtype=np.result_type(values.dtype, np.float32))
    np.maximum.at(out, idx, values)
    return out


def to_uint8(image: np.ndarray, full_scale: float | None = None) -> np.ndarray:
    """An image scaled to 8 bits for PNG files: ``full_scale`` (default: the image max) maps to 255."""
    image = np.asarray(image, dtype=np.float32)
    scale = float(image.max()) if full_scale is None else float(full_scale)
    if scale <= 0:
        return np.zeros(image.shape, np.uint8)
    return np.clip(image * (255.0 / scale), 0, 255).round().astype(np.uint8)

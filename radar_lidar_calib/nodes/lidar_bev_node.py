"""lidar_bev_node: ``sensor_msgs/PointCloud2`` (``/lidar/points``) -> the LiDAR BEV deskewed to the
cloud's stamp (``lidar/bev``, 32FC1), along trajectory_node's poses."""
from __future__ import annotations

import numpy as np

from .bev_base import BevNode
from .common import main_for
from ..deskew import deskewed_lidar_bev
from ..lidar import LidarBevStyle, scan_bev
from ..pair_rate import lidar_wanted, STAMP_JITTER
from ..transforms import matrix_from_xyzrpy


class LidarBevNode(BevNode):
    sensor, in_topic, frame_param = "lidar", "/lidar/points", "lidar_frame"

    def __init__(self, **kwargs):
        super().__init__("lidar_bev_node", **kwargs)
        self.style = LidarBevStyle.from_params(self.params)
        self.T_body_lidar = matrix_from_xyzrpy(self.params["lidar.mount"])
        # s: how far from the first radar scan of a pair period a cloud may be and still pair with it
        # (the pairing compares header stamps), with room for the stamps' jitter
        self.margin = float(self.params["pairing.t_max"]) + STAMP_JITTER

    def wanted(self, stamp: float) -> bool:
        """A cloud near the first radar scan of a pair period (the radar's stamps are not known here)."""
        return lidar_wanted(stamp, self.pair_period, float(self.params["radar.scan_period"]), self.margin)

    def span(self, scan):
        t = scan.times[np.isfinite(scan.times)]
        return (float(t.min()), float(t.max())) if len(t) else (scan.stamp, scan.stamp)

    def bev(self, scan, window):
        if window.spline is None:
            return scan_bev(scan, self.grid, self.style), False
        res = float(self.params["deskew.time_resolution"])
        return deskewed_lidar_bev(scan, window, self.T_body_lidar, self.grid, self.style, scan.stamp, res), True


def main(argv=None) -> int:
    return main_for(LidarBevNode, argv, "lidar_bev_node")

"""radar_bev_node: radar polar ``sensor_msgs/Image`` (``/radar/polar``) -> the radar BEV deskewed to
the scan's stamp (``radar/bev``, 32FC1), along trajectory_node's poses.

Deskewing the radar needs its mounting, which is what is being calibrated: the node takes it
from the latched ``/radar_lidar_calibration/radar_mount`` (T_lidar_radar: the bootstrap's, then
the running estimate) with ``lidar.mount``, or from ``calibration.initial_guess``. Every scan goes
out as it is on ``radar/bev_raw``; once the mounting is known, deskewed on ``radar/bev`` too.
"""
from __future__ import annotations

import numpy as np

from ..deskew import deskew_radar_bev, radar_mount
from ..messages import image_message
from ..radar import polar_to_bev
from ..transforms import matrix_from_xyzrpy, planar
from .bev_base import BevNode
from .common import latched_qos, main_for


class RadarBevNode(BevNode):
    sensor, in_topic, in_type, frame_param = "radar", "/radar/polar", "sensor_msgs/msg/Image", "radar_frame"

    def __init__(self, **kwargs):
        super().__init__("radar_bev_node", **kwargs)
        self.T_body_lidar = matrix_from_xyzrpy(self.params["lidar.mount"])
        guess = list(self.params["calibration.initial_guess"])
        self.estimate = tuple(guess) if len(guess) == 3 else None
        self.create_subscription(self.types.msg("geometry_msgs/msg/TransformStamped"),
                                 "/radar_lidar_calibration/radar_mount", self.on_extrinsic, latched_qos())
        self.pub_raw = self.create_publisher(self.types.Image, "radar/bev_raw", 10)

    def on_extrinsic(self, msg) -> None:
        from ..transforms import matrix_from_quaternion

        t, q = msg.transform.translation, msg.transform.rotation
        T = matrix_from_quaternion(np.array([q.x, q.y, q.z, q.w]), np.array([t.x, t.y, t.z]))
        self.estimate = tuple(float(v) for v in planar(T))

    def span(self, scan):
        return float(scan.times.min()), float(scan.times.max())

    def bev(self, scan, window):
        raw = polar_to_bev(scan, self.grid, str(self.params["bev.radar_propagation"]))
        self.pub_raw.publish(image_message(raw.astype(np.float32), scan.stamp, str(self.params["radar_frame"]),
                                           self.types))
        if window.spline is None or self.estimate is None:
            return None, False
        return deskew_radar_bev(scan, window, radar_mount(self.T_body_lidar, *self.estimate), self.grid,
                                t_ref=scan.stamp), True


def main(argv=None) -> int:
    return main_for(RadarBevNode, argv, "radar_bev_node")

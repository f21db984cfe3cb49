"""radar_bev_node: radar polar ``sensor_msgs/Image`` (``/radar/polar``; a CompressedImage when it is
remapped onto a topic ending in ``/compressed``) -> the radar BEV deskewed to the scan's stamp
(``radar/bev``, 32FC1), along trajectory_node's poses.

Deskewing the radar needs its mounting, which is what is being calibrated: the node takes it
from the latched ``/radar_lidar_calibration/radar_mount`` (T_lidar_radar: the bootstrap's, then
the running estimate) with ``lidar.mount``, or from ``calibration.initial_guess``. Every scan goes
out as it is on ``radar/bev_raw`` while that has a subscriber (the calibration node's bootstrap);
once the mounting is known, deskewed on ``radar/bev``.
The scans of the bootstrap (the last ``KEEP_SOURCES``) are held until the mounting comes, and
then go out deskewed as well, so that the calibration node can register them again. The
radar's time offset (latched ``/radar_lidar_calibration/time_offset``, s) moves its azimuth
times onto the trajectory's clock; the image is the radar at the data's true time, and keeps
the scan's stamp.
"""
from __future__ import annotations

from collections import deque
import dataclasses

import numpy as np

from .bev_base import BevNode
from .common import latched_qos, main_for
from ..deskew import deskew_radar_bev, radar_mount
from ..messages import image_message
from ..pair_rate import PairRate, PairRateConfig
from ..pipeline import KEEP_SOURCES
from ..radar import polar_to_bev
from ..transforms import matrix_from_xyzrpy, planar


class RadarBevNode(BevNode):
    sensor, in_topic, frame_param = "radar", "/radar/polar", "radar_frame"

    def __init__(self, **kwargs):
        super().__init__("radar_bev_node", **kwargs)
        self.T_body_lidar = matrix_from_xyzrpy(self.params["lidar.mount"])
        guess = list(self.params["calibration.initial_guess"])
        self.estimate = tuple(guess) if len(guess) == 3 else None
        self.time_offset = float(self.params["calibration.time_offset"])
        self.held: deque = deque(maxlen=KEEP_SOURCES)  # scans drawn before the mounting was known
        self.create_subscription(self.types.msg("geometry_msgs/msg/TransformStamped"),
                                 "/radar_lidar_calibration/radar_mount", self.on_extrinsic, latched_qos())
        self.create_subscription(self.types.msg("std_msgs/msg/Float64"), "/radar_lidar_calibration/time_offset",
                                 self.on_time_offset, latched_qos())
        self.pub_raw = self.create_publisher(self.types.Image, "radar/bev_raw", 10)
        self.counts["published_raw"] = 0
        self.rate = PairRate(PairRateConfig(0.0, 0.0))  # the calibration node's period (on_pair_period)

    def on_pair_period(self, msg) -> None:
        super().on_pair_period(msg)
        self.rate.config = PairRateConfig(self.pair_period, self.pair_period)

    def wanted(self, stamp: float) -> bool:
        """The first scan of each pair period: the one whose pair the calibration node registers."""
        return self.rate.wants(stamp)

    def on_extrinsic(self, msg) -> None:
        from ..transforms import matrix_from_quaternion

        t, q = msg.transform.translation, msg.transform.rotation
        T = matrix_from_quaternion(np.array([q.x, q.y, q.z, q.w]), np.array([t.x, t.y, t.z]))
        first = self.estimate is None
        self.estimate = tuple(float(v) for v in planar(T))
        if first:  # the bootstrap's scans, deskewed now, for the calibration node to register again
            held, self.held = list(self.held), deque(maxlen=KEEP_SOURCES)
            for scan in held:
                window = self.poses.window(*self.span(scan))
                if window.spline is not None:
                    self.publish_bev(scan, self.bev(scan, window, raw=False)[0])

    def on_time_offset(self, msg) -> None:
        value = float(msg.data)
        if np.isfinite(value):
            self.time_offset = value

    def span(self, scan):
        return float(scan.times.min()) - self.time_offset, float(scan.times.max()) - self.time_offset

    def bev(self, scan, window, raw: bool = True):
        if raw and self.pub_raw.get_subscription_count():  # the calibration node's bootstrap takes them
            image = polar_to_bev(scan, self.grid, str(self.params["bev.radar_propagation"]))
            self.pub_raw.publish(image_message(image.astype(np.float32), scan.stamp, str(self.params["radar_frame"]),
                                               self.types))
            self.counts["published_raw"] += 1
        if window.spline is None or self.estimate is None:
            if window.spline is not None:
                self.held.append(scan)
            return None, False
        shifted = dataclasses.replace(scan, times=scan.times - self.time_offset)
        return deskew_radar_bev(shifted, window, radar_mount(self.T_body_lidar, *self.estimate), self.grid,
                                t_ref=scan.stamp - self.time_offset), True


def main(argv=None) -> int:
    return main_for(RadarBevNode, argv, "radar_bev_node")

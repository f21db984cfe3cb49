"""A process whose second node is stopped while it is being made, as a SIGINT that comes while
calibration_stack makes its nodes: rclpy's handler shuts the context down, and the node's next
publisher fails on it. ``main_for`` must call that a clean stop (exit 0).

    stop_while_starting.py
"""
import sys

import rclpy
from rclpy.node import Node
from std_msgs.msg import String

from radar_lidar_calib.nodes.common import main_for


class Made(Node):
    def __init__(self):
        super().__init__("made_before_the_stop")


class Stopped(Node):
    def __init__(self):
        super().__init__("stopped_while_made")
        rclpy.try_shutdown()  # what rclpy's SIGINT handler does
        self.create_publisher(String, "~/anything", 10)  # fails: the context is gone


if __name__ == "__main__":
    sys.exit(main_for([Made, Stopped], [], "stop_while_starting"))

"""Counts the BEV nodes' and trajectory_node's messages until 5 s pass without one (or a timeout);
prints the counts as one JSON line."""
import json
import sys
import time

from nav_msgs.msg import Odometry
import rclpy
from sensor_msgs.msg import Image


def main():
    timeout = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    rclpy.init()
    node = rclpy.create_node("topic_counter")
    counts = {"/radar/bev": 0, "/lidar/bev": 0, "/trajectory": 0}
    last = [None]

    def counter(topic):
        def cb(msg):
            counts[topic] += 1
            last[0] = time.monotonic()
        return cb

    for topic, cls in (("/radar/bev", Image), ("/lidar/bev", Image), ("/trajectory", Odometry)):
        node.create_subscription(cls, topic, counter(topic), 100)
    end = time.monotonic() + timeout
    while time.monotonic() < end and not (last[0] is not None and time.monotonic() - last[0] > 5.0):
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(counts), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()

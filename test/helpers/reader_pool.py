"""What a subscription keeps resident after a burst: 30 images of 1 MB queue in its reader
history (published while it does not spin), then it takes them all. Prints JSON: the Fast DDS
profile file used (null: rmw's own defaults), the images taken and the resident MB kept.

    python reader_pool.py   (run by test_nodes.py, with the environment it chooses)
"""
import json
from pathlib import Path
import time

import numpy as np

from radar_lidar_calib.nodes.common import fastdds_profile, fixed_mmap_threshold, release_free_memory


def rss_mb() -> float:
    return next(int(line.split()[1]) for line in Path("/proc/self/status").read_text().splitlines()
                if line.startswith("VmRSS")) / 1024


def main() -> None:
    profile = fastdds_profile()  # as main_for does, before rclpy.init
    fixed_mmap_threshold()
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("reader_pool")
    taken = []
    qos = QoSProfile(depth=30, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Image, "/reader_pool/images", lambda m: taken.append(len(m.data)), qos)
    pub = node.create_publisher(Image, "/reader_pool/images", qos)
    msg = Image(height=1024, width=1024, encoding="mono8", step=1024, data=np.ones(1 << 20, np.uint8).tobytes())
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=2.0)
    release_free_memory()
    before = rss_mb()
    for _ in range(30):  # the subscription does not spin meanwhile: they wait in its history
        pub.publish(msg)
    end = time.monotonic() + 20
    while len(taken) < 31 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    release_free_memory()
    print(json.dumps({"profile": profile, "taken": len(taken), "kept_mb": rss_mb() - before}))
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()

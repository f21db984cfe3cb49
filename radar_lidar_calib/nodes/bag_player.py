"""bag_player: publish a ROS 1 or ROS 2 bag (read with rosbags) into the graph with its original
timing, for machines without rosbag2.

    bag_player BAG [--rate R] [--start S] [--loop] [--clock] [--topics T ...] [--wait-for-subscribers S]
               [--ros-args ...]

Messages go out at ``first log time + (t - first) / rate`` of wall time. ROS 2 bags' CDR bytes are
published as they are; ROS 1 messages are converted field by field into the ROS 2 types (the
ROS 1 header's ``seq`` has no ROS 2 field and is dropped). ``--clock`` publishes the bag time on
``/clock`` before each message (run the nodes with ``-p use_sim_time:=true``); ``--loop`` plays it
again, and the stamps jump back (the nodes reset cleanly). Topics are remappable with ``-r``.
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import re
import sys
import time

import numpy as np

from ..errors import DecodeError
from ..messages import rosbags_typestore


def rclpy_class(msgtype: str):
    """The rclpy class of ``pkg/msg/Name`` (or ROS 1's ``pkg/Name``)."""
    parts = msgtype.split("/")
    package, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{package}.msg"), name)


_SEQ = re.compile(r"^sequence<([\w/]+)(?:, \d+)?>$|^([\w/]+)\[\d*\]$")


def to_rclpy(src, cls):
    """A rosbags message (ROS 1 or ROS 2 definitions) as an instance of the rclpy class ``cls``:
    fields copied by name, recursively; fields the source lacks keep their defaults."""
    out = cls()
    for name, typ in cls.get_fields_and_field_types().items():
        if not hasattr(src, name):
            continue
        value = getattr(src, name)
        current = getattr(out, name)
        seq = _SEQ.match(typ)
        element = (seq.group(1) or seq.group(2)) if seq else None
        if hasattr(current, "get_fields_and_field_types"):
            setattr(out, name, to_rclpy(value, type(current)))
        elif element and "/" in element:
            sub = rclpy_class(element.replace("/", "/msg/") if element.count("/") == 1 else element)
            setattr(out, name, [to_rclpy(v, sub) for v in value])
        elif element in ("uint8", "octet", "char") and isinstance(value, (np.ndarray, bytes, bytearray)):
            setattr(out, name, bytes(np.asarray(value, np.uint8).tobytes() if isinstance(value, np.ndarray) else value))
        elif isinstance(value, np.ndarray):
            setattr(out, name, value.tolist())
        else:
            setattr(out, name, value)
    return out


def open_bag(path: str | Path):
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([Path(path)], default_typestore=rosbags_typestore())
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for unreadable bags
        raise DecodeError(str(path), "bag", type(exc).__name__, f"a readable ROS 1 or ROS 2 bag ({exc})") from exc
    return reader


#: s between every topic having a subscriber and the first message (--wait-for-subscribers)
SETTLE = 0.5


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bag_player", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    p.add_argument("--loop", action="store_true", help="play again and again")
    p.add_argument("--clock", action="store_true", help="publish /clock (rosgraph_msgs/Clock) with the bag time")
    p.add_argument("--topics", nargs="+", metavar="T", help="only these topics (default: all)")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                   help=f"wait up to S seconds for a subscriber on every played topic, then {SETTLE:g} s, before starting")
    p.add_argument("--quiet", action="store_true")
    return p


def play(node, reader, args) -> int:
    """Play ``reader``'s messages once (or forever with ``--loop``); returns messages published."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    conns = [c for c in reader.connections if not args.topics or c.topic in args.topics]
    if args.topics:
        missing = sorted(set(args.topics) - {c.topic for c in conns})
        if missing:
            listing = ", ".join(sorted(f"{c.topic} ({c.msgtype})" for c in reader.connections))
            raise DecodeError(str(args.bag), "topics", missing, f"topics of the bag: {listing}")
    ros1 = any(getattr(c, "ext", None) is not None and type(c.ext).__name__ == "ConnectionExtRosbag1" for c in conns)
    pubs, classes = {}, {}
    for c in list(conns):
        if c.topic not in pubs:
            try:
                classes[c.topic] = rclpy_class(c.msgtype)
            except (ImportError, AttributeError):  # a type this ROS 2 installation lacks: that topic stays out
                print(f"bag_player: {c.topic} ({c.msgtype}) skipped: no ROS 2 message type {c.msgtype}",
                      file=sys.stderr)
                conns = [k for k in conns if k.topic != c.topic]
                continue
            depth = 200 if "Imu" in c.msgtype else 20
            pubs[c.topic] = node.create_publisher(classes[c.topic], c.topic,
                                                  QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    clock_pub = None
    if args.clock:
        from rosgraph_msgs.msg import Clock

        clock_pub = node.create_publisher(Clock, "/clock", 10)
    deadline = time.monotonic() + args.wait_for_subscribers
    while time.monotonic() < deadline and rclpy.ok() and not all(p.get_subscription_count() for p in pubs.values()):
        time.sleep(0.05)
    if args.wait_for_subscribers > 0:
        # the writer sees a reader before that reader has matched the writer: a best-effort reader
        # drops what comes from a writer it does not know yet (a cloud in about four runs)
        time.sleep(SETTLE)
    count = 0
    start_ns = reader.start_time + int(args.start * 1e9)
    while rclpy.ok():
        wall0, bag0 = None, None
        for conn, t, raw in reader.messages(connections=conns, start=start_ns):
            if wall0 is None:
                wall0, bag0 = time.monotonic(), t
            delay = wall0 + (t - bag0) * 1e-9 / args.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if not rclpy.ok():
                return count
            if clock_pub is not None:
                from rosgraph_msgs.msg import Clock

                sec, nanosec = divmod(int(t), 1_000_000_000)
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = sec, nanosec
                clock_pub.publish(clock)
            if ros1 or getattr(conn.ext, "serialization_format", "cdr") != "cdr":
                pubs[conn.topic].publish(to_rclpy(reader.deserialize(raw, conn.msgtype), classes[conn.topic]))
            else:
                pubs[conn.topic].publish(bytes(raw))
            count += 1
        if not args.loop or wall0 is None:  # nothing to play (e.g. --start past the end): do not spin
            break
        if not args.quiet:
            print(f"bag_player: {count} messages so far; playing again", flush=True)
    return count


def main(argv=None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    if args.rate <= 0 or args.start < 0:
        print(f"bag_player: --rate {args.rate} / --start {args.start}: expected a rate > 0 and a start >= 0",
              file=sys.stderr)
        return 2
    try:
        reader = open_bag(args.bag)
    except DecodeError as exc:
        print(f"bag_player: {exc}", file=sys.stderr)
        return 2
    from .common import fastdds_profile

    fastdds_profile(free_payloads=False)  # a segment that holds the scans: best-effort readers lose none
    rclpy.init(args=argv)
    node = rclpy.create_node("bag_player")
    try:
        n = play(node, reader, args)
        if not args.quiet:
            print(f"bag_player: published {n} messages from {args.bag}", flush=True)
        time.sleep(0.5)  # let the last messages leave
    except DecodeError as exc:
        print(f"bag_player: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
